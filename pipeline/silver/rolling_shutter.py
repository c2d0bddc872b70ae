"""Rolling-shutter Silver videos: frames whose rows are exposed one after another, with exact
per-row-band ground truth (for measuring rolling-shutter, "jello", correction).

Timing
------
Row ``y`` of frame ``i`` (``H`` rows) is exposed at ``t_i + readout_s * y / H`` with
``t_i = i / fps`` (:func:`row_times`); the frame's mid-exposure instant is
``t_i + readout_s / 2`` (the estimator's :meth:`~pipeline.estimation.rolling_shutter.ShutterPath.mid_exposure`).
Every pose comes from :func:`pipeline.silver.camera.camera_trajectory` at those instants
(``times=``): the camera is an analytic function of time, so a row's pose is exact.

Rendering (:func:`render_rolling_frame`)
----------------------------------------
The frame is rendered at ``render_bands`` instants, the exposure times of the centre rows
of equal row bands (:func:`pipeline.core.geometry.band_centres`). Each output
row is then built at its *own* pose from the render nearest in time: its pixel rays, at
the depth the band render sees along them (a fixed point of a few steps: ray -> band pixel
-> band depth -> depth along the ray), are projected into the band camera and the band's
colour is sampled there bilinearly; sky (depth 0) is infinitely far, so it moves by the
rotation alone. The output depth is that point's depth along the row camera's axis. A
row whose pose equals its band's is copied, so a readout of 0 gives the global-shutter
render bit for bit (and renders each frame once). What this cannot reproduce is what the
band camera did not see (a sliver of disocclusion at depth edges, the frame border:
replicated), movers moving within half a band's time, and the bilinear resampling blur.

Measured against :func:`render_rows_brute_force` (every row rendered at its own instant and
pose), 96x54 frames, ``sample_recipe`` seeds 3, 5, 8, 11 at complexity 0.25, frames 0, 5 and
10, readout 1/fps = 41.7 ms (the longest allowed). With 10 render bands the colour differs by
0.25 grey levels mean absolute (BGR, 0-255; worst frame 0.59) and the rows are misregistered
by 0.020 px (worst 0.056; a least-squares translation of each tenth of the rows against the
reference); 6 bands: 0.40 (0.94) grey levels, 0.027 px. For scale, the global-shutter frame at
mid-exposure differs by 1.48 grey levels and 0.22 px. Most of the colour difference is the
renderer's own aliasing, not geometry: single-sample rasterisation and texture sampling
change by that much between poses a hundredth of a pixel apart (taking each row unwarped
from the nearest band render differs by 0.21, with 0.019 px; with 2 bands the reprojection
is misregistered by 0.071 px against 0.105 px unwarped). Depth: the same surface almost
everywhere (median relative difference below 1e-4; 0.6 % of the pixels, at depth edges,
off by more than 1 %). Cost a frame with 10 bands on two CPU cores: 0.085 s at 96x54, 0.39 s
at 456x256 (10 renders; the reprojection is ~10 % of it); the band truth 0.03 s a pair.

Ground truth (:func:`band_truth`)
---------------------------------
For a pair (i, i+1) and the pixels of row band ``k`` of frame i (equal hard bands centred
on :func:`~pipeline.core.geometry.band_centres`, every ``grid_step`` px): each
pixel is unprojected with its depth and *its row's* pose; where it lands in frame i+1,
whose rows are exposed at their own times, is the fixed point ``v = proj(pose_{i+1}(v))``
(a few iterations; poses between rows are interpolated linearly from the per-row table,
the chord of a rotation over one row: below 1e-6 px, estimated, at 40 ms readouts).
``local_params[k]`` is the similarity fitted to those correspondences
(:func:`pipeline.core.motion.fit_similarity`). A similarity fitted to one band of a 3-D
scene also holds the band's perspective and parallax (a pan's keystone
gives every band a different rotation), which a global-shutter pair shows as well, so the
reported band motion is the pair's exact global similarity between the mid-exposure poses
(:func:`pipeline.silver.ground_truth.exact_pair_motions`) plus what the rolling shutter
changes in band ``k``: ``params[k] = G + (L_rs[k] - L_mid[k])`` in additive coordinates
(:func:`pipeline.core.motion.to_additive`), ``L_mid`` the same band fit with every row of
both frames at its frame's mid-exposure pose, on the same points. With a readout of 0 the
difference vanishes exactly and every band is the pair's exact global motion; with a
readout, band k's motion spans the instants of its mean rows ``rows0[k]`` (frame i) and
``rows1[k]`` (frame i+1), the meaning of :class:`~pipeline.estimation.rolling_shutter.BandMotions`.

Files (:func:`render_rolling_video`): those of :func:`pipeline.silver.generate.render_video`
(``frames.mp4`` with the weather applied at each frame's mid-exposure pose and time;
``camera.npz``'s ``poses``, ``smooth_poses`` and ``times`` at mid-exposure, plus
``frame_times``, ``readout_s``, ``row_times`` (N, H), ``band_times`` (N, B),
``band_poses`` (N, B, 4, 4)) and ``band_motion.npz``: ``params`` (N-1, K, 4),
``local_params`` (N-1, K, 4), ``rows0``, ``rows1`` (N-1, K), ``n_points`` (N-1, K),
``global_params`` (N-1, 4), ``readout_s``, ``width``, ``height``. :func:`check_band_motion`
validates such a file.
"""

