"""Training the motion networks (paper, "Motion Estimation" and "Implementation Details").

Each head (``"tr"`` -> (tx, ty), ``"rs"`` -> (theta, s), or ``"all"`` for the single-network
ablation) is an :class:`pipeline.model.AffineNet` trained separately with an MSE loss on the
normalised targets of :mod:`pipeline.network_input`, Adam (lr 1e-4, betas (0.9, 0.999),
eps 1e-8), batches of 40. The paper trains ``f_tr`` 65 epochs (lr -> 1e-5 after epoch 10)
and ``f_rs`` 2 epochs on ~14k pairs (``PROFILES["paper"]``).

Data: per video, the network images ``grays (N, S, S) uint8``, the flows between them
``flows (N-1, 2, S, S) float16`` (network pixels, :mod:`pipeline.flow` layout) and the
pair motions ``params (N-1, 4)`` (:mod:`pipeline.motion`). :func:`video_pairs_from_frames`
builds them from frames; :func:`save_video_pairs` / :func:`load_video_pairs` store them as
one directory of ``.npy`` files per video (loaded memory-mapped). Pairs whose motion is not
finite (no ground truth) are skipped.

Reproducibility: the weights are initialised from ``seed``; every epoch reseeds torch (for
dropout) and the shuffling generator from ``(seed, epoch)``, and the learning rate is a
function of the epoch, so a run resumed from its per-epoch checkpoint ends with the same
weights as an uninterrupted one (on CPU).

Checkpoints hold tensors and plain Python values only, so they load with
``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import io
import math
import os
import re
import time
import warnings
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, Subset

from .atomic import atomic_path, atomic_save_npy
from .errors import SynthstabError
from .flow_estimators import DEFAULT_FLOW_METHOD
from .model import AffineNet, FlowFitConfig, FlowFitNet, ModelConfig
from .network_input import (NETWORK_SIZE, RS_SCALE_SCALE, RS_THETA_SCALE, TR_SCALE, head_columns, make_input,
                            network_flow, params_to_targets, to_network_gray)

__all__ = [
    "TrainConfig", "PROFILES", "VideoPairs", "PairDataset", "TrainResult",
    "video_pairs_from_frames", "save_video_pairs", "load_video_pairs",
    "split_indices", "train_head", "build_model", "load_model", "plot_history", "resolve_device", "CHECKPOINT_FORMAT",
]

CHECKPOINT_FORMAT = "synthstab-affinenet/1"


# --------------------------------------------------------------------------- configuration

@dataclass
class TrainConfig:
    """Optimisation settings of one head.

    Attributes
    ----------
    epochs : number of passes over the training pairs.
    batch_size : pairs per step (paper: 40).
    lr, betas, eps : Adam (paper: 1e-4, (0.9, 0.999), 1e-8).
    lr_drop_epoch : from this 0-based epoch on, the learning rate is ``lr_after_drop``
        (paper, f_tr: 10, i.e. epochs 0-9 at 1e-4, then 1e-5); ``None``: never.
    seed : initial weights, subsampling, shuffling, dropout.
    device : ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda"``, ``"cuda:1"``...
    max_pairs : train + validate on at most this many pairs (a seeded random subset).
    val_fraction : the last ``ceil(val_fraction * n)`` selected pairs of every video are the
        validation set (a contiguous tail, so validation pairs are not the immediate
        neighbours of training pairs); 0 disables validation.
    hflip : mirror a random half of every batch left-right (frames, flow; ``tx`` and
        ``theta`` change sign): twice the data for free, and no left/right bias.
    loss : ``"mse"`` on the normalised targets (the paper), or ``"corner"``: the mean
        distance (network pixels) between the four image corners moved by the predicted and
        the true similarity — the affine benchmark's error, robust to the ground truth's
        outlier pairs (an L1-type loss), and it weighs rotation and scale by what they do
        to the image. Needs all four outputs (heads ``"all"`` and ``"fit"``).
    """

    epochs: int = 40
    batch_size: int = 40
    lr: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    lr_drop_epoch: int | None = None
    lr_after_drop: float = 1e-5
    seed: int = 0
    device: str = "auto"
    max_pairs: int | None = None
    val_fraction: float = 0.1
    hflip: bool = False
    loss: str = "mse"

    def __post_init__(self):
        self.betas = tuple(float(b) for b in self.betas)
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError(f"epochs and batch_size must be >= 1, got {self.epochs} and {self.batch_size}")
        if self.loss not in ("mse", "corner"):
            raise ValueError(f"loss must be 'mse' or 'corner', got {self.loss!r}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")

    def lr_at(self, epoch: int) -> float:
        """Learning rate of 0-based ``epoch``."""
        if self.lr_drop_epoch is not None and epoch >= self.lr_drop_epoch:
            return self.lr_after_drop
        return self.lr


def _paper(epochs: int, drop: int | None) -> TrainConfig:
    return TrainConfig(epochs=epochs, batch_size=40, lr=1e-4, lr_drop_epoch=drop, lr_after_drop=1e-5,
                       max_pairs=None, val_fraction=0.05)


#: Training profiles: ``PROFILES[profile][head]``.
#:
#: - ``"paper"``: the paper's schedule (f_tr 65 epochs, lr 1e-4 -> 1e-5 after 10; f_rs 2
#:   epochs; the single network gets f_tr's schedule). Meant for a GPU and the full data.
#: - ``"default"``: what a 2-core CPU trains in well under an hour: at most 1000 pairs,
#:   ~23 steps of 40 per epoch at ~0.6 s (forward + backward, one thread) plus ~0.1 s of
#:   input assembly per step; 20 epochs are ~5-8 min per head (seven AffineNet checkpoints:
#:   the paper's two and five ablations, so the schedule is half the 40 epochs used before). With ~1000 steps instead of
#:   the paper's ~23k, lr starts at 1e-3 and drops to 1e-4 for the last quarter: on 100
#:   make_shaky_frames pairs, 60 steps at 1e-3 vs 1e-4 reached validation MSE 0.021 vs
#:   0.018 for tr (a tie) and 0.111 vs 0.156 for rs, whose 1e-4 run had barely started.
#: - ``"tiny"``: seconds, for tests and smoke runs.
PROFILES: dict[str, dict[str, TrainConfig]] = {
    "paper": {"tr": _paper(65, 10), "rs": _paper(2, None), "all": _paper(65, 10)},
    "default": {head: TrainConfig(epochs=20, lr=1e-3, lr_drop_epoch=15, lr_after_drop=1e-4, max_pairs=1000,
                                  val_fraction=0.1) for head in ("tr", "rs", "all")},
    "tiny": {head: TrainConfig(epochs=2, batch_size=4, lr=1e-3, max_pairs=16, val_fraction=0.25, device="cpu")
             for head in ("tr", "rs", "all", "fit")},
}
#: FlowFitNet (head ``"fit"``, beyond the paper) has ~26k parameters and starts as a Huber
#: fit, so it needs few steps: on the default data (1149 full-frame pairs) the held-out
#: adverse corner error went 0.88 px (Huber start) -> 0.73 px after 1 epoch and stayed
#: there (0.73-0.78 over epochs 1-4); 8 epochs with the lr drop for the last two. Mirrored
#: pairs double the data; the corner loss is the benchmark's error.
for _name, _epochs in (("paper", 30), ("default", 8)):
    PROFILES[_name]["fit"] = TrainConfig(epochs=_epochs, batch_size=16, lr=3e-4, lr_drop_epoch=_epochs * 3 // 4,
                                         lr_after_drop=3e-5, max_pairs=None if _name == "paper" else 2000,
                                         val_fraction=0.1, hflip=True, loss="corner")


def resolve_device(device: str) -> torch.device:
    """``"auto"`` -> CUDA if available, else CPU; anything else as given."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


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
                            full_frame: bool = False, name: str = "") -> VideoPairs:
    """Network images and flows of a video's frames (``flow_method=None``: no flows;
    ``full_frame``: whole-frame images, :func:`pipeline.network_input.full_frame_geometry`)."""
    grays = np.stack([to_network_gray(f, size, full_frame=full_frame) for f in frames_bgr])
    flows = None
    if flow_method is not None:
        flows = np.stack([network_flow(grays[i], grays[i + 1], method=flow_method)
                          for i in range(len(grays) - 1)]).astype(np.float16)
    return VideoPairs(grays, flows, np.asarray(pair_params, dtype=np.float64).reshape(-1, 4), name)


