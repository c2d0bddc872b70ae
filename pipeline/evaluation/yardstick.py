"""The exact end-to-end yardstick: real frames moved along a known path, in bad weather.

A still of a real clip is filmed by a virtual camera whose every position is known: an
intended smooth path (a slow pan and a gentle zoom) plus hand shake (translation, roll and
a little zoom, band-limited, seeded). The frames are degraded in screen space (fog, rain,
snow, night), each method stabilizes the degraded video, and its output is compared with
the *intended* view of every frame. A perfect stabilizer shows the intended view up to a
fixed crop zoom, so what is left is exactly its residual shake.

Geometry (all 3x3 pixel maps in :mod:`pipeline.core.motion`'s convention)
--------------------------------------------------------------------------
- ``G_i``: still -> intended view of frame i (smooth);
- ``S_i``: intended view -> shaky frame i (the injected shake, a similarity about the centre);
- ``M_i``: shaky frame i -> output frame i (the method's warp);
- ``T_i = M_i @ S_i``: intended view -> output frame i, the only thing scored.

For our stabilizer ``M_i`` is ``plan.matrices[i]`` (exact). vid.stab does not report its
transforms, so its ``T_i`` is measured: the ``.trf`` detected on the degraded video is
replayed on a clean copy of the shaky frames (losslessly, :mod:`pipeline.evaluation.baselines`)
and each clean output is registered to the known clean intended view (DIS flow for a start,
then Gauss-Newton on the 4 similarity parameters at exact sub-pixel positions,
:func:`register_similarity`). The same registration run on our outputs agrees with the
analytic ``M_i @ S_i`` (``registration_check_px`` in the results: ~0.004 px RMS, < 0.01 px
worst at 480x270).

Frames are rendered at exact sub-pixel positions (cubic B-spline, :func:`render_exact`):
OpenCV's warps quantise positions to 1/32 px, which would put a ~0.02 px floor under an
"exact" measure. Only the night's motion-blurred sub-frames use OpenCV (their 1/64 px
error is far below the blur).

Measures per (scene, condition, method)
---------------------------------------
- ``shake_px``: RMS over frames and the 4 frame corners of the high-frequency part of the
  corner displacement ``T_i(q) - q``. High-pass = minus a centred moving average of
  :data:`HP_WINDOW` frames (0.5 s at 30 fps) whose window shrinks symmetrically at the ends
  (as :func:`pipeline.evaluation.metrics.residual_shake`), so a constant velocity has zero
  residual everywhere. A moving average, not a low-order fit, because a stabilizer may
  legitimately follow a smooth path other than the intended one (its smoother lags or
  cuts the pan's corner, the crop limiter eases in over 15 frames): a polynomial over 4 s
  would count those slow, invisible deviations as shake, the 0.5 s window does not, while
  hand shake (2-8 Hz, periods of 4-15 frames) passes. A perfect stabilizer scores 0 (our
  analytic path) or ~0.01 px (registration noise); the raw input ~ the injected amplitude.
- ``roll_deg``: RMS of the same high-pass of the rotation of ``T_i``.
- ``zoom``: mean scale of ``T_i`` (the crop zoom; 1 for the input).
- ``border``: fraction of output frames showing any border pixel, i.e. a pixel whose centre
  maps more than half a pixel outside the input frame: for ours from ``plan.matrices``, for
  vid.stab from its registered maps. ``border_mask`` (rows of the JSON) is vid.stab's own
  pixels: a white video with a black rim through the same transforms (vid.stab smears the
  edge ~10 px outward instead of painting black, so a plain white video would hide the
  border). It is conservative by under a pixel (a frame left unwarped samples the rim
  itself and counts), so it serves as the registration's valid mask and a cross-check
  (it flags every frame the registered maps flag), not as the score.

Conditions are designed to defeat a feature tracker (a yardstick everything passes
measures nothing); overlays live in screen space and are seeded:

- ``clean``;
- ``fog``: dense airlight veil (transmission ~0.1, denser at the top, slowly drifting wisps)
  plus a little sensor noise: contrast is crushed to a few grey levels, so corner and
  block-contrast detectors starve;
- ``rain``: many bright, semi-transparent motion-blurred streaks falling together;
- ``snow``: many bright flakes of several sizes drifting down together with gusts, under a
  bright veil: a tracker that locks onto them follows the snow, not the scene;
- ``night``: the scene (with lamps in it) given ~170x less light, motion-blurred by a 1/30 s
  exposure, shot and read noise (Poisson-Gaussian), gained 4x and gamma-encoded.

Run it with ``run_yardstick()`` (``synthstab yardstick``). Timing is not measured here.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.core import catalogue, clips, geometry, motion, video_io
from pipeline.core.atomic import atomic_write_json
from pipeline.core.errors import SynthstabError
from pipeline.evaluation import baselines
from pipeline.evaluation.sample import textured_canvas

CONDITIONS = ("clean", "fog", "rain", "snow", "night")
VIDSTAB = "vid.stab"
INPUT = "input"
DEFAULT_METHODS = ("learned", "klt", VIDSTAB)
DEFAULT_SIZE = (480, 270)
DEFAULT_FRAMES = 120
DEFAULT_FPS = 30.0
DEFAULT_SCENES = 3
#: Moving-average window (frames) of the high-pass that separates shake from intended motion.
HP_WINDOW = 15
#: A pixel is border when its centre maps more than this outside the input frame (px).
BORDER_TOLERANCE_PX = 0.5
#: vid.stab options (those of :func:`pipeline.evaluation.baselines.run_vidstab`).
VIDSTAB_OPTIONS = {"shakiness": 5, "accuracy": 15, "smoothing": 30, "optzoom": 1}
#: CRF of the degraded input video every method reads.
INPUT_CRF = 18

_CONDITION_INDEX = {name: i for i, name in enumerate(CONDITIONS)}


# --------------------------------------------------------------------------- the known path


@dataclass(frozen=True)
class MotionSpec:
    """The camera: an intended smooth path plus band-limited hand shake.

    Amplitudes are given for a 270 px short side and scale with the frame. ``shake_px`` is
    the RMS per axis of the shake's translation, ``shake_deg`` of its roll, ``shake_zoom``
    of its log scale; the shake is a sum of sinusoids between ``band_hz`` (hand tremor and
    walking jitter), amplitude falling as 1/f.
    """

    shake_px: float = 4.0
    shake_deg: float = 0.6
    shake_zoom: float = 0.002
    band_hz: tuple[float, float] = (1.5, 8.0)
    components: int = 16
    pan_fraction: float = 0.12      # horizontal pan over the clip, as a fraction of the width
    tilt_fraction: float = 0.03     # vertical swing, as a fraction of the height
    zoom_end: float = 1.05          # intended zoom at the end (1 at the start)


class Trajectory:
    """The known camera of one rendered clip, at any time (in frames, fractional allowed).

    ``intended_at(t)`` are the maps still -> intended view ``G``, ``shake_at(t)`` the maps
    intended view -> shaky frame ``S`` (3x3 each); frame ``i`` shows ``S_i @ G_i`` of the still.
    """

    def __init__(self, width: int, height: int, n_frames: int, fps: float, spec: MotionSpec, seed: int,
                 still_centre: tuple[float, float] = (0.0, 0.0)):
        self.width, self.height, self.n_frames, self.fps = int(width), int(height), int(n_frames), float(fps)
        self.spec, self.seed = spec, int(seed)
        self.still_centre = np.asarray(still_centre, dtype=np.float64)
        rng = np.random.default_rng([self.seed, 7])
        k = spec.components
        self._freq = rng.uniform(*spec.band_hz, size=(4, k)) / self.fps         # cycles per frame
        self._phase = rng.uniform(0.0, 2.0 * np.pi, size=(4, k))
        amp = rng.uniform(0.5, 1.0, size=(4, k)) / (self._freq * self.fps)
        unit = self._shake_raw(np.arange(self.n_frames), amp)
        scale = height / 270.0
        target = np.array([spec.shake_px * scale, spec.shake_px * scale, np.deg2rad(spec.shake_deg), spec.shake_zoom])
        rms = np.sqrt(np.mean(unit ** 2, axis=0))
        self._amp = amp * (target / np.where(rms > 0, rms, 1.0))[:, None]

    def _shake_raw(self, t: np.ndarray, amp: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        return np.einsum("ck,nck->nc", amp, np.sin(2 * np.pi * self._freq[None] * t[:, None, None]
                                                  + self._phase[None]))

    def shake_components(self, t) -> np.ndarray:
        """(n, 4): ``tx, ty`` in px, roll in rad, log scale of the shake at times ``t``."""
        return self._shake_raw(t, self._amp)

    def shake_params(self, t) -> np.ndarray:
        """(n, 4) shake similarities in the motion convention ``(tx, ty, theta, s)``."""
        c = self.shake_components(t)
        ref = motion.reference_length(self.width, self.height)
        return np.column_stack([c[:, 0] / ref, c[:, 1] / ref, c[:, 2], np.exp(c[:, 3])])

    def shake_at(self, t) -> np.ndarray:
        """(n, 3, 3) intended view -> shaky frame."""
        return _full(motion.params_to_matrix(self.shake_params(t), self.width, self.height))

    def _ease(self, t) -> np.ndarray:
        u = np.clip(np.asarray(t, dtype=np.float64).reshape(-1) / max(self.n_frames - 1, 1), 0.0, 1.0)
        return u * u * (3.0 - 2.0 * u)  # smoothstep: starts and ends at rest

    def intended_at(self, t) -> np.ndarray:
        """(n, 3, 3) still -> intended view: ``p = z (X - c - pan) + c_view``."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        e = self._ease(t)
        pan_x = self.spec.pan_fraction * self.width * (e - 0.5)
        pan_y = self.spec.tilt_fraction * self.height * np.sin(np.pi * e)
        z = np.exp(np.log(self.spec.zoom_end) * e)
        cv = motion.image_centre(self.width, self.height)
        m = np.zeros((len(t), 3, 3))
        m[:, 0, 0] = m[:, 1, 1] = z
        m[:, 0, 2] = cv[0] - z * (self.still_centre[0] + pan_x)
        m[:, 1, 2] = cv[1] - z * (self.still_centre[1] + pan_y)
        m[:, 2, 2] = 1.0
        return m

    def frames_at(self, t) -> np.ndarray:
        """(n, 3, 3) still -> shaky frame."""
        return self.shake_at(t) @ self.intended_at(t)

    @property
    def intended(self) -> np.ndarray:
        return self.intended_at(np.arange(self.n_frames))

    @property
    def shake(self) -> np.ndarray:
        return self.shake_at(np.arange(self.n_frames))

    def recentred(self, still_centre) -> Trajectory:
        return Trajectory(self.width, self.height, self.n_frames, self.fps, self.spec, self.seed, still_centre)

    def footprint(self, margin_px: float = 4.0) -> tuple[float, float]:
        """Half extents (x, y) in still px, about the still's centre, that every frame (and the
        sub-frame times of a motion-blurred exposure) sees, plus ``margin_px``."""
        t = np.linspace(-1.0, self.n_frames, 4 * (self.n_frames + 2))
        back = np.linalg.inv(self.recentred((0.0, 0.0)).frames_at(t))
        w, h = self.width - 1.0, self.height - 1.0
        corners = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1.0]])
        pts = np.einsum("nij,kj->nki", back, corners)[..., :2]
        return float(np.abs(pts[..., 0]).max() + margin_px), float(np.abs(pts[..., 1]).max() + margin_px)