from __future__ import annotations

import os
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from pipeline.core import motion
from pipeline.core.atomic import atomic_save_npz
from pipeline.core.geometry import band_centres, corner_distances
from pipeline.core.layout import SyntheticVideo
from pipeline.silver.recipe import SceneRecipe
from pipeline.silver.world import GL_TO_CV

#: Row bands of the truth: the rolling-shutter estimator's ``BAND_COUNT`` (a test keeps
#: them equal; Silver stands on core alone and does not import the estimator).
BAND_COUNT_TRUTH = 10
#: Render instants per frame (bands over the readout). Measured (module docstring): 10 bands
#: are within 0.02 px of rendering every row; fewer cost less (each band is one render).
RENDER_BANDS = 10
#: Fixed-point steps of the per-row reprojection (a row and its band render are at most half
#: a band apart in time, so the depth along the ray settles in one or two).
REPROJECT_STEPS = 3
#: Fixed-point steps of the landing row in frame i+1 (the map contracts by the vertical image
#: speed times readout / H per step: well below 0.1 for walking footage).
LANDING_STEPS = 8
#: Four neighbouring pixels whose inverse depths are affine to this fraction lie on one
#: plane (bilinear inverse depth); otherwise the nearest is taken (no depth across an edge).
SAME_SURFACE = 0.01
#: :func:`check_band_motion`: a pair's mean band motion may differ from its global motion by
#: this fraction of the frame's short side at the corners (the bands' instants average to the
#: mid-exposure instants only to first order; measured at most 0.0023 at a 41.7 ms readout,
#: seeds 3, 8, 11).
BAND_MEAN_TOL = 0.01


# --------------------------------------------------------------------------- timing

def row_times(frame_times: np.ndarray, readout_s: float, height: int) -> np.ndarray:
    """Exposure instants of every row.

    Parameters
    ----------
    frame_times : (N,) frame start times ``t_i`` (s).
    readout_s : time from the first row's exposure to the row below the last's (s).
    height : rows ``H``.

    Returns
    -------
    (N, H) float64 ``t_i + readout_s * y / H``.
    """
    t = np.asarray(frame_times, dtype=np.float64).reshape(-1)
    return t[:, None] + float(readout_s) * (np.arange(int(height), dtype=np.float64) / int(height))[None, :]


def _check_readout(readout_s: float, fps: float) -> float:
    r = float(readout_s)
    if not np.isfinite(r) or r < 0 or r > 1.0 / float(fps) + 1e-12:
        raise ValueError(f"readout must lie in [0, 1/fps = {1.0 / fps:.4f}] s, got {readout_s}")
    return r


@dataclass(frozen=True)
class ShutterTimeline:
    """The instants and poses of one rolling-shutter video (N frames, H rows, B render bands).

    Attributes
    ----------
    readout_s : readout (s).
    frame_times : (N,) ``i / fps``.
    row_times, row_poses : (N, H) and (N, H, 4, 4) each row's instant and camera-to-world pose.
    band_rows : (B,) rows whose instants are rendered.
    band_times, band_poses : (N, B) and (N, B, 4, 4).
    mid_times, mid_poses, mid_smooth_poses : (N,), (N, 4, 4), (N, 4, 4) at mid-exposure.
    K : (3, 3) OpenCV intrinsics.
    """

    readout_s: float
    frame_times: np.ndarray
    row_times: np.ndarray
    row_poses: np.ndarray
    band_rows: np.ndarray
    band_times: np.ndarray
    band_poses: np.ndarray
    mid_times: np.ndarray
    mid_poses: np.ndarray
    mid_smooth_poses: np.ndarray
    K: np.ndarray