_CACHE_FILES = ("grays", "flows", "params")


def save_video_pairs(directory: str | os.PathLike, pairs: VideoPairs) -> Path:
    """Write ``grays.npy``, ``flows.npy`` (if any), ``params.npy`` into ``directory`` (each atomically)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    for key in _CACHE_FILES:
        arr = getattr(pairs, key)
        if arr is None:
            continue
        atomic_save_npy(directory / f"{key}.npy", np.ascontiguousarray(arr))
    return directory


def load_video_pairs(directory: str | os.PathLike, *, mmap: bool = True, use_flow: bool = True) -> VideoPairs:
    """Read a :func:`save_video_pairs` directory (memory-mapped by default)."""
    directory = Path(directory)
    mode = "r" if mmap else None
    try:
        grays = np.load(directory / "grays.npy", mmap_mode=mode)
        params = np.load(directory / "params.npy")
        flows = np.load(directory / "flows.npy", mmap_mode=mode) if use_flow else None
    except (OSError, ValueError) as exc:
        raise SynthstabError(f"cannot read the training cache {directory}: {exc}") from None
    return VideoPairs(grays, flows, params, directory.name)


class PairDataset(Dataset):
    """Consecutive-frame pairs of one or more videos.

    Item ``k`` is ``(x, y)``: ``x`` the network input ``(C, S, S)`` (full frame: ``(C, H, W)``) float32
    (:func:`pipeline.network_input.make_input`; C = 4, or 2 with ``use_flow=False``) and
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


