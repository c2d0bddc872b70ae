"""Flow caches: each video's network images and optical flow, computed once, stored compactly.

A cache folder holds ``grays.npy`` (N, 256, 256) uint8, ``flows.npy`` (N-1, 2, 256, 256)
float16 (layout of :mod:`pipeline.flow`, in network pixels) and ``params.npy`` (N-1, 4)
ground-truth motions (NaN when unknown, e.g. real clips). See :mod:`pipeline.training`.
A full-frame cache (``full_frame=True``, for FlowFitNet) holds (N, H, W) images instead,
shorter side 256 (:func:`pipeline.network_input.full_frame_geometry`).
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from . import flow as flow_conv
from .flow_estimators import DEFAULT_FLOW_METHOD
from .network_input import NETWORK_SIZE, network_transform
from .training import save_video_pairs, video_pairs_from_frames


def exact_network_flow(depth0: np.ndarray, pose0: np.ndarray, pose1: np.ndarray, K: np.ndarray,
                       *, size: int = NETWORK_SIZE) -> np.ndarray:
    """The renderer's exact static flow resampled onto the network crop, (2, S, S) float32.

    Network pixel q sits at frame pixel ``T^{-1} q`` (``T`` = resize + centre crop, a
    uniform scale plus offset), and flow scales by the same factor.
    """
    h, w = depth0.shape
    full = flow_conv.exact_static_flow(depth0, pose0, pose1, K)
    t = network_transform(w, h, size)
    # dst(q) = src(T^-1 q); nearest keeps NaN (sky) from bleeding into neighbours.
    out = np.stack([cv2.warpAffine(full[c], t, (size, size), flags=cv2.INTER_NEAREST, borderValue=np.nan)
                    for c in range(2)])
    return out * np.float32(t[0, 0])


def build_flow_cache(frames, pair_params: np.ndarray | None, out_dir: str | os.PathLike, *,
                     flow_method: str = DEFAULT_FLOW_METHOD, full_frame: bool = False, name: str = "") -> dict:
    """Network images + flows of a video's frames (list of BGR) into ``out_dir``
    (``full_frame``: whole-frame network images, for FlowFitNet)."""
    n = len(frames)
    params = np.full((max(n - 1, 0), 4), np.nan) if pair_params is None else np.asarray(pair_params, float)
    pairs = video_pairs_from_frames(frames, params, flow_method=flow_method, full_frame=full_frame, name=name)
    save_video_pairs(out_dir, pairs)
    mag = np.hypot(pairs.flows[:, 0].astype(np.float32), pairs.flows[:, 1].astype(np.float32))
    return {"frames": n, "pairs": n - 1, "flow_method": flow_method,
            "mean_flow_px": float(np.nanmean(mag)) if mag.size else 0.0,
            "bytes": int(pairs.grays.nbytes + pairs.flows.nbytes + params.nbytes)}