def shutter_timeline(recipe: SceneRecipe, route: np.ndarray, readout_s: float, *,
                     render_bands: int = RENDER_BANDS, start_m: float = 0.0) -> ShutterTimeline:
    """Every instant of a rolling-shutter video of ``recipe`` and the camera there.

    All instants go through one :func:`~pipeline.silver.camera.camera_trajectory` call, sorted
    and deduplicated: equal instants get bit-identical poses (with a readout of 0 every row's
    pose *is* the frame's global-shutter pose) and the heading unwraps along one sequence.

    Parameters
    ----------
    recipe, route, start_m : as :func:`~pipeline.silver.camera.camera_trajectory`.
    readout_s : readout (s), in ``[0, 1 / fps]``.
    render_bands : instants rendered per frame (B).
    """
    from pipeline.silver.camera import camera_trajectory

    readout_s = _check_readout(readout_s, recipe.fps)
    n, h = int(recipe.n_frames), int(recipe.height)
    frames = np.arange(n, dtype=np.float64) / float(recipe.fps)
    rows = row_times(frames, readout_s, h)
    band_rows = band_centres(h, int(render_bands))
    bands = frames[:, None] + readout_s * (band_rows / h)[None, :]
    mids = frames + 0.5 * readout_s
    everything = np.concatenate([rows.ravel(), bands.ravel(), mids])
    instants, where = np.unique(everything, return_inverse=True)
    track = camera_trajectory(recipe, route, start_m=start_m, times=instants)
    poses = track.poses[where]
    a, b = rows.size, rows.size + bands.size
    return ShutterTimeline(readout_s=readout_s, frame_times=frames, row_times=rows,
                           row_poses=poses[:a].reshape(n, h, 4, 4), band_rows=band_rows, band_times=bands,
                           band_poses=poses[a:b].reshape(n, len(band_rows), 4, 4), mid_times=mids,
                           mid_poses=poses[b:], mid_smooth_poses=track.smooth_poses[where[b:]], K=track.K)


# --------------------------------------------------------------------------- rendering

