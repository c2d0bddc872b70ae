"""Pluggable dense optical flow between two grayscale frames, in :mod:`pipeline.core.flow`'s layout.

The paper feeds its networks FlowNet2 flow. FlowNet2 weights cannot be loaded here, so the
flow is a swappable component: every method takes two ``(H, W)`` uint8 grayscale images
(frame ``i`` and frame ``i + 1``) and returns a ``(2, H, W)`` float32 flow from frame ``i``
to frame ``i + 1`` (channel 0 = x). OpenCV's ``(H, W, 2)`` is converted here, at the boundary.

Methods (``FLOW_METHODS``):

- ``"dis"`` (default): Dense Inverse Search (``cv2.DISOpticalFlow``) with the ``MEDIUM``
  preset. Measured at the network's 256x256, one OpenCV thread, on 72
  :func:`pipeline.evaluation.sample.make_shaky_frames` pairs (480x270, 640x360, 360x640 through
  :func:`pipeline.estimation.network_input.to_network_gray`) against the exact flow of the known
  similarity (``flow(p) = A p - p``), mean end-point error over all pixels:

  ============  ==========  ===============  ===================================
  preset        ms / pair   EPE, default     EPE, haze 0.75 + 2x shake (~9 px)
  ============  ==========  ===============  ===================================
  ULTRAFAST     0.8         0.21 px          0.38 px
  FAST          1.3         0.13 px          0.22 px
  MEDIUM        6.3         0.08 px          0.16 px
  Farneback     11.8        0.27 px          3.7 px
  ============  ==========  ===============  ===================================

  MEDIUM halves FAST's error, holds up best in low contrast, and 6 ms per pair is small
  next to decoding and resizing a frame. The presets are also available as
  ``"dis-ultrafast"``, ``"dis-fast"``, ``"dis-medium"``.
- ``"farneback"``: ``cv2.calcOpticalFlowFarneback`` (polynomial expansion, 5-level
  pyramid), a slower classical reference.
- ``"silverflow"``: the coarse-to-fine network trained on Silver's exact flow
  (:mod:`pipeline.estimation.flow_net`), from the shipped ``assets/models/f_flow.pt``
  (:func:`learned_flow` runs another checkpoint). It imports torch on first use.

OpenCV's flow objects keep internal buffers, so each thread gets its own instance.
"""

from __future__ import annotations

import threading
from typing import Callable

import cv2
import numpy as np

from pipeline.core.flow import from_hwc

__all__ = ["FLOW_METHODS", "DEFAULT_FLOW_METHOD", "LEARNED_FLOW", "estimate_flow", "check_gray_pair",
           "learned_flow"]

DEFAULT_FLOW_METHOD = "dis"

_DIS_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}
_DEFAULT_DIS_PRESET = "medium"

_local = threading.local()


def _dis(preset: str) -> cv2.DISOpticalFlow:
    # Shared per thread: call ``calc(prev, next, None)`` only. An instance once given an
    # initial flow keeps starting from one (measured with OpenCV 4: the same pair afterwards
    # read up to 6 px apart), so every later caller of the thread would be changed.
    cache = getattr(_local, "dis", None)
    if cache is None:
        cache = _local.dis = {}
    if preset not in cache:
        cache[preset] = cv2.DISOpticalFlow_create(_DIS_PRESETS[preset])
    return cache[preset]


def _dis_flow(preset: str) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    def run(prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
        return _dis(preset).calc(prev, nxt, None)

    run.__name__ = f"dis_{preset}"
    return run


def _farneback(prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
    return cv2.calcOpticalFlowFarneback(prev, nxt, None, pyr_scale=0.5, levels=5, winsize=15,
                                        iterations=3, poly_n=5, poly_sigma=1.1, flags=0)


#: The learned method's name, and the checkpoint it loads.
LEARNED_FLOW = "silverflow"
_learned_models: dict[str, object] = {}
_learned_lock = threading.Lock()


def learned_flow(checkpoint=None) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """SilverFlow from ``checkpoint`` (default: the shipped ``f_flow.pt``) as a flow method
    returning OpenCV's ``(H, W, 2)`` like the others. The model is loaded once per path."""
    from pipeline.core.layout import SHIPPED_WEIGHTS

    path = str(checkpoint or SHIPPED_WEIGHTS / "f_flow.pt")

    def run(prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
        with _learned_lock:
            if path not in _learned_models:
                from pipeline.estimation.flow_net import load_flow_model

                _learned_models[path] = load_flow_model(path)[0]
        from pipeline.estimation.flow_net import flow_between

        return np.moveaxis(flow_between(_learned_models[path], prev, nxt), 0, -1)

    run.__name__ = LEARNED_FLOW
    return run


FLOW_METHODS: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "dis": _dis_flow(_DEFAULT_DIS_PRESET),
    **{f"dis-{name}": _dis_flow(name) for name in _DIS_PRESETS},
    "farneback": _farneback,
    LEARNED_FLOW: learned_flow(),
}


def check_gray_pair(prev_gray: np.ndarray, next_gray: np.ndarray) -> None:
    """Raise ``ValueError`` unless both are ``(H, W)`` uint8 images of the same size."""
    for name, img in (("prev_gray", prev_gray), ("next_gray", next_gray)):
        if not isinstance(img, np.ndarray) or img.ndim != 2 or img.dtype != np.uint8:
            shape = getattr(img, "shape", None)
            dtype = getattr(img, "dtype", type(img).__name__)
            hint = " (a colour frame: convert with cv2.cvtColor(..., cv2.COLOR_BGR2GRAY))" \
                if shape is not None and len(shape) == 3 else ""
            raise ValueError(f"{name} must be a grayscale (H, W) uint8 image, got shape {shape} "
                             f"dtype {dtype}{hint}")
    if prev_gray.shape != next_gray.shape:
        raise ValueError(f"frames differ in size: {prev_gray.shape} and {next_gray.shape}")


def estimate_flow(prev_gray: np.ndarray, next_gray: np.ndarray, *, method: str = DEFAULT_FLOW_METHOD) -> np.ndarray:
    """Dense optical flow from ``prev_gray`` (frame i) to ``next_gray`` (frame i + 1).

    Parameters
    ----------
    prev_gray, next_gray : (H, W) uint8 grayscale images of the same size.
    method : a key of ``FLOW_METHODS`` (``"dis"`` default, ``"farneback"``, ...).

    Returns
    -------
    (2, H, W) float32 flow in :mod:`pipeline.core.flow`'s layout (channel 0 = x, pixels).
    """
    try:
        fn = FLOW_METHODS[method]
    except KeyError:
        raise ValueError(f"unknown optical flow method {method!r}; choose one of "
                         f"{', '.join(FLOW_METHODS)}") from None
    check_gray_pair(prev_gray, next_gray)
    prev_gray = np.ascontiguousarray(prev_gray)
    next_gray = np.ascontiguousarray(next_gray)
    return from_hwc(fn(prev_gray, next_gray))
