"""The rolling-shutter yardstick condition: hand shake plus vibration, filmed row by row.

The yardstick's known camera (:class:`~pipeline.evaluation.yardstick.trajectory.Trajectory`)
gets an added vibration (:class:`VibrationSpec`: one sinusoid per axis of 8-13 Hz and
1.5-2.5 px, seeded) and a rolling shutter of readout ``tau`` seconds: row ``y`` of frame
``i`` is exposed at ``t_i + tau * y / H``, i.e. at time ``i + tau * fps * y / H`` frames
(:meth:`RollingShutterTrajectory.row_times`). Frames are rendered exactly: each output
row samples the still's cubic B-spline through that row's own still -> view map
(:func:`render_rolling`). Night is motion-blurred sub-frames, each one rolling.

Measures
--------
A method is known through its backward map: output pixel ``q`` of frame ``i`` samples the
input at ``p = B_i(q)`` (the inverse of ``plan.matrices[i]`` for a per-frame warp, the
per-row map of :mod:`pipeline.stabilizer.rs_warp` for ours). Input pixel ``p`` shows the
still point ``F(t_i(p_y))^-1 p`` (``F`` the still -> shaky-view map at that row's time),
which the intended view shows at ``v = G_i F(t_i(p_y))^-1 p``. On a grid of output pixels
(:func:`view_correspondences`) each frame's ``v -> q`` is fitted by one similarity
``T_i`` (least squares); then

- ``wobble_px``: the within-frame residual. The residual ``q - T_i v`` is averaged over
  each of :data:`WOBBLE_BANDS` output row bands; ``wobble_px`` is the RMS over frames and
  bands of that per-band displacement. It is what no per-frame similarity can remove
  (a similarity warp leaves it, up to the crop zoom). Band means, so a residual that
  changes along a row (roll during the readout) is not counted;
- ``shake_px``, ``roll_deg``, ``zoom``: :func:`pipeline.evaluation.yardstick.measures.residual_measures`
  of the ``T_i`` (the existing measure).

vid.stab does not report its transforms: its output (replayed on the clean rolling frames)
is registered to the intended view as in the yardstick (a similarity per frame), then
each output row band by a translation (:func:`register_bands`); the band translations are
its per-band displacements.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.core import degrade, geometry, motion
from pipeline.evaluation import baselines
from pipeline.evaluation.yardstick.conditions import NIGHT_OFFSETS, canonical, condition_rng, lit_still
from pipeline.evaluation.yardstick.measures import VIDSTAB_OPTIONS, residual_measures
from pipeline.evaluation.yardstick.rendering import Scene, sample_spline, spline_coefficients, still_trajectory
from pipeline.evaluation.yardstick.trajectory import (
    DEFAULT_FPS,
    DEFAULT_FRAMES,
    DEFAULT_SIZE,
    MotionSpec,
    Trajectory,
)

#: Output row bands of the wobble measure.
WOBBLE_BANDS = 12
#: Output grid of the analytic measure: rows every this many px, this many columns.
GRID_ROW_STEP, GRID_COLUMNS = 3, 24


@dataclass(frozen=True)
class VibrationSpec:
    """Vibration added to the hand shake: one sinusoid per axis (x, y).

    Amplitudes (peak, px) are for a 270 px short side and scale with the frame; frequency
    and amplitude of each axis are drawn uniformly from the ranges, the phase too (seeded).
    """

    band_hz: tuple[float, float] = (8.0, 13.0)
    amplitude_px: tuple[float, float] = (1.5, 2.5)


class RollingShutterTrajectory(Trajectory):
    """A :class:`Trajectory` with vibration, filmed with a rolling shutter of ``readout_s`` seconds.

    ``shake_at(t)`` includes the vibration at any time; :meth:`row_maps` are the still ->
    view maps of every row of one frame, each at its exposure time.
    """

    def __init__(self, width: int, height: int, n_frames: int, fps: float, spec: MotionSpec, seed: int,
                 still_centre: tuple[float, float] = (0.0, 0.0), *, vibration: VibrationSpec | None = None,
                 readout_s: float = 0.0):
        super().__init__(width, height, n_frames, fps, spec, seed, still_centre)
        self.vibration = vibration or VibrationSpec()
        self.readout_s = float(readout_s)
        rng = np.random.default_rng([self.seed, 29])
        self._vib_freq = rng.uniform(*self.vibration.band_hz, size=2) / self.fps          # cycles per frame
        self._vib_amp = rng.uniform(*self.vibration.amplitude_px, size=2) * (height / 270.0)
        self._vib_phase = rng.uniform(0.0, 2.0 * np.pi, size=2)

    @property
    def readout_frames(self) -> float:
        """The readout as a fraction of the frame interval."""
        return self.readout_s * self.fps

    def vibration_px(self, t) -> np.ndarray:
        """(n, 2) vibration (px) at times ``t`` (frames)."""
        t = np.asarray(t, dtype=np.float64).reshape(-1, 1)
        return self._vib_amp * np.sin(2.0 * np.pi * self._vib_freq * t + self._vib_phase)

    def shake_components(self, t) -> np.ndarray:
        out = super().shake_components(t)
        out[:, :2] += self.vibration_px(t)
        return out

    def recentred(self, still_centre) -> RollingShutterTrajectory:
        return RollingShutterTrajectory(self.width, self.height, self.n_frames, self.fps, self.spec, self.seed,
                                        still_centre, vibration=self.vibration, readout_s=self.readout_s)

    def row_times(self, frame, rows) -> np.ndarray:
        """Exposure times (frames) of ``rows`` (px) of ``frame``: ``frame + tau * fps * y / H``."""
        return np.asarray(frame, dtype=np.float64) + self.readout_frames * np.asarray(rows, float) / self.height

    def row_maps(self, frame: float) -> np.ndarray:
        """(H, 3, 3) still -> view maps of the rows of ``frame`` (fractional: a night sub-frame)."""
        return self.frames_at(self.row_times(frame, np.arange(self.height)))


def make_rolling_trajectory(width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1],
                            n_frames: int = DEFAULT_FRAMES, *, fps: float = DEFAULT_FPS, readout_s: float = 0.0,
                            spec: MotionSpec | None = None, vibration: VibrationSpec | None = None,
                            seed: int = 0) -> RollingShutterTrajectory:
    """A seeded :class:`RollingShutterTrajectory` centred on still coordinate (0, 0)."""
    return RollingShutterTrajectory(width, height, n_frames, fps, spec or MotionSpec(), seed,
                                    vibration=vibration, readout_s=readout_s)


def _row_sources(row_maps: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Still coordinates (sx, sy), (H, W) each, that the rows of a frame sample."""
    inv = np.linalg.inv(row_maps)                                     # (H, 3, 3) view -> still
    xs = np.arange(width, dtype=np.float64)[None, :]
    ys = np.arange(len(row_maps), dtype=np.float64)[:, None]
    sx = inv[:, 0, 0, None] * xs + inv[:, 0, 1, None] * ys + inv[:, 0, 2, None]
    sy = inv[:, 1, 0, None] * xs + inv[:, 1, 1, None] * ys + inv[:, 1, 2, None]
    return sx, sy


