"""Training data of the motion networks: flow caches and the pair dataset.

Per video, the network images ``grays (N, S, S) uint8``, the flows between them
``flows (N-1, 2, S, S) float16`` (network pixels, :mod:`pipeline.core.flow` layout) and the
pair motions ``params (N-1, 4)`` (:mod:`pipeline.core.motion`). :func:`build_flow_cache` /
:func:`video_pairs_from_frames` compute them from frames; :func:`save_video_pairs` /
:func:`load_video_pairs` store them as one folder of ``.npy`` files per video (the flow
cache; loaded memory-mapped). A full-frame cache (``flowfit=True``, for FlowFitNet) holds
``(N, H, W)`` images (shorter side ``FLOWFIT_SIZE``, 96) and ``(N-1, 2, H, W)`` flows
between their decluttered versions. The
``flow_cache_synthetic`` asset writes both kinds for every synthetic video
(:meth:`pipeline.core.layout.SyntheticVideo.flow_cache`). Pairs whose motion is not finite
(no ground truth) are skipped by :class:`PairDataset`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from pipeline.core.atomic import atomic_save_npy, atomic_write_text
from pipeline.core.errors import SynthstabError
from pipeline.core.layout import FlowCache
from pipeline.estimation.dense_flow import DEFAULT_FLOW_METHOD
from pipeline.estimation.network_input import (
    FLOWFIT_SIZE,
    NETWORK_SIZE,
    declutter,
    fit_flow,
    flow_image,
    make_input,
    network_flow,
    network_transform,
    params_to_targets,
    to_network_gray,
)
from pipeline.training.config import TrainConfig

# --------------------------------------------------------------------------- data

@dataclass
class VideoPairs:
    """Training arrays of one video (see the module docstring for the layout)."""

    grays: np.ndarray                 # (N, S, S) uint8 network images ((N, H, W) full-frame ones)
    flows: np.ndarray | None          # (N-1, 2, S, S) float16 flow i -> i+1, or None (no-flow)
    params: np.ndarray                # (N-1, 4) motions i -> i+1; non-finite rows are skipped
    name: str = ""

    def __post_init__(self):
        g, p = self.grays, self.params
        if g.ndim != 3 or g.dtype != np.uint8:
            raise ValueError(f"grays must be (N, H, W) uint8, got {g.shape} {g.dtype}")
        if p.shape != (len(g) - 1, 4):
            raise ValueError(f"params must be (N-1, 4) = ({len(g) - 1}, 4) for {len(g)} frames, got {p.shape}")
        if self.flows is not None and self.flows.shape != (len(g) - 1, 2) + g.shape[1:]:
            raise ValueError(f"flows must be (N-1, 2, H, W) = ({len(g) - 1}, 2, {g.shape[1]}, {g.shape[2]}), "
                             f"got {self.flows.shape}")


def video_pairs_from_frames(frames_bgr: Sequence[np.ndarray], pair_params: np.ndarray, *,
                            flow_method: str | None = DEFAULT_FLOW_METHOD, size: int = NETWORK_SIZE,
                            full_frame: bool = False, flowfit: bool = False, name: str = "") -> VideoPairs:
    """Network images and flows of a video's frames.

    ``flow_method=None``: no flows; ``full_frame``: whole-frame images
    (:func:`pipeline.estimation.network_input.full_frame_geometry`), else centre crops.
    ``flowfit``: FlowFitNet's input (full frame at ``FLOWFIT_SIZE``, the flow of
    :func:`~pipeline.estimation.network_input.fit_flow`; ``size`` and ``flow_method`` ignored).
    """
    if flowfit:
        size, full_frame = FLOWFIT_SIZE, True
    grays = np.stack([to_network_gray(f, size, full_frame=full_frame) for f in frames_bgr])
    flows = None
    if flowfit or flow_method is not None:
        # each frame's flow image once (not once per pair it is in), each flow straight into
        # the float16 array (no float32 stack of the whole video)
        if flowfit:
            images = [declutter(g) for g in grays]
            pair_flow = lambda i: fit_flow(images[i], images[i + 1], decluttered=True)  # noqa: E731
        else:
            images = [flow_image(g) for g in grays]
            pair_flow = lambda i: network_flow(images[i], images[i + 1], method=flow_method, prepared=True)  # noqa: E731
        flows = np.empty((max(len(grays) - 1, 0), 2) + grays.shape[1:], np.float16)
        for i in range(len(flows)):
            flows[i] = pair_flow(i)
    return VideoPairs(grays, flows, np.asarray(pair_params, dtype=np.float64).reshape(-1, 4), name)


def save_video_pairs(directory: str | os.PathLike, pairs: VideoPairs) -> Path:
    """Write ``grays.npy``, ``flows.npy`` (if any), ``params.npy`` into ``directory`` (each
    atomically, in that order; :class:`pipeline.core.layout.FlowCache`)."""
    cache = FlowCache(Path(directory))
    cache.folder.mkdir(parents=True, exist_ok=True)
    for key in FlowCache.ARRAYS:
        arr = getattr(pairs, key)
        if arr is None:
            continue
        atomic_save_npy(cache.array(key), np.ascontiguousarray(arr))
    return cache.folder


def load_video_pairs(directory: str | os.PathLike, *, mmap: bool = True, use_flow: bool = True) -> VideoPairs:
    """Read a :func:`save_video_pairs` directory (memory-mapped by default)."""
    directory = Path(directory)
    cache = FlowCache(directory)
    mode = "r" if mmap else None
    try:
        grays = np.load(cache.grays, mmap_mode=mode)
        params = np.load(cache.params)
        flows = np.load(cache.flows, mmap_mode=mode) if use_flow else None
    except (OSError, ValueError) as exc:
        raise SynthstabError(f"cannot read the training cache {directory}: {exc}") from None
    return VideoPairs(grays, flows, params, directory.name)


class PairDataset(Dataset):
    """Consecutive-frame pairs of one or more videos.

    Item ``k`` is ``(x, y)``: ``x`` the network input ``(C, S, S)`` (full frame: ``(C, H, W)``) float32
    (:func:`pipeline.estimation.network_input.make_input`; C = 4, or 2 with ``use_flow=False``) and
    ``y = concat(tr, rs)`` ``(4,)`` float32, the normalised targets of all heads.

    Parameters
    ----------
    videos : :class:`VideoPairs` (in memory or memory-mapped), or directories written by
        :func:`save_video_pairs`.
    use_flow : include the flow channels (False: the grayscale-only ablation).
    """

    def __init__(self, videos: Sequence[VideoPairs | str | os.PathLike], *, use_flow: bool = True):
        self.use_flow = use_flow
        self.videos = [v if isinstance(v, VideoPairs) else load_video_pairs(v, use_flow=use_flow) for v in videos]
        shapes = {v.grays.shape[1:] for v in self.videos}
        if len(shapes) > 1:
            raise ValueError(f"all videos must have the same network image size, got {sorted(shapes)}")
        self.shape = shapes.pop() if shapes else (NETWORK_SIZE, NETWORK_SIZE)  # (H, W)
        self.size = min(self.shape)  # the shorter side: a model's input_size
        index = []
        for vi, v in enumerate(self.videos):
            if use_flow and v.flows is None:
                raise ValueError(f"video {v.name or vi} has no flows but use_flow=True")
            ok = np.all(np.isfinite(v.params), axis=1)
            index += [(vi, int(p)) for p in np.flatnonzero(ok)]
        self.index = np.array(index, dtype=np.int64).reshape(-1, 2)  # (M, 2): video, pair
        self.n_skipped = sum(len(v.params) for v in self.videos) - len(self.index)

    @property
    def in_channels(self) -> int:
        return 4 if self.use_flow else 2

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        vi, p = self.index[k]
        v = self.videos[vi]
        flow = np.asarray(v.flows[p]) if self.use_flow else None
        x = make_input(v.grays[p], v.grays[p + 1], flow)
        tr, rs = params_to_targets(v.params[p])
        y = np.concatenate([tr, rs]).astype(np.float32)
        return torch.from_numpy(x), torch.from_numpy(y)

    def describe(self) -> dict[str, Any]:
        """Plain summary for checkpoints and asset metadata."""
        return {"videos": [v.name for v in self.videos], "n_pairs": len(self), "n_skipped": self.n_skipped,
                "size": self.size, "shape": list(self.shape), "use_flow": self.use_flow}


def flow_on_network_crop(flow: np.ndarray, *, size: int = NETWORK_SIZE) -> np.ndarray:
    """A frame-resolution flow ``(2, H, W)`` resampled onto the network crop, ``(2, S, S)`` float32.

    Network pixel q sits at frame pixel ``T^{-1} q`` (``T`` = resize + centre crop,
    :func:`pipeline.estimation.network_input.network_transform`, a uniform scale plus
    offset), and flow scales by the same factor: what a centre-crop flow cache holds, for
    scoring a cache against the renderer's exact flow (:mod:`pipeline.silver.exact_flow`).
    Nearest-neighbour sampling keeps NaN (no depth, e.g. sky) from bleeding into neighbours.
    """
    flow = np.asarray(flow, dtype=np.float32)
    if flow.ndim != 3 or flow.shape[0] != 2:
        raise ValueError(f"flow must be (2, H, W), got {flow.shape}")
    h, w = flow.shape[1:]
    t = network_transform(w, h, size)
    out = np.stack([cv2.warpAffine(flow[c], t, (size, size), flags=cv2.INTER_NEAREST, borderValue=np.nan)
                    for c in range(2)])
    return out * np.float32(t[0, 0])


#: The method name a FlowFitNet cache records: DIS ``dis-ultrafast`` between decluttered images.
FIT_FLOW = "fit_flow"


def cache_flow_method(directory: str | os.PathLike) -> str:
    """The flow method a cache folder holds (:func:`build_flow_cache` records it; a cache
    written before it did holds DIS)."""
    path = FlowCache(Path(directory)).method
    return path.read_text().strip() if path.is_file() else DEFAULT_FLOW_METHOD


def split_indices(dataset: PairDataset, config: TrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """Train / validation item indices: seeded ``max_pairs`` subset, then a per-video tail split."""
    idx = np.arange(len(dataset))
    if config.max_pairs is not None and len(idx) > config.max_pairs:
        rng = np.random.default_rng(config.seed)
        idx = np.sort(rng.choice(idx, size=config.max_pairs, replace=False))
    train, val = [], []
    videos = dataset.index[idx, 0] if len(idx) else np.array([], dtype=np.int64)
    for vi in np.unique(videos):
        mine = idx[videos == vi]
        n_val = math.ceil(config.val_fraction * len(mine)) if config.val_fraction > 0 and len(mine) > 1 else 0
        train.append(mine[:len(mine) - n_val])
        val.append(mine[len(mine) - n_val:])
    cat = lambda parts: np.concatenate(parts) if parts else np.array([], dtype=np.int64)  # noqa: E731
    return cat(train), cat(val)


def _mean_magnitude(flows: np.ndarray, chunk: int = 16) -> float:
    """Mean flow magnitude (pixels) of ``(N, 2, H, W)`` flows, NaN ignored; a few pairs at a
    time (a float32 copy of a whole video's flows is hundreds of MB)."""
    total, count = 0.0, 0
    for start in range(0, len(flows), chunk):
        block = flows[start:start + chunk].astype(np.float32)
        mag = np.sqrt(block[:, 0] * block[:, 0] + block[:, 1] * block[:, 1])
        finite = np.isfinite(mag)
        total += float(mag[finite].sum(dtype=np.float64))
        count += int(finite.sum())
    return total / count if count else 0.0


def build_flow_cache(frames, pair_params: np.ndarray | None, out_dir: str | os.PathLike, *,
                     flow_method: str = DEFAULT_FLOW_METHOD, full_frame: bool = False, flowfit: bool = False,
                     name: str = "") -> dict:
    """Write the flow cache of a video's frames (list of BGR) into ``out_dir``.

    ``pair_params=None`` stores NaN motions (pairs without ground truth); ``flowfit``:
    FlowFitNet's full-frame input (:func:`video_pairs_from_frames`).

    Returns
    -------
    dict
        Plain summary for asset metadata: frames, pairs, flow method, mean flow magnitude
        (network pixels) and the arrays' bytes.
    """
    n = len(frames)
    params = np.full((max(n - 1, 0), 4), np.nan) if pair_params is None else np.asarray(pair_params, float)
    pairs = video_pairs_from_frames(frames, params, flow_method=flow_method, full_frame=full_frame, flowfit=flowfit,
                                    name=name)
    method = FIT_FLOW if flowfit else flow_method
    # the method first: params.npy, written last, marks the whole cache complete
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    atomic_write_text(FlowCache(Path(out_dir)).method, method + "\n")
    save_video_pairs(out_dir, pairs)
    return {"frames": n, "pairs": n - 1, "flow_method": method,
            "mean_flow_px": _mean_magnitude(pairs.flows),
            "bytes": int(pairs.grays.nbytes + pairs.flows.nbytes + params.nbytes)}