def _full(m: np.ndarray) -> np.ndarray:
    m = np.asarray(m, dtype=np.float64)
    if m.shape[-2:] == (3, 3):
        return m
    bottom = np.broadcast_to(np.array([0.0, 0.0, 1.0]), m.shape[:-2] + (1, 3))
    return np.concatenate([m, bottom], axis=-2)


def make_trajectory(width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1], n_frames: int = DEFAULT_FRAMES, *,
                    fps: float = DEFAULT_FPS, spec: MotionSpec | None = None, seed: int = 0) -> Trajectory:
    """A seeded :class:`Trajectory` centred on still coordinate (0, 0) (see :func:`fit_still`)."""
    return Trajectory(width, height, n_frames, fps, spec or MotionSpec(), seed)


# --------------------------------------------------------------------------- scenes


@dataclass
class Scene:
    """One still to film: ``image`` (BGR uint8), scaled so its camera's footprint fits
    (:func:`fit_scene`); ``source_image`` is the frame as decoded."""

    key: str
    image: np.ndarray
    source: str
    frame_index: int | None = None
    scale: float = 1.0  # still px per source px
    source_image: np.ndarray | None = None


def fit_scene(scene: Scene, traj: Trajectory) -> Scene:
    """``scene`` with its still scaled (from the source frame) to ``traj``'s footprint."""
    source = scene.image if scene.source_image is None else scene.source_image
    still, scale = fit_still(source, traj)
    return Scene(scene.key, still, scene.source, scene.frame_index, scale, source)


def required_still_size(traj: Trajectory) -> tuple[int, int]:
    """Smallest still (w, h) the camera never leaves at unit scale."""
    ex, ey = traj.footprint()
    return int(math.ceil(2 * ex + 1)), int(math.ceil(2 * ey + 1))


