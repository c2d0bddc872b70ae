"""The optical-flow convention: the only module that defines the layout of a flow field.

A flow field is a ``numpy`` array of shape ``(2, H, W)``, dtype ``float32``:

- channel 0 is ``u`` (x displacement, pixels, positive = right),
- channel 1 is ``v`` (y displacement, pixels, positive = down),
- it points **from frame i to frame i + 1**: the pixel centre ``p = (x, y)`` of frame ``i``
  (OpenCV pixel coordinates, as in :mod:`pipeline.motion`: centres at integers) moves to
  ``p + flow[:, y, x]`` in frame ``i + 1``,
- ``NaN`` (in both channels) where the flow is undefined (sky, points that end behind the
  camera, pixels an estimator could not match). A flow that points outside the frame is
  still defined.

OpenCV (``cv2.calcOpticalFlowFarneback``, ``cv2.remap`` helpers, ``.flo`` writers) uses
``(H, W, 2)``; convert at that boundary with :func:`to_hwc` / :func:`from_hwc` and nowhere
else. Networks take the channels-first layout as is.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
    "check_flow",
    "to_hwc",
    "from_hwc",
    "end_point_error",
    "exact_static_flow",
    "flow_to_color",
]


def check_flow(flow: np.ndarray, height: int | None = None, width: int | None = None) -> np.ndarray:
    """Validate that ``flow`` is a ``(2, H, W)`` floating-point field (optionally of a given size).

    Returns the array unchanged; raises ``ValueError`` naming the offending shape/dtype.
    """
    if not isinstance(flow, np.ndarray):
        raise ValueError(f"flow must be a numpy array of shape (2, H, W), got {type(flow).__name__}")
    if flow.ndim != 3 or flow.shape[0] != 2:
        hint = " (looks like OpenCV's (H, W, 2): use flow.from_hwc)" if flow.ndim == 3 and flow.shape[-1] == 2 else ""
        raise ValueError(f"flow must have shape (2, H, W), got {flow.shape}{hint}")
    if not np.issubdtype(flow.dtype, np.floating):
        raise ValueError(f"flow must be floating point, got dtype {flow.dtype}")
    if (height is not None and flow.shape[1] != height) or (width is not None and flow.shape[2] != width):
        raise ValueError(f"flow has shape {flow.shape}, expected (2, {height}, {width})")
    return flow


def to_hwc(flow: np.ndarray) -> np.ndarray:
    """``(2, H, W)`` -> OpenCV's ``(H, W, 2)`` float32 (contiguous)."""
    check_flow(flow)
    return np.ascontiguousarray(np.moveaxis(flow, 0, -1), dtype=np.float32)


def from_hwc(arr: np.ndarray) -> np.ndarray:
    """OpenCV's ``(H, W, 2)`` -> ``(2, H, W)`` float32 (contiguous)."""
    arr = np.asarray(arr)
    if arr.ndim != 3 or arr.shape[2] != 2:
        raise ValueError(f"expected an OpenCV flow of shape (H, W, 2), got {arr.shape}")
    return np.ascontiguousarray(np.moveaxis(arr, -1, 0), dtype=np.float32)