# --------------------------------------------------------------------------- checkpoints

def _plain(value: Any) -> Any:
    """Tuples -> lists, recursively (checkpoint metadata is plain Python only)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.integer, np.floating, np.bool_)):
        return value.item()
    return value


def _config_from(cls, values: dict[str, Any]):
    known = {f.name for f in fields(cls)}
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields {sorted(unknown)}")
    return cls(**values)


def _save_atomic(obj: dict[str, Any], path: Path) -> None:
    """``torch.save`` through :func:`pipeline.atomic.atomic_path` (a kill never leaves half a checkpoint)."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _one_line_load_error(exc: Exception) -> str:
    """torch's multi-paragraph load errors as one short clause."""
    text = str(exc).strip()
    if "Weights only load failed" in text:
        lines = [line.strip() for line in text.splitlines() if line.strip()]
        # torch < 2.8: "Unsupported global: GLOBAL m.f was not ..."; later: "... unsupported GLOBAL m.f whose ..."
        blocked = next((m.group(1) for line in lines if (m := re.search(r"GLOBAL\s+([\w.]+)", line))), None)
        if blocked:
            return f"refused by weights_only=True: it would import {blocked} (a pickle that can run code)"
        detail = text.split("WeightsUnpickler error:", 1)[-1].strip().splitlines() if "WeightsUnpickler" in text else []
        detail = next((line.strip() for line in detail if line.strip()), "")
        return f"not a checkpoint or corrupt ({detail or 'unpickling failed'})"
    first = text.splitlines()[0] if text else type(exc).__name__
    return first.split(". ")[0]