def render_rolling(coeffs: np.ndarray, traj: RollingShutterTrajectory) -> np.ndarray:
    """(N, H, W, C) float64 rolling-shutter frames at exact sub-pixel positions: each row of
    frame i samples the still's B-spline ``coeffs`` through its own map at its own time."""
    out = np.empty((traj.n_frames, traj.height, traj.width, coeffs.shape[2]))
    for i in range(traj.n_frames):
        sample_spline(coeffs, *_row_sources(traj.row_maps(i), traj.width), out[i])
    return out


def render_rolling_clean(scene: Scene, traj: RollingShutterTrajectory) -> np.ndarray:
    """(N, H, W, 3) uint8 rolling-shutter shaky frames, no weather."""
    t = still_trajectory(scene.image, traj)
    return np.clip(render_rolling(spline_coefficients(scene.image), t) + 0.5, 0, 255).astype(np.uint8)


def render_rolling_night(scene: Scene, traj: RollingShutterTrajectory, rng: np.random.Generator) -> np.ndarray:
    """Night frames as :func:`pipeline.evaluation.yardstick.conditions.render_night`, each
    motion-blur sub-frame rolling (OpenCV remap: its 1/32 px steps are far below the blur)."""
    t = still_trajectory(scene.image, traj)
    linear = lit_still(scene, t, rng)
    out = np.empty((t.n_frames, t.height, t.width, 3), np.uint8)
    for i in range(t.n_frames):
        acc = np.zeros((t.height, t.width, 3), np.float32)
        for o in NIGHT_OFFSETS:
            sx, sy = _row_sources(t.row_maps(i + o), t.width)
            acc += cv2.remap(linear, sx.astype(np.float32), sy.astype(np.float32), cv2.INTER_CUBIC,
                             borderMode=cv2.BORDER_REFLECT101)
        out[i] = degrade.night_sensor(acc / len(NIGHT_OFFSETS), rng)
    return out


def render_rolling_condition(scene: Scene, traj: RollingShutterTrajectory, condition: str, *, seed: int = 0,
                             clean: np.ndarray | None = None) -> np.ndarray:
    """(N, H, W, 3) uint8 rolling-shutter frames under ``condition`` (seeded as the yardstick's)."""
    condition = canonical(condition)
    rng = condition_rng(seed, condition)
    if condition == "night":
        return render_rolling_night(scene, traj, rng)
    clean = render_rolling_clean(scene, traj) if clean is None else clean
    return degrade.degrade(clean, condition, rng, fps=traj.fps)


