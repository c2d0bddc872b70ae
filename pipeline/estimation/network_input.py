"""The network input and the regression targets: the only module that defines them.

**Frames.** A frame of any size ``W x H`` becomes a ``NETWORK_SIZE x NETWORK_SIZE``
(256, the paper's ``W = H = 256``) grayscale uint8 image (:func:`to_network_gray`):
grayscale, resize with ``INTER_AREA`` so the shorter side is 256, centre crop. The resized
longer side is rounded to an even number, so the crop is exactly centred (no half-pixel
shift): the network image's centre ``(127.5, 127.5)`` *is* the frame's centre
:func:`pipeline.core.motion.image_centre`, the origin of the motion convention. The shorter side
``L = min(W, H)`` becomes 256 pixels, so

    one translation unit of :mod:`pipeline.core.motion` = 256 network pixels,

and ``theta``, ``s`` are unchanged: a frame pair's motion ``(tx, ty, theta, s)`` is, in the
network image, ``params_to_matrix(params, 256, 256)`` (checked by the tests at two
resolutions). :func:`network_transform` gives the frame -> network pixel map.

**Full frame** (FlowFitNet, beyond the paper): :func:`full_frame_geometry` /
``to_network_gray(..., full_frame=True)`` keep the whole frame, resized so the shorter side
is ``size`` and the longer side a multiple of 4 (FlowFitNet fits one flow sample per 4x4
cell) — 456x256 for 16:9. A similarity needs a wide baseline: from the 256x256 centre crop
of a 16:9 frame, rotation and scale are extrapolated to the frame corners, and the sides,
where the texture may be, are never seen. Measured on the held-out synthetic adverse videos,
a Huber fit of the derained flow errs 0.76 px (full frame) against 1.47 px (centre crop).
The frame centre still maps to the network image's centre, and one translation unit is still
``size`` network pixels (the longer side's rounding changes its scale by < 0.5 %).

**Input.** ``[v_i / 255; v_{i+1} / 255; flow / FLOW_SCALE]``, ``(4, 256, 256)`` float32
(:func:`make_input`); the flow is the ``(2, H, W)`` flow of :mod:`pipeline.core.flow` computed on
the network images, in network pixels. ``FLOW_SCALE = 16`` px: per-pair shake of a
hand-held walk is a few to ~15 network pixels, so the flow channels land in roughly
[-1, 1] like the image channels. Undefined (NaN) flow becomes 0. The "no optical flow"
ablation uses the first two channels only (``flow=None``).

**Flow.** The flow channels are computed by :func:`network_flow` on *derained* network
images (:func:`flow_image`): a grey opening with a ``1 x DERAIN_WIDTH`` horizontal element
removes bright structures narrower than 9 network pixels (3.5 % of the frame) — rain
streaks (thin, bright, near vertical) and snow flakes, which DIS otherwise tracks instead of
the scene. Measured on the held-out synthetic rain videos: a Huber similarity fit of the flow
errs 2.5 px instead of 5.3 px with it, fog / night / snow change by < 0.1 px.

**Targets.** The two heads regress normalised parameters (:func:`params_to_targets`):

- ``tr = (tx, ty) * 256 / TR_SCALE``: translation in network pixels over ``TR_SCALE = 4``
  px (typical per-pair shake has a standard deviation of ~4 network pixels, so ``tr`` is
  O(1); large shakes reach ~3),
- ``rs = (degrees(theta) / RS_THETA_SCALE, (s - 1) * RS_SCALE_SCALE)`` with
  ``RS_THETA_SCALE = 1`` degree and ``RS_SCALE_SCALE = 200`` (per-pair roll is ~0.5-1
  degree; per-pair scale change ~0.2-0.5 %, up to ~1 % walking forward).

Unscaled, ``s - 1`` (~0.003) would contribute ~1e-5 to an MSE dominated by theta; the
scales give every output the same weight in the loss. The targets are defined relative to
the 256-pixel network frame whatever ``size`` a (test) model actually takes.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.core import catalogue
from pipeline.estimation.dense_flow import DEFAULT_FLOW_METHOD, estimate_flow

__all__ = [
    "NETWORK_SIZE", "FLOW_SCALE", "TR_SCALE", "RS_THETA_SCALE", "RS_SCALE_SCALE",
    "DERAIN_WIDTH", "derain_width", "DECLUTTER_FRACTION", "declutter", "FLOWFIT_SIZE", "FLOWFIT_FLOW", "fit_flow",
    "crop_geometry", "full_frame_geometry", "network_transform", "to_network_gray", "flow_image", "network_flow",
    "make_input",
    "params_to_targets", "targets_to_params", "head_columns", "head_outputs",
]

NETWORK_SIZE = 256
DERAIN_WIDTH = 9         # network pixels: the opening removes bright structures narrower than this
FLOW_SCALE = 16.0        # network pixels of flow per input unit
TR_SCALE = 4.0           # network pixels of translation per target unit
RS_THETA_SCALE = 1.0     # degrees of rotation per target unit
RS_SCALE_SCALE = 200.0   # target units per unit of (s - 1)

def head_columns(head: str) -> slice:
    """Columns of ``concat(tr, rs)`` that a head of :data:`pipeline.core.catalogue.HEADS` predicts."""
    try:
        return slice(*catalogue.HEADS[head])
    except KeyError:
        raise ValueError(f"unknown head {head!r}; choose one of {', '.join(catalogue.HEADS)}") from None


def head_outputs(head: str) -> int:
    """How many of the four motion values a head predicts (an AffineNet's ``out_features``)."""
    cols = head_columns(head)
    return cols.stop - cols.start


def crop_geometry(width: int, height: int, size: int = NETWORK_SIZE) -> tuple[int, int, int, int]:
    """How a ``width x height`` frame becomes the ``size x size`` network image.

    Returns ``(resized_w, resized_h, x0, y0)``: the frame is resized to
    ``resized_w x resized_h`` (shorter side ``size``, longer side rounded to the parity of
    ``size`` so the crop is centred exactly), then ``[y0:y0+size, x0:x0+size]`` is kept.
    """
    if width < 1 or height < 1:
        raise ValueError(f"frame size must be positive, got {width}x{height}")
    short = min(width, height)

    def scaled(side: int) -> int:
        if side == short:
            return size
        extra = side * size / short - size  # >= 0
        return size + 2 * int(round(extra / 2.0))

    rw, rh = scaled(width), scaled(height)
    return rw, rh, (rw - size) // 2, (rh - size) // 2


def full_frame_geometry(width: int, height: int, size: int = NETWORK_SIZE) -> tuple[int, int]:
    """``(resized_w, resized_h)`` of the full-frame network image: shorter side ``size``,
    longer side the nearest multiple of 4 to the aspect-preserving length."""
    if width < 1 or height < 1:
        raise ValueError(f"frame size must be positive, got {width}x{height}")
    short = min(width, height)
    longer = max(4, 4 * int(round(max(width, height) * size / short / 4.0)))
    return (longer, size) if width >= height else (size, longer)


def network_transform(width: int, height: int, size: int = NETWORK_SIZE) -> np.ndarray:
    """2x3 affine mapping frame pixel coordinates to network-image pixel coordinates.

    Follows OpenCV's resize convention (pixel centres at integers, a pixel of the output
    covers ``1 / scale`` input pixels), so the frame centre maps to the network centre.
    """
    rw, rh, x0, y0 = crop_geometry(width, height, size)
    kx, ky = rw / width, rh / height
    return np.array([[kx, 0.0, 0.5 * kx - 0.5 - x0], [0.0, ky, 0.5 * ky - 0.5 - y0]])


def to_network_gray(frame_bgr: np.ndarray, size: int = NETWORK_SIZE, *, full_frame: bool = False) -> np.ndarray:
    """A BGR (H, W, 3) or grayscale (H, W) uint8 frame as the (size, size) uint8 network image
    (``full_frame``: the whole frame, :func:`full_frame_geometry`)."""
    frame = np.asarray(frame_bgr)
    if frame.dtype != np.uint8 or frame.ndim not in (2, 3) or (frame.ndim == 3 and frame.shape[2] not in (1, 3)):
        raise ValueError(f"expected a BGR (H, W, 3) or grayscale (H, W) uint8 frame, got shape {frame.shape} "
                         f"dtype {frame.dtype}")
    if frame.ndim == 3:
        frame = frame[..., 0] if frame.shape[2] == 1 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    h, w = frame.shape
    if full_frame:
        rw, rh = full_frame_geometry(w, h, size)
        return frame if (rw, rh) == (w, h) else cv2.resize(frame, (rw, rh), interpolation=cv2.INTER_AREA)
    rw, rh, x0, y0 = crop_geometry(w, h, size)
    if (rw, rh) != (w, h):
        frame = cv2.resize(frame, (rw, rh), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(frame[y0:y0 + size, x0:x0 + size])


def derain_width(height: int, width: int) -> int:
    """Opening width for an image of this size: :data:`DERAIN_WIDTH` at a 256-pixel shorter
    side, scaled with it (odd, at least 3), so the same streaks go at every resolution."""
    k = int(round(DERAIN_WIDTH * min(height, width) / NETWORK_SIZE))
    return max(3, k if k % 2 else k + 1)


def flow_image(gray: np.ndarray) -> np.ndarray:
    """The image the flow is computed on: ``gray`` with thin bright streaks opened away
    (a ``1 x derain_width`` grey opening)."""
    gray = np.asarray(gray)
    return cv2.morphologyEx(gray, cv2.MORPH_OPEN, np.ones((1, derain_width(*gray.shape[:2])), np.uint8))


#: Side of the square opening of :func:`declutter`, as a fraction of the shorter side.
DECLUTTER_FRACTION = 0.04


def declutter(gray: np.ndarray) -> np.ndarray:
    """``gray`` with every bright structure narrower than ~4 % of the shorter side opened away.

    A grey opening with a square element (separable: cheap) of side ``DECLUTTER_FRACTION``
    times the shorter side (odd, at least 3): rain streaks *and* round snow flakes or hail
    go, the scene's larger structures stay. Measured on the exact yardstick's coherent snow
    (480x270, flakes up to ~10 px), KLT's pair error falls from 5.0 px to 0.25 px on it;
    on clean frames it costs a few hundredths of a pixel, so the estimator also tracks the
    lightly derained image and keeps the better fit (:mod:`pipeline.estimation.flowfit`).
    """
    gray = np.asarray(gray)
    k = max(3, int(round(DECLUTTER_FRACTION * min(gray.shape[:2]))) | 1)
    return cv2.morphologyEx(gray, cv2.MORPH_OPEN, np.ones((k, k), np.uint8))


#: FlowFitNet (the default learned estimator) sees the full frame at this shorter side, and
#: the flow of :func:`fit_flow` between decluttered images.
FLOWFIT_SIZE = 96
FLOWFIT_FLOW = "dis-ultrafast"


def fit_flow(gray_i: np.ndarray, gray_j: np.ndarray, *, decluttered: bool = False) -> np.ndarray:
    """The flow FlowFitNet fits: ``(2, H, W)`` float32 between the :func:`declutter` ed images
    (``decluttered=True``: they already are), DIS with the ``FLOWFIT_FLOW`` preset."""
    if not decluttered:
        gray_i, gray_j = declutter(gray_i), declutter(gray_j)
    return estimate_flow(gray_i, gray_j, method=FLOWFIT_FLOW)


def network_flow(gray_i: np.ndarray, gray_j: np.ndarray, *, method: str = DEFAULT_FLOW_METHOD,
                 prepared: bool = False) -> np.ndarray:
    """Flow ``(2, S, S)`` float32 (network pixels) between two network images, on their :func:`flow_image`
    (``prepared=True``: they already are)."""
    if not prepared:
        gray_i, gray_j = flow_image(gray_i), flow_image(gray_j)
    return estimate_flow(gray_i, gray_j, method=method)


def make_input(gray_i: np.ndarray, gray_j: np.ndarray, flow: np.ndarray | None) -> np.ndarray:
    """Network input ``[v_i / 255; v_{i+1} / 255; flow / FLOW_SCALE]``.

    Parameters
    ----------
    gray_i, gray_j : (S, S) uint8 network images of frames i and i + 1 ((H, W) full-frame ones).
    flow : (2, S, S) flow i -> i+1 in network pixels (any float dtype; NaN -> 0), or
        ``None`` for the grayscale-only ablation.

    Returns
    -------
    (4, S, S) float32, or (2, S, S) when ``flow`` is None ((4, H, W) / (2, H, W) full frame).
    """
    gray_i, gray_j = np.asarray(gray_i), np.asarray(gray_j)
    if gray_i.ndim != 2 or gray_i.shape != gray_j.shape:
        raise ValueError(f"expected two (H, W) network images, got {gray_i.shape} and {gray_j.shape}")
    if flow is not None:
        flow = np.asarray(flow)
        if flow.shape != (2,) + gray_i.shape:
            raise ValueError(f"flow must have shape (2, {gray_i.shape[0]}, {gray_i.shape[1]}), got {flow.shape}")
    # written into one buffer (no per-channel temporaries: this runs once per pair)
    out = np.empty((2 if flow is None else 4,) + gray_i.shape, np.float32)
    np.divide(gray_i, np.float32(255.0), out=out[0], dtype=np.float32)
    np.divide(gray_j, np.float32(255.0), out=out[1], dtype=np.float32)
    if flow is not None:
        np.divide(flow, np.float32(FLOW_SCALE), out=out[2:], dtype=np.float32, casting="unsafe")
        np.nan_to_num(out[2:], copy=False, nan=0.0, posinf=0.0, neginf=0.0)
    return out


def params_to_targets(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Motions ``(..., 4)`` -> normalised targets ``tr (..., 2)`` and ``rs (..., 2)`` (float64)."""
    params = np.asarray(params, dtype=np.float64)
    if params.shape[-1] != 4:
        raise ValueError(f"motion parameters need a last axis of 4 (tx, ty, theta, s), got {params.shape}")
    tr = params[..., :2] * (NETWORK_SIZE / TR_SCALE)
    rs = np.stack([np.rad2deg(params[..., 2]) / RS_THETA_SCALE, (params[..., 3] - 1.0) * RS_SCALE_SCALE], axis=-1)
    return tr, rs


def targets_to_params(tr: np.ndarray, rs: np.ndarray) -> np.ndarray:
    """Inverse of :func:`params_to_targets`: ``tr (..., 2)``, ``rs (..., 2)`` -> motions ``(..., 4)``."""
    tr = np.asarray(tr, dtype=np.float64)
    rs = np.asarray(rs, dtype=np.float64)
    if tr.shape[-1] != 2 or rs.shape[-1] != 2:
        raise ValueError(f"tr and rs need a last axis of 2, got {tr.shape} and {rs.shape}")
    lead = np.broadcast_shapes(tr.shape[:-1], rs.shape[:-1])
    out = np.empty(lead + (4,))
    out[..., :2] = tr * (TR_SCALE / NETWORK_SIZE)
    out[..., 2] = np.deg2rad(rs[..., 0] * RS_THETA_SCALE)
    out[..., 3] = 1.0 + rs[..., 1] / RS_SCALE_SCALE
    return out