def end_point_error(pred: np.ndarray, true: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean end-point error ``|pred - true|`` in pixels over pixels where both are finite
    (and ``mask`` is True, if given; ``mask`` is ``(H, W)`` boolean).

    Returns ``nan`` when no pixel qualifies.
    """
    check_flow(pred)
    check_flow(true, pred.shape[1], pred.shape[2])
    diff = pred.astype(np.float64) - true.astype(np.float64)
    valid = np.all(np.isfinite(diff), axis=0)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != pred.shape[1:]:
            raise ValueError(f"mask has shape {mask.shape}, expected {pred.shape[1:]}")
        valid &= mask
    if not valid.any():
        return float("nan")
    return float(np.mean(np.hypot(diff[0][valid], diff[1][valid])))


def _check_K(K: np.ndarray) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"intrinsics K must be (3, 3), got {K.shape}")
    return K


def exact_static_flow(depth0: np.ndarray, pose0: np.ndarray, pose1: np.ndarray, K: np.ndarray,
                      K1: np.ndarray | None = None) -> np.ndarray:
    """Exact flow frame i -> i+1 of the *static* scene, from frame i's depth and both poses.

    Every pixel centre of frame ``i`` is unprojected with its depth (metres along the optical
    axis, as the renderer writes it; ``0`` = sky), moved to world space with ``pose0``
    (4x4 camera-to-world, OpenGL convention, see :mod:`pipeline.silver.world`) and projected
    into the camera ``pose1``.

    The result is exact for geometry that does not move. Pixels showing a moving object
    (car, person) get the flow the *camera motion alone* would give them, which is wrong
    for that object: this function does not know which pixels are dynamic, so the caller
    masks them (e.g. with the renderer's dynamic-object mask) before scoring or fitting.

    Parameters
    ----------
    depth0 : (H, W) depth of frame i, metres, 0 where nothing was hit.
    pose0, pose1 : (4, 4) camera-to-world poses of frames i and i+1.
    K : (3, 3) intrinsics of frame i. ``K1`` : intrinsics of frame i+1 (zoom), default ``K``.

    Returns
    -------
    (2, H, W) float32 flow; NaN where depth is 0/non-finite or the point lands behind
    camera i+1.
    """
    from .silver.world import GL_TO_CV  # lazy: keeps trimesh out of flow-only imports

    depth0 = np.asarray(depth0, dtype=np.float64)
    if depth0.ndim != 2:
        raise ValueError(f"depth must be (H, W), got {depth0.shape}")
    K = _check_K(K)
    K1 = K if K1 is None else _check_K(K1)
    pose0 = np.asarray(pose0, dtype=np.float64)
    pose1 = np.asarray(pose1, dtype=np.float64)
    if pose0.shape != (4, 4) or pose1.shape != (4, 4):
        raise ValueError(f"poses must be (4, 4), got {pose0.shape} and {pose1.shape}")
    h, w = depth0.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    valid = np.isfinite(depth0) & (depth0 > 0)
    z = np.where(valid, depth0, 1.0)
    # OpenCV camera coordinates of frame i.
    cam0 = np.stack([(xs - K[0, 2]) / K[0, 0] * z, (ys - K[1, 2]) / K[1, 1] * z, z], axis=-1).reshape(-1, 3)
    # cv camera i -> cv camera i+1 in one matrix.
    rel = GL_TO_CV @ np.linalg.inv(pose1) @ pose0 @ GL_TO_CV
    cam1 = cam0 @ rel[:3, :3].T + rel[:3, 3]
    z1 = cam1[:, 2]
    valid &= (z1 > 0).reshape(h, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        u1 = (cam1[:, 0] / z1 * K1[0, 0] + K1[0, 2]).reshape(h, w)
        v1 = (cam1[:, 1] / z1 * K1[1, 1] + K1[1, 2]).reshape(h, w)
    flow = np.stack([u1 - xs, v1 - ys]).astype(np.float32)
    flow[:, ~valid] = np.nan
    return flow


def flow_to_color(flow: np.ndarray, max_magnitude: float | None = None) -> np.ndarray:
    """HSV visualisation as BGR uint8 ``(H, W, 3)``: hue = direction, value = magnitude.

    Direction follows OpenCV's angle of ``(u, v)`` (y down). Magnitude is scaled by
    ``max_magnitude`` (default: the largest finite magnitude). Undefined pixels are black.
    """
    check_flow(flow)
    u = flow[0].astype(np.float32)
    v = flow[1].astype(np.float32)
    finite = np.isfinite(u) & np.isfinite(v)
    u = np.where(finite, u, 0.0).astype(np.float32)
    v = np.where(finite, v, 0.0).astype(np.float32)
    mag, ang = cv2.cartToPolar(u, v, angleInDegrees=True)
    if max_magnitude is None:
        max_magnitude = float(mag[finite].max()) if finite.any() else 0.0
    scale = 255.0 / max_magnitude if max_magnitude > 0 else 0.0
    hsv = np.zeros(flow.shape[1:] + (3,), np.uint8)
    hsv[..., 0] = (ang / 2.0).astype(np.uint8) % 180
    hsv[..., 1] = 255
    hsv[..., 2] = np.clip(mag * scale, 0, 255).astype(np.uint8)
    hsv[~finite] = 0
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