def fit_still(image: np.ndarray, traj: Trajectory) -> tuple[np.ndarray, float]:
    """Scale ``image`` (area resampling) so the camera's footprint just fits, with a margin.

    Returns the still and its scale (still px per source px; > 1 means it was enlarged).
    """
    need_w, need_h = required_still_size(traj)
    h, w = image.shape[:2]
    scale = max(need_w / w, need_h / h)
    if abs(scale - 1.0) < 1e-9:
        return image.copy(), 1.0
    size = (int(math.ceil(w * scale)), int(math.ceil(h * scale)))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC
    return cv2.resize(image, size, interpolation=interp), size[0] / w


def _still_from_clip(clip: clips.Clip, rng: np.random.Generator, candidates: int = 5) -> tuple[np.ndarray, int]:
    """The sharpest of a few seeded frames of the clip's middle 70 % (variance of the Laplacian)."""
    n = video_io.probe_video(clip.path).frame_count or video_io.count_frames(clip.path)
    lo, hi = int(0.15 * n), max(int(0.85 * n), int(0.15 * n) + 1)
    wanted = sorted(set(int(i) for i in rng.integers(lo, hi, size=candidates)))
    best, best_score, best_index = None, -1.0, -1
    for i, frame in enumerate(video_io.iter_frames(clip.path, max_frames=wanted[-1] + 1)):
        if i in wanted:
            gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            score = float(cv2.Laplacian(cv2.resize(gray, (480, 480 * gray.shape[0] // gray.shape[1])),
                                        cv2.CV_64F).var())
            if score > best_score:
                best, best_score, best_index = frame, score, i
    if best is None:
        raise SynthstabError(f"no frame decodes from '{clip.path}'")
    return best, best_index


def pick_scenes(traj: Trajectory, *, n: int = DEFAULT_SCENES, seed: int = 0, videos=None,
                keys: Sequence[str] | None = None) -> list[Scene]:
    """``n`` scenes, deterministically: stills of real clips, else textured canvases.

    Eligible clips are those of ``videos`` (default :func:`pipeline.core.clips.default_video_folder`,
    read in place) labelled ``normal`` (the overlays make the weather) that are large enough
    for the camera without enlarging; ``n`` of them are drawn with ``seed`` (or ``keys`` are
    taken as named). Missing scenes are filled with :func:`pipeline.evaluation.sample.textured_canvas`.
    Stills are fitted to ``traj`` (:func:`fit_scene`); refit them to another trajectory before
    filming with it (each seed's shake has its own footprint).
    """
    need_w, need_h = required_still_size(traj)
    found = clips.list_clips(videos)
    if keys:
        by_key = {c.key: c for c in found}
        unknown = [k for k in keys if k not in by_key]
        if unknown:
            raise SynthstabError(f"unknown scene clip(s) {', '.join(unknown)}; have {', '.join(by_key) or 'none'}")
        chosen = [by_key[k] for k in keys]
    else:
        eligible = []
        for c in found:
            if c.condition != "normal":
                continue
            info = video_io.probe_video(c.path)
            if info.width >= need_w and info.height >= need_h:
                eligible.append(c)
        rng = np.random.default_rng([seed, 1])
        idx = sorted(rng.choice(len(eligible), size=min(n, len(eligible)), replace=False)) if eligible else []
        chosen = [eligible[i] for i in idx]
    scenes = []
    for c in chosen:
        frame, index = _still_from_clip(c, np.random.default_rng([seed, 2, *map(ord, c.key)]))
        scenes.append(fit_scene(Scene(c.key, frame, str(c.path), index), traj))
    k = 0
    while len(scenes) < n:
        canvas = textured_canvas(need_w + 32, need_h + 32, seed=seed * 100 + k)
        scenes.append(fit_scene(Scene(f"canvas{k}", canvas, "pipeline.evaluation.sample.textured_canvas"), traj))
        k += 1
    return scenes


# --------------------------------------------------------------------------- rendering and weather


def _still_traj(scene_image: np.ndarray, traj: Trajectory) -> Trajectory:
    h, w = scene_image.shape[:2]
    return traj.recentred(((w - 1) / 2.0, (h - 1) / 2.0))


def render_views(image: np.ndarray, maps: np.ndarray, width: int, height: int, *,
                 interpolation: int = cv2.INTER_CUBIC) -> np.ndarray:
    """(n, H, W, ...) views of ``image`` through still -> view maps, with OpenCV (fast; its
    sub-pixel positions are quantised to 1/32 px, so only for motion-blurred sub-frames)."""
    out = [cv2.warpAffine(image, m[:2], (width, height), flags=interpolation, borderMode=cv2.BORDER_REFLECT101)
           for m in np.asarray(maps)]
    return np.stack(out)


def _spline(image: np.ndarray) -> np.ndarray:
    """Cubic B-spline coefficients of each channel of ``image``, (H, W, C) float64."""
    from scipy import ndimage

    img = np.asarray(image, dtype=np.float64)
    img = img[..., None] if img.ndim == 2 else img
    return np.stack([ndimage.spline_filter(img[..., k], order=3, mode="mirror") for k in range(img.shape[2])], -1)


def render_exact(coeffs: np.ndarray, maps: np.ndarray, width: int, height: int) -> np.ndarray:
    """(n, H, W, C) float64 views through still -> view maps at exact sub-pixel positions
    (cubic B-spline of :func:`_spline` coefficients): the geometry of every rendered frame is
    its map to float precision."""
    from scipy import ndimage

    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    out = np.empty((len(maps), height, width, coeffs.shape[2]))
    for i, m in enumerate(np.asarray(maps)):
        inv = np.linalg.inv(_full(m))
        sx = inv[0, 0] * xs + inv[0, 1] * ys + inv[0, 2]
        sy = inv[1, 0] * xs + inv[1, 1] * ys + inv[1, 2]
        for k in range(coeffs.shape[2]):
            out[i, ..., k] = ndimage.map_coordinates(coeffs[..., k], [sy, sx], order=3, prefilter=False,
                                                     mode="mirror")
    return out


def render_clean(scene: Scene, traj: Trajectory) -> np.ndarray:
    """(N, H, W, 3) uint8: the shaky frames, no weather (exact geometry)."""
    t = _still_traj(scene.image, traj)
    views = render_exact(_spline(scene.image), t.frames_at(np.arange(t.n_frames)), t.width, t.height)
    return np.clip(views + 0.5, 0, 255).astype(np.uint8)


def render_intended(scene: Scene, traj: Trajectory) -> np.ndarray:
    """(N, H, W) float32 grayscale intended views (the registration references, exact geometry)."""
    t = _still_traj(scene.image, traj)
    gray = cv2.cvtColor(scene.image, cv2.COLOR_BGR2GRAY)
    return render_exact(_spline(gray), t.intended, t.width, t.height)[..., 0].astype(np.float32)


def _condition_rng(seed: int, condition: str) -> np.random.Generator:
    return np.random.default_rng([int(seed), 11, _CONDITION_INDEX[condition]])


def _smooth_noise(rng, height: int, width: int, cell: float) -> np.ndarray:
    """Smooth value noise in [-1, 1] with features of ~``cell`` px."""
    gh, gw = int(height / cell) + 3, int(width / cell) + 3
    small = rng.uniform(-1.0, 1.0, (gh, gw)).astype(np.float32)
    big = cv2.resize(small, (int(gw * cell), int(gh * cell)), interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(big, (0, 0), cell / 3.0)[:height, :width]


def _fog(clean: np.ndarray, rng: np.random.Generator, traj: Trajectory) -> np.ndarray:
    n, h, w = clean.shape[:3]
    airlight = np.array([214.0, 211.0, 207.0], np.float32)  # BGR: a neutral, slightly cool grey
    rows = np.linspace(0.0, 1.0, h, dtype=np.float32)[:, None]
    base = 0.075 + 0.07 * rows                               # denser at the top (farther away)
    # Wisps: a density field larger than the frame, drifting with the wind (~0.5 px/frame).
    drift = rng.uniform(0.35, 0.7) * h / 270.0
    angle = rng.uniform(-0.4, 0.4)
    pad = int(abs(drift) * n) + 8
    field = _smooth_noise(rng, h + 2 * pad, w + 2 * pad, cell=0.45 * h)
    out = np.empty_like(clean)
    for i in range(n):
        dx, dy = drift * i * math.cos(angle), drift * i * math.sin(angle)
        m = np.array([[1.0, 0.0, -(pad + dx)], [0.0, 1.0, -(pad + dy)]], np.float32)
        wisp = cv2.warpAffine(field, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT101)
        t = np.clip(base * (1.0 + 0.35 * wisp), 0.03, 0.3)[..., None]
        frame = clean[i].astype(np.float32) * t + airlight * (1.0 - t)
        frame += rng.normal(0.0, 1.2, frame.shape).astype(np.float32)
        out[i] = np.clip(frame + 0.5, 0, 255).astype(np.uint8)
    return out


def _wrap_positions(p0: np.ndarray, velocity: np.ndarray, i: int, w: int, h: int, margin: float) -> np.ndarray:
    p = p0 + velocity * i
    p[:, 0] = np.mod(p[:, 0] + margin, w + 2 * margin) - margin
    p[:, 1] = np.mod(p[:, 1] + margin, h + 2 * margin) - margin
    return p


def _rain(clean: np.ndarray, rng: np.random.Generator, traj: Trajectory) -> np.ndarray:
    n, h, w = clean.shape[:3]
    k = h / 270.0
    count = int(1800 * (w * h) / (480 * 270))
    # Coherent: one velocity for every drop (screen-attached rain falling past the lens),
    # lengths = distance fallen during the exposure, slightly varied.
    v = np.array([rng.uniform(-0.18, 0.18), 1.0]) * 26.0 * k
    p0 = rng.uniform([0, 0], [w, h], size=(count, 2))
    length = rng.uniform(0.35, 0.6, count)       # fraction of the per-frame travel
    alpha = rng.uniform(0.12, 0.45, count)
    thick = rng.random(count) < 0.2
    veil, veil_t = np.array([178.0, 176.0, 172.0], np.float32), 0.8
    out = np.empty_like(clean)
    for i in range(n):
        layer = np.zeros((h, w), np.float32)
        p = _wrap_positions(p0, v, i, w, h, 30.0 * k)
        tail = p - v[None] * length[:, None]
        for (x0, y0), (x1, y1), a, tk in zip(p, tail, alpha, thick):
            cv2.line(layer, (int(x0 * 16), int(y0 * 16)), (int(x1 * 16), int(y1 * 16)), float(a), 2 if tk else 1,
                     cv2.LINE_AA, 4)
        layer = np.clip(cv2.GaussianBlur(layer, (0, 0), 0.6) * 1.6, 0, 0.8)[..., None]
        frame = clean[i].astype(np.float32) * 0.9 * veil_t + veil * (1 - veil_t)
        frame = frame * (1 - layer) + 235.0 * layer
        frame += rng.normal(0.0, 1.0, frame.shape).astype(np.float32)
        out[i] = np.clip(frame + 0.5, 0, 255).astype(np.uint8)
    return out


def _snow(clean: np.ndarray, rng: np.random.Generator, traj: Trajectory) -> np.ndarray:
    n, h, w = clean.shape[:3]
    k = h / 270.0
    count = int(1500 * (w * h) / (480 * 270))
    p0 = rng.uniform([0, 0], [w, h], size=(count, 2))
    size = rng.random(count) ** 2                          # most flakes small, a few large
    radius = (0.8 + 3.2 * size) * k
    alpha = 0.55 + 0.45 * size * rng.uniform(0.6, 1.0, count)
    speed = 1.0 + 0.12 * (size - 0.5) + rng.normal(0, 0.03, count)  # nearly coherent
    fall = 2.8 * k
    gust_f, gust_phase = rng.uniform(0.25, 0.45) / traj.fps, rng.uniform(0, 2 * np.pi)
    gust_amp, drift = 1.4 * k, rng.uniform(-0.6, 0.6) * k
    # Position = integral of the common velocity (gusting sideways, falling down).
    t = np.arange(n)
    sway = drift * t + gust_amp / (2 * np.pi * gust_f) * (np.sin(2 * np.pi * gust_f * t + gust_phase)
                                                          - math.sin(gust_phase))
    veil, veil_t = np.array([206.0, 204.0, 202.0], np.float32), 0.72
    margin = 8.0 * k
    out = np.empty_like(clean)
    for i in range(n):
        layer = np.zeros((h, w), np.float32)
        p = p0 + np.column_stack([sway[i] * speed, fall * i * speed])
        p[:, 0] = np.mod(p[:, 0] + margin, w + 2 * margin) - margin
        p[:, 1] = np.mod(p[:, 1] + margin, h + 2 * margin) - margin
        for (x, y), r, a in zip(p, radius, alpha):
            cv2.circle(layer, (int(x * 16), int(y * 16)), max(1, int(r * 16)), float(a), -1, cv2.LINE_AA, 4)
        layer = np.minimum(cv2.GaussianBlur(layer, (0, 0), 0.7 * k), 1.0)[..., None]
        frame = clean[i].astype(np.float32) * veil_t + veil * (1 - veil_t)
        frame = frame * (1 - layer) + 248.0 * layer
        frame += rng.normal(0.0, 1.0, frame.shape).astype(np.float32)
        out[i] = np.clip(frame + 0.5, 0, 255).astype(np.uint8)
    return out


def _lamps(rng: np.random.Generator, h: int, w: int, scale: float) -> np.ndarray:
    """Linear radiance of a few street lamps (sodium and LED), still-sized, BGR float32."""
    layer = np.zeros((h, w, 3), np.float32)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    for _ in range(int(rng.integers(4, 8))):
        x, y = rng.uniform(0.05 * w, 0.95 * w), rng.uniform(0.05 * h, 0.6 * h)
        colour = np.array([0.25, 0.65, 1.0] if rng.random() < 0.6 else [1.0, 0.95, 0.9], np.float32)
        core, glow = rng.uniform(2.0, 4.5) * scale, rng.uniform(10.0, 24.0) * scale
        r2 = (xx - x) ** 2 + (yy - y) ** 2
        layer += (40.0 * np.exp(-r2 / (2 * core ** 2)) + 0.6 * np.exp(-r2 / (2 * glow ** 2)))[..., None] * colour
    return layer


def _night(scene: Scene, traj: Trajectory, rng: np.random.Generator) -> np.ndarray:
    t = _still_traj(scene.image, traj)
    h, w = scene.image.shape[:2]
    linear = (scene.image.astype(np.float32) / 255.0) ** 2.2
    linear += _lamps(rng, h, w, t.height / 270.0)
    exposure, gain = 0.006, 4.0            # ~170x less light than the day still; ISO gain
    full_well, read_noise = 6000.0, 3.0    # electrons at saturation of the unamplified signal
    sub, shutter = 5, 1.0                  # long exposure: the whole frame interval (1/30 s), 5 samples
    offsets = (np.arange(sub) + 0.5) / sub * shutter - shutter / 2
    out = np.empty((t.n_frames, t.height, t.width, 3), np.uint8)
    for i in range(t.n_frames):
        views = render_views(linear, t.frames_at(i + offsets), t.width, t.height, interpolation=cv2.INTER_CUBIC)
        signal = np.clip(views.mean(axis=0), 0.0, None) * exposure
        electrons = rng.poisson(signal * full_well).astype(np.float32) + rng.normal(0, read_noise, signal.shape)
        value = np.clip(gain * electrons / full_well, 0.0, 1.0) ** (1 / 2.2)
        out[i] = np.clip(value * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return out


def render_condition(scene: Scene, traj: Trajectory, condition: str, *, seed: int = 0,
                     clean: np.ndarray | None = None) -> np.ndarray:
    """(N, H, W, 3) uint8 shaky frames under ``condition`` (deterministic per ``seed``).

    ``clean`` (the output of :func:`render_clean`) saves re-rendering it.
    """
    if condition not in CONDITIONS:
        raise SynthstabError(f"unknown condition {condition!r}; choose from {', '.join(CONDITIONS)}")
    rng = _condition_rng(seed, condition)
    if condition == "night":
        return _night(scene, traj, rng)
    clean = render_clean(scene, traj) if clean is None else clean
    if condition == "clean":
        return clean.copy()
    return {"fog": _fog, "rain": _rain, "snow": _snow}[condition](clean, rng, traj)


# --------------------------------------------------------------------------- measures


def residual_measures(view_to_output: np.ndarray, width: int, height: int, *, window: int = HP_WINDOW) -> dict:
    """Shake (px), roll (deg), zoom of maps ``T_i``: intended view -> output frame i.

    Maps are (N, 2, 3) or (N, 3, 3); each is taken as its closest similarity (as
    :func:`pipeline.core.motion.matrix_to_params`). Frames whose map is NaN (a failed
    registration) are left out and counted in ``failed``.
    """
    t = _full(view_to_output)[:, :2, :]
    ok = np.isfinite(t).all(axis=(1, 2))
    params = motion.matrix_to_params(t[ok], width, height)
    sim = motion.params_to_matrix(params, width, height)
    if len(sim) < 2:
        return {"shake_px": None, "roll_deg": None, "zoom": None, "failed": int((~ok).sum())}
    q = geometry.frame_corners(width, height)
    disp = np.einsum("nij,kj->nki", sim[:, :, :2], q) + sim[:, None, :, 2] - q[None]  # (N, 4, 2)
    hp = geometry.high_pass(disp, window)
    roll = geometry.high_pass(np.rad2deg(params[:, 2]), window)
    return {"shake_px": float(np.sqrt(np.mean(np.sum(hp ** 2, axis=-1)))),
            "roll_deg": float(np.sqrt(np.mean(roll ** 2))),
            "zoom": float(np.mean(params[:, 3])), "failed": int((~ok).sum())}


def border_from_matrices(input_to_output: np.ndarray, width: int, height: int, *,
                         tolerance: float = BORDER_TOLERANCE_PX) -> np.ndarray:
    """(N,) bool: output frames of which some pixel maps outside the input (more than ``tolerance``)."""
    inv = np.linalg.inv(_full(input_to_output))
    q = geometry.frame_corners(width, height)
    src = np.einsum("nij,kj->nki", inv[:, :2, :2], q) + inv[:, None, :2, 2]
    lo, hi = -tolerance, np.array([width - 1.0, height - 1.0]) + tolerance
    return ((src < lo) | (src > hi)).any(axis=(1, 2))


# --------------------------------------------------------------------------- registration


#: Minimum normalised correlation of a registered frame with its reference; below it the
#: frame counts as failed (NaN) rather than as a wrong measurement.
MIN_CORRELATION = 0.9


def _flow_start(reference: np.ndarray, moving: np.ndarray, mask: np.ndarray | None) -> np.ndarray | None:
    """A first similarity reference -> moving: DIS flow on a grid, RANSAC (None when too few points)."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    ref8 = np.clip(reference, 0, 255).astype(np.uint8)
    mov8 = np.clip(moving, 0, 255).astype(np.uint8)
    flow = dis.calc(ref8, mov8, None)
    h, w = reference.shape
    ys, xs = np.mgrid[4:h - 4:6, 4:w - 4:6]
    src = np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float32)
    dst = src + flow[ys.ravel(), xs.ravel()]
    if mask is not None:
        xi, yi = np.round(dst[:, 0]).astype(int), np.round(dst[:, 1]).astype(int)
        inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
        keep = np.zeros(len(src), bool)
        keep[inside] = mask[yi[inside], xi[inside]] > 0
        src, dst = src[keep], dst[keep]
    if len(src) < 8:
        return None
    m, _ = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC, ransacReprojThreshold=1.0)
    return m


def _similarity_update(dp: np.ndarray, c: np.ndarray) -> np.ndarray:
    """3x3 of ``p' = [[1 + da, -db], [db, 1 + da]] (p - c) + c + (dtx, dty)``."""
    m = np.array([[1.0 + dp[0], -dp[1], 0.0], [dp[1], 1.0 + dp[0], 0.0], [0.0, 0.0, 1.0]])
    m[:2, 2] = c - m[:2, :2] @ c + dp[2:4]
    return m


def _refine(reference: np.ndarray, moving: np.ndarray, mask: np.ndarray | None, start: np.ndarray, *,
            sigma: float, stride: int, iterations: int, tol: float = 1e-4, margin: int = 3
            ) -> tuple[np.ndarray, float]:
    """Gauss-Newton (inverse compositional) on the 4 similarity parameters, with a gain and an
    offset fitted each step, sampling ``moving`` at exact float coordinates (cubic B-spline,
    :func:`scipy.ndimage.map_coordinates`). OpenCV's warps quantise sub-pixel positions to
    1/32 px, a floor of ~0.02 px that an exact yardstick cannot have. Both images are
    blurred by ``sigma`` (the reference by ``sigma / scale``, so they match after the warp).

    Returns (2x3 map reference -> moving, normalised correlation at the end).
    """
    from scipy import ndimage

    h, w = reference.shape
    c = motion.image_centre(w, h)
    t = _full(np.asarray(start, dtype=np.float64))
    scale = float(np.sqrt(abs(np.linalg.det(t[:2, :2]))))
    mov = ndimage.gaussian_filter(np.asarray(moving, np.float64), sigma, mode="mirror")
    coeffs = ndimage.spline_filter(mov, order=3, mode="mirror")
    ref = ndimage.gaussian_filter(np.asarray(reference, np.float64), sigma / scale, mode="mirror")
    gy, gx = np.gradient(ref)
    ys, xs = np.mgrid[margin:h - margin:stride, margin:w - margin:stride].astype(np.float64)
    xs, ys = xs.ravel(), ys.ravel()
    px, py = xs - c[0], ys - c[1]
    gxs, gys = gx[ys.astype(int), xs.astype(int)], gy[ys.astype(int), xs.astype(int)]
    steepest = np.column_stack([gxs * px + gys * py, -gxs * py + gys * px, gxs, gys])
    refs = ref[ys.astype(int), xs.astype(int)]
    valid_src = None if mask is None else (np.asarray(mask) > 0).astype(np.float64)
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [0, h - 1, 1], [w - 1, h - 1, 1.0]]).T
    corr = float("nan")
    for _ in range(iterations):
        mx = t[0, 0] * xs + t[0, 1] * ys + t[0, 2]
        my = t[1, 0] * xs + t[1, 1] * ys + t[1, 2]
        ok = (mx >= margin) & (mx <= w - 1 - margin) & (my >= margin) & (my <= h - 1 - margin)
        if valid_src is not None:
            ok[ok] = ndimage.map_coordinates(valid_src, [my[ok], mx[ok]], order=1, mode="constant") > 0.999
        if ok.sum() < 64:
            return np.full((2, 3), np.nan), float("nan")
        warped = ndimage.map_coordinates(coeffs, [my[ok], mx[ok]], order=3, prefilter=False, mode="mirror")
        r = refs[ok]
        design = np.column_stack([r, np.ones_like(r)])
        (gain, offset), *_ = np.linalg.lstsq(design, warped, rcond=None)
        err = warped - (gain * r + offset)
        sd = steepest[ok] * gain
        try:
            dp = np.linalg.solve(sd.T @ sd, sd.T @ err)
        except np.linalg.LinAlgError:
            return np.full((2, 3), np.nan), float("nan")
        step = _similarity_update(dp, c)
        t = t @ np.linalg.inv(step)
        corr = float(np.corrcoef(warped, r)[0, 1]) if len(r) > 2 else float("nan")
        if np.abs((step @ corners - corners)[:2]).max() < tol:
            break
    return t[:2], corr


def register_similarity(reference: np.ndarray, moving: np.ndarray, *, mask: np.ndarray | None = None,
                        start: np.ndarray | None = None) -> np.ndarray:
    """The similarity ``T`` (2x3) with ``moving(T p) ~ reference(p)``: reference -> moving pixels.

    DIS flow + a RANSAC similarity give the start (unless ``start`` is given); Gauss-Newton
    on the valid pixels ``mask`` of ``moving`` refines it, coarse (blur 3 px) then fine
    (blur 1 px), at exact sub-pixel positions. On exact renders it recovers the map to
    ~0.001 px. NaNs when it fails (no start, too few valid pixels, correlation below
    :data:`MIN_CORRELATION`).
    """
    ref = np.asarray(reference, dtype=np.float32)
    mov = np.asarray(moving, dtype=np.float32)
    m0 = _flow_start(ref, mov, mask) if start is None else np.asarray(start, dtype=np.float64)[:2]
    if m0 is None or not np.isfinite(m0).all():
        return np.full((2, 3), np.nan)
    t, _ = _refine(ref, mov, mask, m0, sigma=3.0, stride=4, iterations=10)
    if not np.isfinite(t).all():
        return t
    t, corr = _refine(ref, mov, mask, t, sigma=1.0, stride=2, iterations=15)
    if not np.isfinite(t).all() or not corr >= MIN_CORRELATION:
        return np.full((2, 3), np.nan)
    return t


def _valid_mask(input_to_output: np.ndarray, width: int, height: int, erode: int = 2) -> np.ndarray:
    ones = np.full((height, width), 255, np.uint8)
    warped = cv2.warpAffine(ones, np.asarray(input_to_output, dtype=np.float64)[:2], (width, height),
                            flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return cv2.erode(warped, np.ones((2 * erode + 1, 2 * erode + 1), np.uint8))


def register_outputs(references: np.ndarray, outputs: np.ndarray, masks: np.ndarray | None = None) -> np.ndarray:
    """(N, 3, 3) measured maps intended view -> output, one :func:`register_similarity` per frame."""
    maps = np.empty((len(references), 3, 3))
    for i, (ref, out) in enumerate(zip(references, outputs)):
        maps[i] = _full(register_similarity(ref, out, mask=None if masks is None else masks[i]))
    return maps


def _gray(frames: np.ndarray) -> np.ndarray:
    return np.stack([cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames])


# --------------------------------------------------------------------------- methods


def _check_methods(methods: Sequence[str]) -> list[str]:
    out = []
    for m in methods:
        m = VIDSTAB if m in ("vidstab", VIDSTAB) else m
        if m != VIDSTAB and m != INPUT and m not in catalogue.ESTIMATORS:
            raise SynthstabError(f"unknown method {m!r}; choose {VIDSTAB} or an estimator of "
                                 f"{', '.join(catalogue.ESTIMATORS)}")
        if m not in out:
            out.append(m)
    return out


def _row(scene: Scene, condition: str, method: str, measures: dict, border: float | None, **extra) -> dict:
    row = {"scene": scene.key, "condition": condition, "method": method, **measures, "border": border}
    row.update(extra)
    return row


def measure_ours(method: str, degraded_video: Path, work: Path, traj: Trajectory, *, weights=None,
                 clean: np.ndarray | None = None, references: np.ndarray | None = None,
                 check_output: bool = False, keep_output: bool = False) -> tuple[dict, dict]:
    """Stabilize ``degraded_video`` with estimator ``method``; (measures, extras).

    The measures come from ``plan.matrices`` (exact). With ``clean`` and ``references`` the
    clean frames warped by ``plan.matrices`` are also registered like vid.stab's outputs and
    compared with the analytic maps (``registration_check_px``). With ``check_output`` (for
    a clean input) the encoded output itself is decoded and registered
    (``output_check_px``): it proves that the driver's output is ``plan.matrices`` applied,
    the contract the exact measure rests on.
    """
    from pipeline.stabilizer.driver import stabilize_video

    out = work / f"{method}.mp4"
    result = stabilize_video(degraded_video, out, motion_method=method, weights=weights)
    w, h = traj.width, traj.height
    m = _full(result.plan.matrices)
    view_to_output = m @ traj.shake
    measures = residual_measures(view_to_output, w, h)
    extra = {"border": float(np.mean(border_from_matrices(m, w, h))), "crop": float(result.plan.crop),
             "failed_pairs": int(result.track.n_failed)}
    if references is not None:
        masks = np.stack([_valid_mask(mi, w, h) for mi in m])
        if clean is not None:
            warped = np.stack([cv2.warpAffine(f, mi[:2], (w, h), flags=cv2.INTER_LINEAR,
                                              borderMode=cv2.BORDER_REPLICATE) for f, mi in zip(_gray(clean), m)])
            measured = register_outputs(references, warped, masks)
            extra["registration_check_px"] = _agreement(measured, view_to_output, w, h)
            extra["registered"] = residual_measures(measured, w, h)
        if check_output:
            decoded = _gray(np.stack(list(video_io.iter_frames(out, max_frames=len(m)))))
            if len(decoded) == len(m):
                extra["output_check_px"] = _agreement(register_outputs(references, decoded, masks),
                                                      view_to_output, w, h)
            else:
                extra["output_check_px"] = {"error": f"decoded {len(decoded)} of {len(m)} frames"}
    if not keep_output:
        out.unlink(missing_ok=True)
    return measures, extra


def _agreement(measured: np.ndarray, analytic: np.ndarray, width: int, height: int) -> dict:
    # RMS over the four corners per frame
    diff = np.sqrt(np.mean(geometry.corner_distances(measured, analytic, width, height) ** 2, axis=-1))
    ok = np.isfinite(diff)
    return {"rms": float(np.sqrt(np.mean(diff[ok] ** 2))) if ok.any() else None,
            "max": float(diff[ok].max()) if ok.any() else None, "failed": int((~ok).sum())}


def measure_vidstab(degraded_video: Path, work: Path, traj: Trajectory, clean: np.ndarray,
                    references: np.ndarray, *, keep_output: bool = False) -> tuple[dict, dict]:
    """vid.stab on ``degraded_video``: detect there, replay on the clean frames, register."""
    w, h, n = traj.width, traj.height, traj.n_frames
    opts = VIDSTAB_OPTIONS
    trf = baselines.vidstab_detect(degraded_video, work / "vidstab.trf", shakiness=opts["shakiness"],
                                   accuracy=opts["accuracy"])
    replay = {"fps": traj.fps, "smoothing": opts["smoothing"], "optzoom": opts["optzoom"]}
    outputs = baselines.vidstab_transform_frames(trf, _gray(clean), crop="black", **replay)
    border = baselines.vidstab_border_mask(trf, n, w, h, **replay)
    valid = np.stack([cv2.erode((~b).astype(np.uint8) * 255, np.ones((5, 5), np.uint8)) for b in border])
    measured = register_outputs(references, outputs, valid)
    measures = residual_measures(measured, w, h)
    # vid.stab's input -> output map is T_i S_i^-1: its border by the same rule as ours (the
    # table's number); the rim mask flags a superset (conservative by under a pixel).
    ok = np.isfinite(measured).all(axis=(1, 2))
    analytic_border = border_from_matrices(measured[ok] @ np.linalg.inv(traj.shake[ok]), w, h)
    extra = {"border": float(analytic_border.mean()) if ok.any() else None,
             "border_mask": float(border.any(axis=(1, 2)).mean())}
    if keep_output:
        baselines.run_vidstab(degraded_video, work / "vid.stab.mp4", smoothing=opts["smoothing"],
                              optzoom=opts["optzoom"], shakiness=opts["shakiness"], accuracy=opts["accuracy"])
    return measures, extra


# --------------------------------------------------------------------------- the run


def write_input(frames: np.ndarray, path: Path, *, fps: float = DEFAULT_FPS, crf: int = INPUT_CRF) -> Path:
    """The degraded video every method reads: H.264 at ``crf``, reproducibly
    (:func:`pipeline.evaluation.baselines.encode_frames`, one x264 thread: a multi-threaded
    encode changes the bytes, and the scores by up to ~0.1 px, from run to run). Without
    ffmpeg, or at an odd size, :class:`pipeline.core.video_io.VideoWriter` (not bit-reproducible)."""
    h, w = frames.shape[1:3]
    if shutil.which("ffmpeg") and w % 2 == 0 and h % 2 == 0:
        return baselines.encode_frames(frames, path, fps=fps, crf=crf)
    with video_io.VideoWriter(path, fps=fps, width=w, height=h, crf=crf) as writer:
        for f in frames:
            writer.write(f)
    return Path(path)


def _clean_json(value):
    """Strict JSON: NaN and infinities become None, numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {str(k): _clean_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean_json(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(float(value)) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _pooled(checks: list) -> dict | None:
    """RMS and worst of several :func:`_agreement` results (None when there are none)."""
    checks = [c for c in checks if c and c.get("rms") is not None]
    if not checks:
        return None
    return {"rms_px": float(np.sqrt(np.mean([c["rms"] ** 2 for c in checks]))),
            "max_px": float(max(c["max"] for c in checks)), "failed_frames": int(sum(c["failed"] for c in checks))}


def _refuse(name: str):
    raise ValueError(f"non-strict JSON constant {name} in the yardstick's results")


def summarise(rows: list[dict]) -> dict:
    """``{method: {condition: {shake_px, shake_px_worst, roll_deg, roll_deg_worst, zoom, border, scenes}}}``."""
    out: dict = {}
    for r in rows:
        cell = out.setdefault(r["method"], {}).setdefault(r["condition"], {"_rows": []})
        cell["_rows"].append(r)
    for method in out.values():
        for cond, cell in method.items():
            rs = cell.pop("_rows")

            def vals(key):
                return [r[key] for r in rs if r.get(key) is not None and math.isfinite(r[key])]

            for key in ("shake_px", "roll_deg"):
                v = vals(key)
                cell[key] = float(np.mean(v)) if v else None
                cell[f"{key}_worst"] = float(np.max(v)) if v else None
            for key in ("zoom", "border"):
                v = vals(key)
                cell[key] = float(np.mean(v)) if v else None
            cell["scenes"] = len(rs)
    return out


def _cell(value, worst=None, digits: int = 2) -> str:
    if value is None:
        return "n/a"
    text = f"{value:.{digits}f}"
    return f"{text} ({worst:.{digits}f})" if worst is not None else text


def format_tables(summary: dict, conditions: Sequence[str]) -> str:
    """Markdown tables: shake (mean over scenes, worst in brackets), roll, zoom, border."""
    head = "| method | " + " | ".join(conditions) + " |\n|---|" + "---|" * len(conditions) + "\n"
    parts = []
    for title, key, worst, digits in (("Residual shake, px (mean over scenes, worst in brackets)", "shake_px", True, 2),
                                      ("Residual roll, deg (mean, worst)", "roll_deg", True, 3),
                                      ("Zoom (mean scale of the output)", "zoom", False, 3),
                                      ("Border (fraction of frames showing one)", "border", False, 2)):
        lines = [f"**{title}**\n", head.rstrip("\n")]
        for method, cells in summary.items():
            row = [_cell(cells.get(c, {}).get(key), cells.get(c, {}).get(f"{key}_worst") if worst else None, digits)
                   for c in conditions]
            lines.append(f"| {method} | " + " | ".join(row) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def run_yardstick(*, methods: Sequence[str] = DEFAULT_METHODS, conditions: Sequence[str] = CONDITIONS,
                  n_scenes: int = DEFAULT_SCENES, scenes: Sequence[str] | None = None, videos=None, seed: int = 0,
                  width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1], n_frames: int = DEFAULT_FRAMES,
                  fps: float = DEFAULT_FPS, spec: MotionSpec | None = None, weights=None,
                  json_path=None, out_dir=None, verify: bool = True, keep_videos: bool = False,
                  markdown: bool = True) -> dict:
    """Run the yardstick; print the tables; return (and optionally write) the results.

    Parameters
    ----------
    methods : estimator names of :data:`pipeline.core.catalogue.ESTIMATORS` and/or ``"vid.stab"``
        (the input's own numbers, method ``"input"``, are always reported first).
    conditions : a subset of :data:`CONDITIONS`.
    n_scenes, scenes, videos, seed : which stills (:func:`pick_scenes`); ``seed`` also seeds
        the shake (per scene) and every overlay.
    width, height, n_frames, fps : the rendered clips.
    weights : checkpoint folder for learned estimators.
    json_path : write the results there (strict JSON, atomically).
    out_dir : keep the degraded inputs (and with ``keep_videos``, vid.stab's real output) there.
    verify : also register our outputs like vid.stab's and report the agreement with the
        analytic maps (``registration_check_px``).
    """
    methods = _check_methods(methods)
    conditions = list(conditions)
    bad = [c for c in conditions if c not in CONDITIONS]
    if bad:
        raise SynthstabError(f"unknown condition(s) {', '.join(bad)}; choose from {', '.join(CONDITIONS)}")
    if VIDSTAB in methods and not baselines.has_vidstab():
        print("ffmpeg with vid.stab not found: skipping it", file=sys.stderr)
        methods.remove(VIDSTAB)
    base = make_trajectory(width, height, n_frames, fps=fps, spec=spec, seed=seed)
    chosen = pick_scenes(base, n=n_scenes, seed=seed, videos=videos, keys=scenes)
    rows: list[dict] = []
    work_root = Path(out_dir) if out_dir else Path(tempfile.mkdtemp(prefix="synthstab-yardstick-"))
    work_root.mkdir(parents=True, exist_ok=True)
    try:
        for si, scene in enumerate(chosen):
            traj = make_trajectory(width, height, n_frames, fps=fps, spec=spec, seed=seed * 1000 + si)
            scene = chosen[si] = fit_scene(scene, traj)  # each shake has its own footprint
            clean = render_clean(scene, traj)
            references = render_intended(scene, traj)
            for condition in conditions:
                print(f"yardstick: {scene.key} / {condition}", file=sys.stderr)
                frames = render_condition(scene, traj, condition, seed=seed * 1000 + si, clean=clean)
                work = work_root / scene.key / condition
                work.mkdir(parents=True, exist_ok=True)
                video = write_input(frames, work / "input.mp4", fps=fps)
                rows.append(_row(scene, condition, INPUT, residual_measures(traj.shake, width, height), 0.0))
                for method in methods:
                    try:
                        if method == VIDSTAB:
                            measures, extra = measure_vidstab(video, work, traj, clean, references,
                                                              keep_output=keep_videos)
                        else:
                            measures, extra = measure_ours(method, video, work, traj, weights=weights,
                                                           clean=clean if verify else None,
                                                           references=references if verify else None,
                                                           check_output=verify and condition == "clean",
                                                           keep_output=keep_videos)
                    except SynthstabError as err:
                        print(f"  {method} failed: {err}", file=sys.stderr)
                        measures, extra = {"shake_px": None, "roll_deg": None, "zoom": None}, {"error": str(err)}
                    rows.append(_row(scene, condition, method, measures, extra.pop("border", None), **extra))
                    r = rows[-1]
                    print(f"  {method}: shake {_cell(r['shake_px'])} px, roll {_cell(r['roll_deg'], digits=3)} deg,"
                          f" zoom {_cell(r['zoom'], digits=3)}, border {_cell(r['border'])}", file=sys.stderr)
                if not out_dir:
                    shutil.rmtree(work, ignore_errors=True)
    finally:
        if not out_dir:
            shutil.rmtree(work_root, ignore_errors=True)
    summary = summarise(rows)
    check = _pooled([r.get("registration_check_px") for r in rows])
    output_check = _pooled([r.get("output_check_px") for r in rows])
    results = _clean_json({
        "config": {"methods": [INPUT, *methods], "conditions": conditions, "seed": seed, "width": width,
                   "height": height, "frames": n_frames, "fps": fps, "hp_window": HP_WINDOW,
                   "motion": vars(spec or MotionSpec()), "vidstab": VIDSTAB_OPTIONS, "input_crf": INPUT_CRF},
        "scenes": [{"key": s.key, "source": s.source, "frame": s.frame_index, "scale": s.scale} for s in chosen],
        "rows": rows, "summary": summary, "registration_check": check, "output_check": output_check})
    tables = format_tables(results["summary"], conditions)
    print(tables if markdown else tables.replace("**", ""))
    if check:
        print(f"\nregistration vs analytic maps (ours, clean frames warped by plan.matrices): "
              f"rms {check['rms_px']:.4f} px, max {check['max_px']:.4f} px, {check['failed_frames']} failed")
    if output_check:
        print(f"registration of our encoded outputs (clean condition) vs analytic maps: "
              f"rms {output_check['rms_px']:.4f} px, max {output_check['max_px']:.4f} px, "
              f"{output_check['failed_frames']} failed")
    if json_path:
        atomic_write_json(json_path, results)
        json.loads(Path(json_path).read_text(), parse_constant=_refuse)  # strict JSON, or fail loudly
    return results