def output_grid(width: int, height: int, *, row_step: int = GRID_ROW_STEP, columns: int = GRID_COLUMNS) -> np.ndarray:
    """(G, 2) output pixel positions the analytic measure samples (rows every ``row_step`` px)."""
    xs = np.linspace(0.0, width - 1.0, columns)
    ys = np.arange(0.0, height, row_step)
    xx, yy = np.meshgrid(xs, ys)
    return np.column_stack([xx.ravel(), yy.ravel()])


def view_correspondences(traj: RollingShutterTrajectory, backward, *, grid: np.ndarray | None = None,
                         offsets=(0.0,)) -> tuple[np.ndarray, np.ndarray]:
    """Where the intended view shows what each output grid pixel shows.

    Parameters
    ----------
    traj : the clip's camera (about the still's centre or not: maps are relative).
    backward : callable ``(frame index, (G, 2) output px) -> (G, 2) input px``.
    grid : (G, 2) output pixels (default :func:`output_grid`).
    offsets : sub-frame times a frame averages (a motion-blurred night,
        :func:`~pipeline.evaluation.yardstick.conditions.exposure_offsets`): each input
        pixel shows the mean of its row's still -> frame maps over them.

    Returns
    -------
    q : (G, 2) the output grid; v : (N, G, 2) intended-view positions per frame.
    """
    q = output_grid(traj.width, traj.height) if grid is None else np.asarray(grid, dtype=np.float64)
    v = np.empty((traj.n_frames, len(q), 2))
    intended = traj.intended
    for i in range(traj.n_frames):
        p = np.asarray(backward(i, q), dtype=np.float64)
        seen = np.mean([traj.frames_at(traj.row_times(i + o, p[:, 1])) for o in offsets], axis=0)
        inv = np.linalg.inv(seen)                                          # (G, 3, 3) view -> still
        still = np.einsum("gij,gj->gi", inv[:, :2, :2], p) + inv[:, :2, 2]
        v[i] = still @ intended[i][:2, :2].T + intended[i][:2, 2]
    return q, v


def band_displacements(q: np.ndarray, v: np.ndarray, width: int, height: int, *,
                       n_bands: int = WOBBLE_BANDS) -> tuple[np.ndarray, np.ndarray]:
    """Each frame's similarity ``v -> q`` and its residual averaged per output row band.

    Returns
    -------
    maps : (N, 2, 3) the fitted similarities (intended view -> output).
    bands : (N, n_bands, 2) mean residual ``q - T_i v`` (px) over each band's grid pixels.
    """
    band = np.clip((q[:, 1] / height * n_bands).astype(int), 0, n_bands - 1)
    maps = np.empty((len(v), 2, 3))
    bands = np.zeros((len(v), n_bands, 2))
    counts = np.bincount(band, minlength=n_bands)[:, None]
    for i, vi in enumerate(v):
        params, _ = motion.fit_similarity(vi, q, width, height)
        maps[i] = motion.params_to_matrix(params, width, height)
        residual = q - (vi @ maps[i][:, :2].T + maps[i][:, 2])
        sums = np.zeros((n_bands, 2))
        np.add.at(sums, band, residual)
        bands[i] = sums / np.maximum(counts, 1)
    return maps, bands


def wobble_px(bands: np.ndarray) -> float | None:
    """RMS over frames and bands of per-band displacements minus each frame's mean one."""
    b = np.asarray(bands, dtype=np.float64)
    ok = np.isfinite(b).all(axis=(1, 2))
    if not ok.any():
        return None
    b = b[ok] - b[ok].mean(axis=1, keepdims=True)
    return float(np.sqrt(np.mean(np.sum(b ** 2, axis=-1))))


def analytic_measures(traj: RollingShutterTrajectory, backward, offsets=(0.0,)) -> dict:
    """``wobble_px``, ``shake_px``, ``roll_deg``, ``zoom`` of a method known by its backward map
    (``offsets``: as :func:`view_correspondences`)."""
    q, v = view_correspondences(traj, backward, offsets=offsets)
    maps, bands = band_displacements(q, v, traj.width, traj.height)
    out = residual_measures(maps, traj.width, traj.height)
    out["wobble_px"] = wobble_px(bands)
    return out


def run_backward(result):
    """The backward map of a :class:`pipeline.stabilizer.driver.StabilizationResult`: row by
    row where the run rectified a rolling shutter, else its per-frame similarity."""
    if result.row_corrections is None:
        return similarity_backward(result.plan.matrices)
    from pipeline.stabilizer import rs_warp

    matrices, rows = result.row_corrections
    return lambda i, q: rs_warp.backward_points(q, matrices[i], rows)