def _read_checkpoint(path: str | os.PathLike, map_location: Any = "cpu") -> dict[str, Any]:
    """Load a checkpoint of this module, refusing anything that is not plainly one.

    ``weights_only=True`` refuses pickles that import code; every failure (missing,
    truncated, random bytes, foreign format, non-finite weights) is one
    :class:`SynthstabError` line.
    """
    path = Path(path)
    if not path.is_file():
        raise SynthstabError(f"model checkpoint not found: {path}")
    if path.stat().st_size == 0:
        raise SynthstabError(f"cannot read model checkpoint {path}: the file is empty")
    try:
        with warnings.catch_warnings():  # torch warns about odd pickle protocols; the error says it all
            warnings.simplefilter("ignore")
            ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types for a truncated/foreign file
        msg = _one_line_load_error(exc)
        raise SynthstabError(f"cannot read model checkpoint {path}: {msg}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT or "model" not in ckpt:
        raise SynthstabError(f"{path} is not a synthstab model checkpoint (expected format {CHECKPOINT_FORMAT})")
    state = ckpt["model"]
    if isinstance(state, dict):  # NaN weights would only show later, as NaN motions
        for name, tensor in state.items():
            if isinstance(tensor, torch.Tensor) and tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
                raise SynthstabError(f"model checkpoint {path} has non-finite weights ({name})")
    return ckpt


def build_model(head: str, config: ModelConfig | FlowFitConfig) -> nn.Module:
    """The network of ``head``: :class:`FlowFitNet` for ``"fit"``, else :class:`AffineNet`."""
    want = FlowFitConfig if head == "fit" else ModelConfig
    if not isinstance(config, want):
        raise ValueError(f"head {head!r} needs a {want.__name__}, got {type(config).__name__}")
    return FlowFitNet(config) if head == "fit" else AffineNet(config)


def _model_from(ckpt: dict[str, Any], path: Path) -> nn.Module:
    try:
        head = ckpt.get("head")
        config = _config_from(FlowFitConfig if head == "fit" else ModelConfig, ckpt["model_config"])
        model = build_model(head, config)
        model.load_state_dict(ckpt["model"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SynthstabError(f"model checkpoint {path} does not match this version of synthstab: {msg}") from None
    return model


def load_model(path: str | os.PathLike, *, map_location: Any = "cpu") -> tuple[nn.Module, str, dict[str, Any]]:
    """A trained network from a checkpoint of :func:`train_head`.

    Returns
    -------
    model : :class:`AffineNet` (:class:`FlowFitNet` for head ``"fit"``) in eval mode.
    head : ``"tr"``, ``"rs"``, ``"all"`` or ``"fit"``.
    meta : the checkpoint without weights and optimizer state (epoch, history, configs, data).

    Raises :class:`pipeline.errors.SynthstabError` (one line) for a missing, unreadable or
    incompatible file.
    """
    path = Path(path)
    ckpt = _read_checkpoint(path, map_location)
    head = ckpt.get("head")
    if head not in ("tr", "rs", "all", "fit"):
        raise SynthstabError(f"model checkpoint {path} has an unknown head {head!r}")
    model = _model_from(ckpt, path)
    expected_out = len(range(4)[head_columns(head)])
    if head != "fit" and model.config.out_features != expected_out:
        raise SynthstabError(f"model checkpoint {path}: head {head!r} needs {expected_out} outputs, "
                             f"the network has {model.config.out_features}")
    model.eval()
    meta = {k: v for k, v in ckpt.items() if k not in ("model", "optimizer")}
    return model, head, meta


# --------------------------------------------------------------------------- training

@dataclass
class TrainResult:
    """Outcome of :func:`train_head`."""

    model: nn.Module                      # trained AffineNet / FlowFitNet (eval mode, on CPU)
    head: str
    history: list[dict[str, Any]]         # one record per epoch (all epochs, resumed ones included)
    checkpoint_path: Path
    epochs_run: int                       # epochs trained by this call (0: already finished)
    resumed_from: int | None              # epochs already done when this call started, if resumed
    n_train: int = 0
    n_val: int = 0

    @property
    def final_val_loss(self) -> float | None:
        return self.history[-1]["val_loss"] if self.history else None


def _check_resume(ckpt: dict[str, Any], path: Path, head: str, model_config: ModelConfig | FlowFitConfig,
                  config: TrainConfig,
                  data: dict[str, Any]) -> None:
    def differ(what: str) -> SynthstabError:
        return SynthstabError(f"checkpoint {path} was trained with a different {what}; "
                              f"delete it or pass resume=False to start over")

    if ckpt.get("head") != head:
        raise differ(f"head ({ckpt.get('head')!r}, not {head!r})")
    if ckpt.get("model_config") != _plain(asdict(model_config)):
        raise differ("model configuration")
    ignore = ("epochs", "device")  # more epochs extend a run; the device does not change the result's meaning
    saved = {k: v for k, v in ckpt.get("train_config", {}).items() if k not in ignore}
    if saved != {k: v for k, v in _plain(asdict(config)).items() if k not in ignore}:
        raise differ("training configuration")
    if ckpt.get("data") != _plain(data):
        raise differ("data description")


def _mirror_half(x: torch.Tensor, y: torch.Tensor, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror a random half of a batch left-right: images and flow flip, ``flow_x``, ``tx``, ``theta`` negate."""
    pick = torch.rand(len(x), generator=gen) < 0.5
    if not pick.any():
        return x, y
    x, y = x.clone(), y.clone()
    xm = torch.flip(x[pick], dims=[-1])
    if xm.shape[1] == 4:
        xm[:, 2] = -xm[:, 2]
    x[pick] = xm
    y[pick, 0] = -y[pick, 0]   # tx
    y[pick, 2] = -y[pick, 2]   # theta (y points down: a mirror reverses the turning sense)
    return x, y


def corner_loss(pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    """Mean corner distance (network pixels) between ``(B, 4)`` normalised targets ``concat(tr, rs)``."""
    half = (NETWORK_SIZE - 1) / 2.0
    corners = torch.tensor([[-half, -half], [half, -half], [-half, half], [half, half]], dtype=pred.dtype,
                           device=pred.device)                                     # (4, 2), about the centre

    def moved(y: torch.Tensor) -> torch.Tensor:                                    # (B, 4, 2)
        theta = torch.deg2rad(y[:, 2] * RS_THETA_SCALE)
        s = 1.0 + y[:, 3] / RS_SCALE_SCALE
        c, sn = s * torch.cos(theta), s * torch.sin(theta)
        x = c[:, None] * corners[None, :, 0] - sn[:, None] * corners[None, :, 1]
        yy = sn[:, None] * corners[None, :, 0] + c[:, None] * corners[None, :, 1]
        return torch.stack([x, yy], dim=-1) + (y[:, None, 0:2] * TR_SCALE)

    return torch.sqrt(((moved(pred) - moved(true)) ** 2).sum(-1) + 1e-12).mean()


def _evaluate(model: nn.Module, loader: DataLoader, cols: slice, device: torch.device) -> tuple[float | None, list]:
    if len(loader.dataset) == 0:
        return None, []
    model.eval()
    sq = None
    n = 0
    with torch.no_grad():
        for x, y in loader:
            pred = model(x.to(device))
            err = (pred - y[:, cols].to(device)).double() ** 2
            sq = err.sum(0) if sq is None else sq + err.sum(0)
            n += len(x)
    per_col = (sq / n).cpu()
    return float(per_col.mean()), [float(v) for v in per_col.sqrt()]


def train_head(head: str, dataset: PairDataset, config: TrainConfig, *,
               model_config: ModelConfig | FlowFitConfig | None = None,
               checkpoint_path: str | os.PathLike, data: dict[str, Any] | None = None, resume: bool = True,
               progress: bool = True, on_epoch: Callable[[dict[str, Any]], None] | None = None) -> TrainResult:
    """Train one head with MSE on its normalised targets; checkpoint after every epoch.

    Parameters
    ----------
    head : ``"tr"`` (tx, ty), ``"rs"`` (theta, s), ``"all"`` (single-network ablation) or
        ``"fit"`` (:class:`FlowFitNet`, needs flow).
    dataset : the pairs; split into train / validation by ``config`` (:func:`split_indices`).
    config : optimisation settings (e.g. ``PROFILES["default"][head]``).
    model_config : architecture; default ``ModelConfig`` with ``in_channels`` from the dataset,
        ``input_size`` from its images and ``out_features`` from the head (``FlowFitConfig``
        with the images' size for head ``"fit"``).
    checkpoint_path : written atomically after every epoch (see the module docstring).
    data : plain description of the training data, stored in the checkpoint (and compared
        on resume).
    resume : continue from ``checkpoint_path`` when it exists (at the next epoch; a finished
        run returns at once). ``False`` starts over and overwrites it.
    progress : show a tqdm bar.
    on_epoch : called with each epoch's history record after its checkpoint is written.
    """
    cols = head_columns(head)
    n_out = len(range(4)[cols])
    if head == "fit":
        model_config = model_config or FlowFitConfig(input_size=dataset.size)
        if not dataset.use_flow:
            raise ValueError("head 'fit' (FlowFitNet) fits the flow: the dataset needs use_flow=True")
    else:
        if model_config is None:
            model_config = ModelConfig(in_channels=dataset.in_channels, input_size=dataset.size, out_features=n_out)
        if model_config.out_features != n_out:
            raise ValueError(f"head {head!r} predicts {n_out} values, model_config.out_features is "
                             f"{model_config.out_features}")
        if model_config.in_channels != dataset.in_channels:
            raise ValueError(f"model_config.in_channels={model_config.in_channels} but the dataset gives "
                             f"{dataset.in_channels}-channel inputs (use_flow={dataset.use_flow})")
        if dataset.shape[0] != dataset.shape[1]:
            raise ValueError(f"AffineNet takes square centre crops; the dataset's images are {dataset.shape}")
    if model_config.input_size != dataset.size:
        raise ValueError(f"model_config.input_size={model_config.input_size} but the dataset's images are "
                         f"{dataset.size}x{dataset.size}")
    data = dict(data or {})
    path = Path(checkpoint_path)
    device = resolve_device(config.device)

    torch.manual_seed(config.seed)
    model = build_model(head, model_config).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, betas=config.betas, eps=config.eps)
    history: list[dict[str, Any]] = []
    start = 0
    resumed_from = None
    if resume and path.exists():
        ckpt = _read_checkpoint(path, map_location=device)
        _check_resume(ckpt, path, head, model_config, config, data)
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        history = list(ckpt["history"])
        start = resumed_from = int(ckpt["epoch"]) + 1

    train_idx, val_idx = split_indices(dataset, config)
    if len(train_idx) == 0:
        raise SynthstabError(f"no training pairs (dataset has {len(dataset)} usable pairs)")
    val_loader = DataLoader(Subset(dataset, val_idx.tolist()), batch_size=config.batch_size, shuffle=False)

    def result(epochs_run: int) -> TrainResult:
        model.eval()
        return TrainResult(model.cpu(), head, history, path, epochs_run, resumed_from, len(train_idx), len(val_idx))

    if start >= config.epochs:
        return result(0)

    from tqdm.auto import tqdm

    steps_per_epoch = math.ceil(len(train_idx) / config.batch_size)
    bar = tqdm(total=(config.epochs - start) * steps_per_epoch, desc=f"train {head}", unit="step",
               disable=not progress, leave=False)
    if config.loss == "corner" and n_out != 4:
        raise ValueError(f"loss 'corner' needs all four outputs; head {head!r} predicts {n_out}")
    loss_fn = corner_loss if config.loss == "corner" else nn.MSELoss()
    try:
        for epoch in range(start, config.epochs):
            t0 = time.perf_counter()
            lr = config.lr_at(epoch)
            for group in optimizer.param_groups:
                group["lr"] = lr
            epoch_seed = config.seed * 1_000_003 + epoch
            torch.manual_seed(epoch_seed)  # dropout
            gen = torch.Generator().manual_seed(epoch_seed)
            loader = DataLoader(Subset(dataset, train_idx.tolist()), batch_size=config.batch_size, shuffle=True,
                                generator=gen)
            model.train()
            total, count = 0.0, 0
            for x, y in loader:
                if config.hflip:
                    x, y = _mirror_half(x, y, gen)
                x, y = x.to(device), y[:, cols].to(device)
                optimizer.zero_grad(set_to_none=True)
                loss = loss_fn(model(x), y)
                if not torch.isfinite(loss):
                    raise SynthstabError(f"training of head {head!r} diverged (loss {loss.item()}) at epoch {epoch}; "
                                         f"lower the learning rate")
                loss.backward()
                optimizer.step()
                total += loss.item() * len(x)
                count += len(x)
                bar.update(1)
                bar.set_postfix(epoch=epoch, loss=f"{loss.item():.4f}")
            val_loss, val_rmse = _evaluate(model, val_loader, cols, device)
            record = {"epoch": epoch, "lr": lr, "train_loss": total / count, "val_loss": val_loss,
                      "val_rmse": val_rmse, "seconds": time.perf_counter() - t0}
            history.append(record)
            _save_atomic({
                "format": CHECKPOINT_FORMAT,
                "model": model.state_dict(),
                "optimizer": optimizer.state_dict(),
                "epoch": epoch,
                "history": _plain(history),
                "model_config": _plain(asdict(model_config)),
                "train_config": _plain(asdict(config)),
                "data": _plain(data),
                "head": head,
                "n_train": len(train_idx),
                "n_val": len(val_idx),
                "torch_version": str(torch.__version__),
            }, path)
            if on_epoch is not None:
                on_epoch(record)
    finally:
        bar.close()
    return result(config.epochs - start)


# --------------------------------------------------------------------------- plots

def plot_history(history: Sequence[dict[str, Any]], *, title: str = "") -> bytes:
    """PNG bytes of train / validation loss per epoch (log scale), for asset metadata."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5, 3.2), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    epochs = [r["epoch"] + 1 for r in history]
    ax.plot(epochs, [r["train_loss"] for r in history], label="train", marker=".")
    val = [(r["epoch"] + 1, r["val_loss"]) for r in history if r.get("val_loss") is not None]
    if val:
        ax.plot(*zip(*val), label="validation", marker=".")
    drops = [r["epoch"] + 1 for prev, r in zip(history, history[1:]) if r["lr"] != prev["lr"]]
    for d in drops:
        ax.axvline(d - 0.5, color="grey", linestyle=":", linewidth=1)
    positive = [v for r in history for v in (r["train_loss"], r.get("val_loss")) if v is not None and v > 0]
    if positive:
        ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalised targets)")
    if title:
        ax.set_title(title)
    ax.grid(True, alpha=0.3)
    if history:
        ax.legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def export_weights(checkpoint: str | os.PathLike, destination: str | os.PathLike) -> Path:
    """A training checkpoint without its optimizer state (what ships in ``assets/models``).

    It loads with :func:`load_model` like the full checkpoint; it cannot resume training.
    """
    ckpt = _read_checkpoint(checkpoint)
    slim = {k: v for k, v in ckpt.items() if k != "optimizer"}
    slim["exported_from"] = str(Path(checkpoint).name)
    destination = Path(destination)
    destination.parent.mkdir(parents=True, exist_ok=True)
    _save_atomic(slim, destination)
    return destination