def _sample_depth(depth: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Depth at sub-pixel positions: bilinear in inverse depth on a plane, nearest elsewhere.

    On a plane the inverse depth is affine in pixel coordinates, so four neighbours whose
    inverse depths are affine (``i00 + i11 = i01 + i10`` within :data:`SAME_SURFACE` of
    their size) are interpolated exactly; across an edge or next to sky the nearest pixel
    is taken (no depth halfway between two surfaces).

    Parameters
    ----------
    depth : (H, W) metres, 0 = sky.
    u, v : (...) pixel positions (clamped to the frame).

    Returns
    -------
    (...) float64 depth.
    """
    h, w = depth.shape
    u = np.clip(np.nan_to_num(u), 0.0, w - 1.0)
    v = np.clip(np.nan_to_num(v), 0.0, h - 1.0)
    x0 = np.minimum(np.floor(u).astype(np.intp), max(w - 2, 0))
    y0 = np.minimum(np.floor(v).astype(np.intp), max(h - 2, 0))
    fx, fy = u - x0, v - y0
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    d = [depth[y0, x0], depth[y0, x1], depth[y1, x0], depth[y1, x1]]
    inv = [np.divide(1.0, q, out=np.zeros(q.shape), where=q > 0) for q in d]
    lo = np.minimum(np.minimum(d[0], d[1]), np.minimum(d[2], d[3]))
    top = np.maximum(np.maximum(inv[0], inv[1]), np.maximum(inv[2], inv[3]))
    planar = (lo > 0) & (np.abs(inv[0] + inv[3] - inv[1] - inv[2]) <= SAME_SURFACE * top)
    bilinear = (inv[0] * (1 - fx) + inv[1] * fx) * (1 - fy) + (inv[2] * (1 - fx) + inv[3] * fx) * fy
    nearest = depth[np.rint(v).astype(np.intp), np.rint(u).astype(np.intp)].astype(np.float64)
    return np.where(planar, np.divide(1.0, bilinear, out=np.zeros(bilinear.shape), where=planar), nearest)


def _reproject_rows(bgr: np.ndarray, depth: np.ndarray, band_pose: np.ndarray, row_poses: np.ndarray,
                    rows: np.ndarray, K: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``rows`` of the frame seen from their own poses, built from one band render.

    Parameters
    ----------
    bgr, depth : (H, W, 3) uint8 and (H, W) float32 band render.
    band_pose : (4, 4) its camera-to-world pose; ``row_poses`` : (R, 4, 4) the rows'.
    rows : (R,) row indices; K : (3, 3); steps : fixed-point steps of the depth along each ray.

    Returns
    -------
    (R, W, 3) uint8 colour and (R, W) float32 depth of those rows.
    """
    h, w = depth.shape
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    # row camera (OpenCV) -> band camera (OpenCV), one matrix per row, as exact_flow._project
    rel = GL_TO_CV @ np.linalg.inv(band_pose) @ row_poses @ GL_TO_CV           # (R, 4, 4)
    back = np.linalg.inv(rel)                                                  # band -> row
    xs = np.arange(w, dtype=np.float64)
    ray = np.stack(np.broadcast_arrays(((xs - cx) / fx)[None, :], ((rows.astype(np.float64) - cy) / fy)[:, None],
                                       np.ones((1, 1))), axis=-1)              # (R, W, 3), z = 1
    turned = np.einsum("rij,rwj->rwi", rel[:, :3, :3], ray)
    shift = rel[:, None, :3, 3]
    # inverse depth along the row's ray (0: sky, infinitely far); start with the band's own
    d0 = depth[rows].astype(np.float64)
    inv_d = np.divide(1.0, d0, out=np.zeros_like(d0), where=d0 > 0)

    def band_pixel(inv):
        q = turned + shift * inv[..., None]            # band-camera point / row depth
        z = np.maximum(q[..., 2], 1e-12)
        return fx * q[..., 0] / z + cx, fy * q[..., 1] / z + cy

    for _ in range(steps):
        u, v = band_pixel(inv_d)
        db = _sample_depth(depth, u, v)
        # that band point's depth along the row camera's axis
        pb = np.stack([(u - cx) / fx * db, (v - cy) / fy * db, db], axis=-1)
        z_row = np.einsum("rj,rwj->rw", back[:, 2, :3], pb) + back[:, None, 2, 3]
        inv_d = np.divide(1.0, z_row, out=np.zeros_like(z_row), where=(db > 0) & (z_row > 0))
    u, v = band_pixel(inv_d)
    colour = cv2.remap(bgr, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_REPLICATE)
    out_depth = np.divide(1.0, inv_d, out=np.zeros_like(inv_d), where=inv_d > 0)
    return colour, out_depth.astype(np.float32)


def render_rolling_frame(renderer, K: np.ndarray, row_poses: np.ndarray, band_poses: np.ndarray,
                         band_times: np.ndarray, *, steps: int = REPROJECT_STEPS
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One rolling-shutter frame: band renders, each row reprojected to its own pose.

    Parameters
    ----------
    renderer : a :class:`pipeline.silver.render.Renderer` (``render(pose, t) -> (bgr, depth)``).
    K : (3, 3) OpenCV intrinsics of the renderer.
    row_poses : (H, 4, 4) camera-to-world pose of every row at its exposure instant.
    band_poses, band_times : (B, 4, 4) and (B,) the render instants, those of the rows
        :func:`~pipeline.core.geometry.band_centres` ``(H, B)``; each row is
        built from the band whose centre row is nearest.
    steps : fixed-point steps of the depth along each row's rays.

    Returns
    -------
    bgr : (H, W, 3) uint8; depth : (H, W) float32 metres along each row's optical axis
    (0 = sky); row_poses : (H, 4, 4) the poses the rows were built at.
    """
    K = np.asarray(K, dtype=np.float64)
    row_poses = np.asarray(row_poses, dtype=np.float64)
    band_poses = np.asarray(band_poses, dtype=np.float64)
    band_times = np.asarray(band_times, dtype=np.float64).reshape(-1)
    h, n_bands = len(row_poses), len(band_poses)
    centres = band_centres(h, n_bands)
    nearest = np.argmin(np.abs(np.arange(h)[:, None] - centres[None, :]), axis=1)
    bgr = depth = None
    last = None
    for b in range(n_bands):
        rows = np.flatnonzero(nearest == b)
        key = (band_poses[b].tobytes(), float(band_times[b]))
        if key != last:  # equal instants (a readout of 0) are rendered once
            band_bgr, band_depth = renderer.render(band_poses[b], float(band_times[b]))
            last = key
        if bgr is None:
            bgr, depth = np.empty_like(band_bgr), np.empty_like(band_depth)
        if not len(rows):
            continue
        same = np.all(row_poses[rows] == band_poses[b], axis=(1, 2))
        bgr[rows[same]], depth[rows[same]] = band_bgr[rows[same]], band_depth[rows[same]]
        moved = rows[~same]
        if len(moved):
            bgr[moved], depth[moved] = _reproject_rows(band_bgr, band_depth, band_poses[b], row_poses[moved],
                                                       moved, K, steps)
    return bgr, depth, row_poses


def render_rows_brute_force(renderer, row_poses: np.ndarray, row_instants: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
    """The reference: every row rendered at its own pose and instant (H renders a frame).

    Parameters
    ----------
    renderer : as :func:`render_rolling_frame`.
    row_poses, row_instants : (H, 4, 4) and (H,).

    Returns
    -------
    (H, W, 3) uint8 colour and (H, W) float32 depth.
    """
    bgr = depth = None
    for y, (pose, t) in enumerate(zip(row_poses, np.asarray(row_instants, dtype=np.float64))):
        c, d = renderer.render(pose, float(t))
        if bgr is None:
            bgr, depth = np.empty_like(c), np.empty_like(d)
        bgr[y], depth[y] = c[y], d[y]
    return bgr, depth


# --------------------------------------------------------------------------- ground truth

def _world_points(depth: np.ndarray, xs: np.ndarray, ys: np.ndarray, poses: np.ndarray,
                  K: np.ndarray) -> np.ndarray:
    """(M, 3) world points of pixels ``(xs, ys)`` (M,) at ``depth`` (M,) seen from ``poses``
    (M, 4, 4) camera-to-world (OpenGL), OpenCV pixel convention as :mod:`.exact_flow`."""
    cam = np.stack([(xs - K[0, 2]) / K[0, 0] * depth, (ys - K[1, 2]) / K[1, 1] * depth, depth], axis=-1)
    to_world = poses @ GL_TO_CV
    return np.einsum("mij,mj->mi", to_world[:, :3, :3], cam) + to_world[:, :3, 3]


def _interpolated(table: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(M, 4, 4) entries of a per-row matrix table (H, 4, 4) at fractional ``rows`` (M,),
    linear between rows and clamped to the frame (``a + f (b - a)``: a constant table is
    returned bit for bit)."""
    h = len(table)
    r = np.clip(np.nan_to_num(rows, nan=0.0), 0.0, h - 1.0)
    i0 = np.minimum(np.floor(r).astype(np.intp), max(h - 2, 0))
    i1 = np.minimum(i0 + 1, h - 1)
    f = (r - i0)[:, None, None]
    return table[i0] + f * (table[i1] - table[i0])


#: Sky (depth 0) is placed this far (m) when a ray is seen from another camera: a direction.
SKY_M = 1.0e6


def view_positions(depth: np.ndarray, xs: np.ndarray, ys: np.ndarray, row_poses: np.ndarray, view_pose: np.ndarray,
                   K: np.ndarray) -> np.ndarray:
    """Where a camera at ``view_pose`` sees what pixels ``(xs, ys)`` of a rolling-shutter
    frame show: each pixel at its depth, seen from its row's pose (sky: a direction).

    Parameters
    ----------
    depth : (H, W) the frame's depth (m, 0 = sky); row_poses : (H, 4, 4) its rows' poses.
    xs, ys : (M,) pixel positions in the frame (sub-pixel, clamped to it).
    view_pose : (4, 4) camera-to-world (OpenGL) of the viewing camera; K : (3, 3).

    Returns
    -------
    (M, 2) pixel positions in the viewing camera (NaN behind it).
    """
    xs, ys = np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    d = _sample_depth(np.asarray(depth, dtype=np.float64), xs, ys)
    world = _world_points(np.where(d > 0, d, SKY_M), xs, ys, _interpolated(np.asarray(row_poses, float), ys), K)
    to_cam = np.linalg.inv(np.asarray(view_pose, dtype=np.float64) @ GL_TO_CV)
    cam = world @ to_cam[:3, :3].T + to_cam[:3, 3]
    z = np.where(cam[:, 2] > 1e-9, cam[:, 2], np.nan)
    return np.column_stack([K[0, 0] * cam[:, 0] / z + K[0, 2], K[1, 1] * cam[:, 1] / z + K[1, 2]])


def land_points(depth: np.ndarray, xs: np.ndarray, ys: np.ndarray, poses0: np.ndarray,
                row_poses1: np.ndarray, K: np.ndarray, *, steps: int = LANDING_STEPS
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where pixels of frame i land in frame i+1 whose rows are exposed at their own times.

    Parameters
    ----------
    depth, xs, ys : (M,) depth (metres, 0 = sky) at pixel centres ``(xs, ys)`` of frame i.
    poses0 : (M, 4, 4) camera-to-world pose of each pixel's row in frame i.
    row_poses1 : (H, 4, 4) pose of every row of frame i+1.
    K : (3, 3) OpenCV intrinsics (both frames).
    steps : fixed-point iterations of the landing row ``v = proj(pose1(v)).y``.

    Returns
    -------
    u1, v1, z1 : (M,) landing position and depth in frame i+1; valid : (M,) bool, False for
    sky, points behind the camera and unconverged rows.
    """
    K = np.asarray(K, dtype=np.float64)
    d = np.asarray(depth, dtype=np.float64)
    xs, ys = np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    world = _world_points(np.where(valid, d, 1.0), xs, ys, np.asarray(poses0, dtype=np.float64), K)
    # world -> OpenCV camera per row of frame i+1; interpolated between rows
    to_cam = GL_TO_CV @ np.linalg.inv(np.asarray(row_poses1, dtype=np.float64))
    v = ys.copy()
    change = np.full(len(xs), np.inf)
    for _ in range(max(int(steps), 1)):
        m = _interpolated(to_cam, v)
        cam = np.einsum("mij,mj->mi", m[:, :3, :3], world) + m[:, :3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            u_new = cam[:, 0] / cam[:, 2] * K[0, 0] + K[0, 2]
            v_new = cam[:, 1] / cam[:, 2] * K[1, 1] + K[1, 2]
        change, v = np.abs(v_new - v), v_new
        if np.all(~np.isfinite(change) | (change < 1e-9)):
            break
    with np.errstate(invalid="ignore"):
        valid &= (cam[:, 2] > 0) & np.isfinite(u_new) & (change <= 1e-4)
    return u_new, v_new, cam[:, 2], valid


@dataclass(frozen=True)
class BandTruth:
    """Exact row-band motions of one pair (i, i+1), K bands.

    Attributes
    ----------
    params : (K, 4) band motions (global motion plus the band's rolling-shutter change).
    local_params : (K, 4) the similarity fitted to the band's own correspondences.
    rows0, rows1 : (K,) mean row of the band's points in frames i and i+1.
    n_points : (K,) correspondences per band (0: unobserved; params = the global motion).
    global_params : (4,) the pair's exact global similarity between mid-exposure poses.
    """

    params: np.ndarray
    local_params: np.ndarray
    rows0: np.ndarray
    rows1: np.ndarray
    n_points: np.ndarray
    global_params: np.ndarray


def _band_fits(src, dst, band, ok, n_bands, width, height, min_points):
    """(K, 4) similarity per band of the ``ok`` correspondences (NaN where too few)."""
    out = np.full((n_bands, 4), np.nan)
    for k in range(n_bands):
        sel = ok & (band == k)
        if sel.sum() >= min_points:
            out[k] = motion.fit_similarity(src[sel], dst[sel], width, height)[0]
    return out


def band_truth(depth0: np.ndarray, row_poses0: np.ndarray, row_poses1: np.ndarray, K: np.ndarray, *,
               reference_poses: tuple[np.ndarray, np.ndarray] | None = None, n_bands: int = BAND_COUNT_TRUTH,
               grid_step: int = 2, min_points: int = 3) -> BandTruth:
    """Exact motion of every row band of frame i into frame i+1 under a rolling shutter.

    Parameters
    ----------
    depth0 : (H, W) depth of frame i (metres along each row's optical axis, 0 = sky).
    row_poses0, row_poses1 : (H, 4, 4) camera-to-world pose of every row of frames i, i+1.
    K : (3, 3) OpenCV intrinsics.
    reference_poses : the frames' mid-exposure poses ((4, 4) each); default the poses of
        their middle rows.
    n_bands : bands K (equal hard bands; centres :func:`band_centres`).
    grid_step : pixel spacing of the points of each band.
    min_points : a band with fewer correspondences is unobserved.

    Returns
    -------
    BandTruth (see the module docstring for the meaning of ``params``).
    """
    from pipeline.silver.ground_truth import exact_pair_motions

    depth0 = np.asarray(depth0)
    h, w = depth0.shape
    if reference_poses is None:
        reference_poses = (row_poses0[h // 2], row_poses1[h // 2])
    ref0, ref1 = (np.asarray(p, dtype=np.float64) for p in reference_poses)
    glob = exact_pair_motions(np.stack([ref0, ref1]), K, w, h, [depth0, depth0])[0][0]  # frame i+1's depth is unused
    gy, gx = np.mgrid[0:h:grid_step, 0:w:grid_step]
    xs, ys = gx.ravel().astype(np.float64), gy.ravel().astype(np.float64)
    d = depth0[gy, gx].ravel()
    band = np.minimum(((ys + 0.5) * n_bands / h).astype(np.intp), n_bands - 1)
    src = np.column_stack([xs, ys])

    def correspondences(poses0, table1):
        u, v, _, ok = land_points(d, xs, ys, poses0, table1, K)
        with np.errstate(invalid="ignore"):
            ok &= (u >= -0.5) & (u < w - 0.5) & (v >= -0.5) & (v < h - 0.5)
        return np.column_stack([u, v]), ok

    dst, ok = correspondences(np.asarray(row_poses0, dtype=np.float64)[gy.ravel()], row_poses1)
    dst_ref, ok_ref = correspondences(np.broadcast_to(ref0, (len(xs), 4, 4)), np.broadcast_to(ref1, (h, 4, 4)))
    both = ok & ok_ref  # the same points for both fits: their difference is the shutter's alone
    local = _band_fits(src, dst, band, both, n_bands, w, h, min_points)
    reference = _band_fits(src, dst_ref, band, both, n_bands, w, h, min_points)
    observed = np.isfinite(local).all(axis=1) & np.isfinite(reference).all(axis=1) & np.isfinite(glob).all()
    params = np.tile(glob, (n_bands, 1))
    if observed.any():
        params[observed] = motion.from_additive(motion.to_additive(glob)[None, :] + motion.to_additive(local[observed])
                                                - motion.to_additive(reference[observed]))
    local = np.where(observed[:, None], local, params)
    centres = band_centres(h, n_bands)
    rows0, rows1, counts = centres.copy(), centres.copy(), np.zeros(n_bands, np.int64)
    for k in np.flatnonzero(observed):
        sel = both & (band == k)
        rows0[k], rows1[k], counts[k] = ys[sel].mean(), dst[sel, 1].mean(), int(sel.sum())
    return BandTruth(params=params, local_params=local, rows0=rows0, rows1=rows1, n_points=counts,
                     global_params=glob)


# --------------------------------------------------------------------------- a video

def render_rolling_video(recipe: SceneRecipe, out_dir: str | os.PathLike, readout_s: float, *,
                         n_bands: int = BAND_COUNT_TRUTH, render_bands: int = RENDER_BANDS, grid_step: int = 2,
                         on_frame: Callable[[int], None] | None = None) -> dict:
    """:func:`pipeline.silver.generate.render_video` with a rolling shutter, plus its band truth.

    Parameters
    ----------
    recipe : the scene; out_dir : the video's folder (:class:`SyntheticVideo` names the files).
    readout_s : readout (s), in ``[0, 1 / fps]``; 0 writes what ``render_video`` writes (and
        the extra arrays).
    n_bands : bands K of ``band_motion.npz``; render_bands : render instants per frame.
    grid_step : pixel spacing of the band truth's points.
    on_frame : called with each frame's index once it is written.

    Returns
    -------
    dict of counts and timings (seconds).
    """
    from pipeline.silver.generate import save_world_files, write_rendered_frames
    from pipeline.silver.scene import build_world
    from pipeline.silver.weather import make_weather

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = SyntheticVideo(out)
    t0 = time.perf_counter()
    world = build_world(recipe)
    tl = shutter_timeline(recipe, world.route, readout_s, render_bands=render_bands)
    weather = make_weather(recipe, tl.K)
    t_build = time.perf_counter() - t0

    def frame(renderer, i: int):
        bgr, d, _ = render_rolling_frame(renderer, tl.K, tl.row_poses[i], tl.band_poses[i], tl.band_times[i])
        # the weather (motion blur included) follows the frame's mid-exposure camera
        return bgr, d, tl.mid_poses[i], float(tl.mid_times[i])

    n, w, h = len(tl.frame_times), recipe.width, recipe.height
    t0 = time.perf_counter()
    depth = write_rendered_frames(recipe, world, tl.K, weather, files, frame, n, on_frame=on_frame)
    t_render = time.perf_counter() - t0
    atomic_save_npz(files.camera, poses=tl.mid_poses, smooth_poses=tl.mid_smooth_poses, K=tl.K, times=tl.mid_times,
                    frame_times=tl.frame_times, readout_s=np.float64(tl.readout_s), row_times=tl.row_times,
                    band_times=tl.band_times, band_poses=tl.band_poses)
    save_world_files(recipe, world, files, depth)
    t0 = time.perf_counter()
    # the truth from the depth as written (float16), so it is reproducible from the files
    truth = video_band_truth(depth, tl, n_bands=n_bands, grid_step=grid_step)
    atomic_save_npz(files.band_motion, **truth, readout_s=np.float64(tl.readout_s), width=np.int64(w),
                    height=np.int64(h))
    t_truth = time.perf_counter() - t0
    return {"frames": n, "width": w, "height": h, "readout_s": tl.readout_s, "render_bands": int(render_bands),
            "n_bands": int(n_bands), "build_s": round(t_build, 2), "render_s": round(t_render, 2),
            "render_fps": round(n / max(t_render, 1e-9), 2), "truth_s": round(t_truth, 2)}


def video_band_truth(depth: np.ndarray, timeline: ShutterTimeline, *, n_bands: int = BAND_COUNT_TRUTH,
                     grid_step: int = 2) -> dict[str, np.ndarray]:
    """:func:`band_truth` of every pair of a video: the arrays of ``band_motion.npz``.

    Parameters
    ----------
    depth : (N, H, W) depth of the frames; timeline : their :class:`ShutterTimeline`.

    Returns
    -------
    dict with ``params``, ``local_params`` (N-1, K, 4), ``rows0``, ``rows1``, ``n_points``
    (N-1, K) and ``global_params`` (N-1, 4).
    """
    n = len(depth)
    m = max(n - 1, 0)
    out = {"params": np.zeros((m, n_bands, 4)), "local_params": np.zeros((m, n_bands, 4)),
           "rows0": np.zeros((m, n_bands)), "rows1": np.zeros((m, n_bands)),
           "n_points": np.zeros((m, n_bands), np.int64), "global_params": np.zeros((m, 4))}
    for i in range(m):
        t = band_truth(np.asarray(depth[i], dtype=np.float32), timeline.row_poses[i], timeline.row_poses[i + 1],
                       timeline.K, reference_poses=(timeline.mid_poses[i], timeline.mid_poses[i + 1]),
                       n_bands=n_bands, grid_step=grid_step)
        for key in out:
            out[key][i] = getattr(t, key)
    return out


# --------------------------------------------------------------------------- check

def check_band_motion(path: str | os.PathLike, *, n_frames: int | None = None, n_bands: int | None = None,
                      tolerance: float = BAND_MEAN_TOL) -> list[str]:
    """Problems of a ``band_motion.npz`` (empty list: fine), for an asset check.

    Checks that it reads, that its arrays are there with matching shapes (``n_frames - 1``
    pairs and ``n_bands`` bands when given), finite, with positive scales and rows inside
    the frame, and that each pair's mean band motion (weighted by ``n_points``, in additive
    coordinates) sends the frame corners within ``tolerance`` x the short side of where the
    pair's global motion sends them. (The bands' instants average to the mid-exposure ones:
    the mean band motion differs from the global one by the camera's acceleration times the
    spread of the band instants, a small fraction of a pixel for walking footage.)

    Parameters
    ----------
    path : the file.
    n_frames, n_bands : expected frames and bands (not checked when None).
    tolerance : fraction of ``min(width, height)``.

    Returns
    -------
    list of one-line problems.
    """
    keys = ("params", "rows0", "rows1", "n_points", "global_params", "width", "height")
    try:
        with np.load(Path(path)) as data:
            missing = [k for k in keys if k not in data.files]
            if missing:
                return [f"{path}: missing arrays {', '.join(missing)}"]
            arr = {k: data[k] for k in keys}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        return [f"{path}: unreadable ({type(exc).__name__}: {exc})"]
    problems: list[str] = []
    params, g = arr["params"], arr["global_params"]
    if params.ndim != 3 or params.shape[-1] != 4:
        return [f"params has shape {params.shape}, expected (pairs, bands, 4)"]
    p, k = params.shape[:2]
    for name in ("rows0", "rows1", "n_points"):
        if arr[name].shape != (p, k):
            problems.append(f"{name} has shape {arr[name].shape}, expected {(p, k)}")
    if g.shape != (p, 4):
        problems.append(f"global_params has shape {g.shape}, expected {(p, 4)}")
    if n_frames is not None and p != max(int(n_frames) - 1, 0):
        problems.append(f"{p} pairs for {n_frames} frames")
    if n_bands is not None and k != int(n_bands):
        problems.append(f"{k} bands, expected {n_bands}")
    if problems:
        return problems
    w, h = int(arr["width"]), int(arr["height"])
    for name in ("params", "rows0", "rows1", "global_params"):
        bad = ~np.isfinite(arr[name])
        if bad.any():
            problems.append(f"{name}: {int(bad.sum())} non-finite values")
    if problems:
        return problems
    if np.any(params[..., 3] <= 0) or np.any(g[:, 3] <= 0):
        problems.append("non-positive scales")
        return problems
    if np.any(arr["n_points"] < 0):
        problems.append("negative point counts")
    for name in ("rows0", "rows1"):
        if np.any(arr[name] < -0.5) or np.any(arr[name] > h - 0.5):
            problems.append(f"{name} outside the frame's rows")
    weights = np.maximum(arr["n_points"], 0).astype(np.float64)
    weights = np.where(weights.sum(axis=1, keepdims=True) > 0, weights, 1.0)
    mean = motion.from_additive((motion.to_additive(params) * weights[..., None]).sum(axis=1)
                                / weights.sum(axis=1)[:, None])
    off = corner_distances(motion.params_to_matrix(mean, w, h), motion.params_to_matrix(g, w, h), w, h).mean(axis=1)
    limit = tolerance * min(w, h)
    for i in np.flatnonzero(off > limit):
        problems.append(f"pair {i}: mean band motion {off[i]:.3f} px from the global motion (limit {limit:.3f} px)")
    return problems