def vidstab_backward(video, work, n_frames: int, width: int, height: int, *, fps: float):
    """vid.stab's backward map on ``video`` (its ``.trf`` written in folder ``work``), from its
    transforms replayed on coded probes (:func:`pipeline.evaluation.baselines.vidstab_maps`),
    with the yardstick's options (:data:`~pipeline.evaluation.yardstick.measures.VIDSTAB_OPTIONS`)."""
    opts = VIDSTAB_OPTIONS
    trf = baselines.vidstab_detect(video, Path(work) / "vidstab.trf", shakiness=opts["shakiness"],
                                   accuracy=opts["accuracy"])
    maps = baselines.vidstab_maps(trf, n_frames, width, height, fps=fps, smoothing=opts["smoothing"],
                                  optzoom=opts["optzoom"])
    return lambda i, q: q @ maps[i][:, :2].T + maps[i][:, 2]


def similarity_backward(matrices: np.ndarray):
    """The backward map of a per-frame warp by ``matrices`` (N, 2, 3) input -> output."""
    inv = np.linalg.inv(geometry.homogeneous(matrices))

    def backward(i: int, q: np.ndarray) -> np.ndarray:
        return q @ inv[i][:2, :2].T + inv[i][:2, 2]

    return backward


def register_bands(reference: np.ndarray, output: np.ndarray, view_to_output: np.ndarray, *,
                   mask: np.ndarray | None = None, n_bands: int = WOBBLE_BANDS, sigmas: tuple = (3.0, 1.0),
                   iterations: int = 10, stride: int = 2) -> np.ndarray:
    """Per-band residual translation (px, output coordinates) after a frame's similarity.

    The output shows reference point ``p`` at ``T p + d_k`` for ``p`` in band k (bands of
    output rows): ``d_k`` by Gauss-Newton on the brightness of the reference band (gain and
    offset fitted), sampling the output at exact positions (cubic B-spline), coarse to fine
    (both images blurred by each of ``sigmas`` in turn: a band may sit 2 px off its frame's
    similarity).

    Parameters
    ----------
    reference : (H, W) float intended view; output : (H, W) output frame (grayscale).
    view_to_output : (2, 3) or (3, 3) similarity ``T`` (e.g. :func:`register_similarity`'s).
    mask : (H, W) valid output pixels (> 0), optional.

    Returns
    -------
    (n_bands, 2) displacements; NaN rows for bands with too few valid pixels.
    """
    from scipy import ndimage

    h, w = reference.shape
    t = geometry.homogeneous(view_to_output)
    out = np.full((n_bands, 2), np.nan)
    if not np.isfinite(t).all():
        return out
    a, b = t[:2, :2], t[:2, 2]
    scale = float(np.sqrt(abs(np.linalg.det(a))))
    valid = None if mask is None else (np.asarray(mask) > 0).astype(np.float64)
    ys, xs = np.mgrid[3:h - 3:stride, 3:w - 3:stride]
    xs, ys = xs.ravel(), ys.ravel()
    p = np.column_stack([xs, ys]).astype(np.float64)
    band = np.clip(((p @ a.T + b)[:, 1] / h * n_bands).astype(int), 0, n_bands - 1)
    u = np.zeros((n_bands, 2))
    for sigma in sigmas:
        ref = ndimage.gaussian_filter(np.asarray(reference, np.float64), sigma / scale, mode="mirror")
        coeffs = ndimage.spline_filter(ndimage.gaussian_filter(np.asarray(output, np.float64), sigma, mode="mirror"),
                                       order=3, mode="mirror")
        gy, gx = np.gradient(ref)
        for k in range(n_bands):
            sel = band == k
            pk, rk = p[sel], ref[ys[sel], xs[sel]]
            gk = np.column_stack([gx[ys[sel], xs[sel]], gy[ys[sel], xs[sel]]])
            for _ in range(iterations):
                y = (pk + u[k]) @ a.T + b
                ok = (y[:, 0] >= 2) & (y[:, 0] <= w - 3) & (y[:, 1] >= 2) & (y[:, 1] <= h - 3)
                if valid is not None:
                    ok[ok] = ndimage.map_coordinates(valid, [y[ok, 1], y[ok, 0]], order=1, mode="constant") > 0.999
                if ok.sum() < 200 or not np.isfinite(u[k]).all():
                    u[k] = np.nan
                    break
                warped = ndimage.map_coordinates(coeffs, [y[ok, 1], y[ok, 0]], order=3, prefilter=False,
                                                 mode="mirror")
                design = np.column_stack([gk[ok], rk[ok], np.ones(ok.sum())])
                sol, *_ = np.linalg.lstsq(design, warped - rk[ok], rcond=None)
                step = sol[:2] / (1.0 + sol[2])
                u[k] -= step
                if np.abs(step).max() < 1e-4:
                    break
    return u @ a.T
