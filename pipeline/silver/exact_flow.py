"""Exact flow of the static scene from the renderer's depth and poses (ground truth for flow).

:func:`exact_static_flow` gives the flow of :mod:`pipeline.core.flow`'s layout at frame
resolution (:func:`pipeline.training.data.flow_on_network_crop` resamples it onto the
network crop, to score the flow caches against the truth); :func:`visible_static_flow`
masks what frame i+1 does not show (:func:`pipeline.silver.generate.render_flow_truth`
reads a rendered video's frames with it: the flow network's training and test data).
"""

from __future__ import annotations

import numpy as np

from pipeline.silver.world import GL_TO_CV


def _check_intrinsics(K: np.ndarray) -> np.ndarray:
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
    depth0 = np.asarray(depth0, dtype=np.float64)
    if depth0.ndim != 2:
        raise ValueError(f"depth must be (H, W), got {depth0.shape}")
    h, w = depth0.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    return exact_static_flow_at(depth0, xs, ys, pose0, pose1, K, K1)


def exact_static_flow_at(depth: np.ndarray, xs: np.ndarray, ys: np.ndarray, pose0: np.ndarray,
                         pose1: np.ndarray, K: np.ndarray, K1: np.ndarray | None = None) -> np.ndarray:
    """:func:`exact_static_flow` at chosen pixels only: ``depth``, ``xs``, ``ys`` of one shape
    (frame i's depth at pixel centres ``(xs, ys)``); returns ``(2, *shape)`` float32, the same
    values :func:`exact_static_flow` gives at those pixels."""
    depth0 = np.asarray(depth, dtype=np.float64)
    xs = np.asarray(xs, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    if xs.shape != depth0.shape or ys.shape != depth0.shape:
        raise ValueError(f"depth and pixel coordinates must share a shape, got {depth0.shape}, {xs.shape}, {ys.shape}")
    u1, v1, _, valid = _project(depth0, xs, ys, pose0, pose1, K, K1)
    flow = np.stack([u1 - xs, v1 - ys]).astype(np.float32)
    flow[:, ~valid] = np.nan
    return flow


def _project(depth0: np.ndarray, xs: np.ndarray, ys: np.ndarray, pose0, pose1, K, K1):
    """Pixels ``(xs, ys)`` of frame i at ``depth0`` seen from camera i+1: ``(u1, v1, z1, valid)``."""
    K = _check_intrinsics(K)
    K1 = K if K1 is None else _check_intrinsics(K1)
    pose0 = np.asarray(pose0, dtype=np.float64)
    pose1 = np.asarray(pose1, dtype=np.float64)
    if pose0.shape != (4, 4) or pose1.shape != (4, 4):
        raise ValueError(f"poses must be (4, 4), got {pose0.shape} and {pose1.shape}")
    shape = depth0.shape
    valid = np.isfinite(depth0) & (depth0 > 0)
    z = np.where(valid, depth0, 1.0)
    # OpenCV camera coordinates of frame i.
    cam0 = np.stack([(xs - K[0, 2]) / K[0, 0] * z, (ys - K[1, 2]) / K[1, 1] * z, z], axis=-1).reshape(-1, 3)
    # cv camera i -> cv camera i+1 in one matrix.
    rel = GL_TO_CV @ np.linalg.inv(pose1) @ pose0 @ GL_TO_CV
    cam1 = cam0 @ rel[:3, :3].T + rel[:3, 3]
    z1 = cam1[:, 2]
    valid &= (z1 > 0).reshape(shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        u1 = (cam1[:, 0] / z1 * K1[0, 0] + K1[0, 2]).reshape(shape)
        v1 = (cam1[:, 1] / z1 * K1[1, 1] + K1[1, 2]).reshape(shape)
    return u1, v1, z1.reshape(shape), valid


#: :func:`visible_static_flow`: a point is the same surface in frame i+1 when the depth
#: there is within this fraction of its predicted depth (plus :data:`DEPTH_TOL_M`).
DEPTH_TOL, DEPTH_TOL_M = 0.03, 0.05


def visible_static_flow(depth0: np.ndarray, depth1: np.ndarray, pose0: np.ndarray, pose1: np.ndarray,
                        K: np.ndarray, K1: np.ndarray | None = None) -> np.ndarray:
    """:func:`exact_static_flow`, NaN wherever frame i+1 does not show the same static point.

    A pixel keeps its flow when its point lands inside frame i+1 and frame i+1's depth at
    one of the four pixels around the landing point agrees with the point's predicted depth
    (within ``DEPTH_TOL`` of it, plus ``DEPTH_TOL_M``). That removes occlusions, points
    leaving the frame and, for the most part, moving people and cars: the static-scene flow
    is wrong for them, and where they moved the depth no longer matches (a mover sliding
    along its own flat side can pass; the training loss is robust to the few that do).

    Parameters
    ----------
    depth0, depth1 : (H, W) depths of frames i and i+1 (metres, 0 = sky).
    pose0, pose1, K, K1 : as :func:`exact_static_flow`.

    Returns
    -------
    (2, H, W) float32 flow, NaN where not visible as the same static point.
    """
    depth0 = np.asarray(depth0, dtype=np.float64)
    depth1 = np.asarray(depth1, dtype=np.float64)
    if depth0.ndim != 2 or depth1.shape != depth0.shape:
        raise ValueError(f"depths must be two (H, W) arrays of one shape, got {depth0.shape} and {depth1.shape}")
    h, w = depth0.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    u1, v1, z1, valid = _project(depth0, xs, ys, pose0, pose1, K, K1)
    with np.errstate(invalid="ignore"):
        valid &= (u1 >= 0) & (u1 <= w - 1) & (v1 >= 0) & (v1 <= h - 1)
    u0 = np.clip(np.floor(np.nan_to_num(u1)), 0, w - 2).astype(np.intp)
    v0 = np.clip(np.floor(np.nan_to_num(v1)), 0, h - 2).astype(np.intp)
    tol = DEPTH_TOL * z1 + DEPTH_TOL_M
    seen = np.zeros_like(valid)
    for dy in (0, 1):
        for dx in (0, 1):
            d = depth1[v0 + dy, u0 + dx]
            seen |= (d > 0) & (np.abs(d - z1) <= tol)
    valid &= seen
    flow = np.stack([u1 - xs, v1 - ys]).astype(np.float32)
    flow[:, ~valid] = np.nan
    return flow

