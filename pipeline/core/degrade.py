"""Screen-space degradations: bad weather and low light painted over finished frames.

One function per condition of the vocabulary (:mod:`pipeline.core.conditions`), each taking
a clip of frames and a seeded generator, so that the test beds that degrade real frames
(the exact yardstick, the affine benchmark's real pairs) show the same weather under the
same names. Silver renders its weather in the scene instead (depth-aware, world-space
particles: :mod:`pipeline.silver.weather`); these overlays know no depth and are
attached to the screen.

Every overlay is temporally coherent over the clip (``frames[i]`` is frame ``i``): rain
streaks fall together, snow flakes drift with gusts, fog wisps drift with the wind, so a
tracker that locks onto the weather follows it, not the scene. They are designed to defeat
feature trackers (a test bed that everything passes measures nothing):

- :func:`fog`: a dense airlight veil (transmission ~0.1, denser at the top, slowly
  drifting wisps) plus a little sensor noise: contrast is crushed to a few grey levels;
- :func:`rain`: many bright, semi-transparent motion-blurred streaks falling together under a
  light veil;
- :func:`snow`: many bright flakes of several sizes drifting down together with gusts,
  under a bright veil;
- :func:`night`: the scene given ~170x less light, shot and read noise (Poisson-Gaussian),
  gained 4x and gamma-encoded (:func:`night_sensor` on the frames' linear light; the
  yardstick feeds it motion-blurred linear radiance with lamps instead);
- :func:`noise`: Gaussian sensor noise alone (an extra condition, no weather).

Four harder extra conditions model what real adverse footage adds (the yardstick renders
them on request, :data:`pipeline.core.conditions.HARD_CONDITIONS`):

- :func:`dense_fog`: uneven haze whose density pattern stays fixed in the frame (thickest
  at the bottom, contrast down to ~10 %): its airlight gradients do not move with the scene,
  so flow and corners there read zero motion;
- :func:`lens_drops`: water drops on the lens, fixed to the screen: each shows a blurred,
  inverted view of its surroundings inside a dark rim with a highlight (corners a tracker
  loves, none of them moving with the scene);
- :func:`night_codec`: :func:`night` recorded by a cheap camera: MPEG-4 Part 2 at a coarse
  quantiser, whose 8x8 blocks stay fixed to the screen and smear the noise;
- :func:`fog_drops`: dense fog seen through drops on the lens (a car in fog and rain): the
  haze leaves the scene a few grey levels, the drops keep all of theirs, so every corner
  and most of the flow sit on the drops.

Conventions: frames are ``(N, H, W, 3)`` uint8 BGR arrays; every function returns a new
array of the same shape and dtype and draws from ``rng`` in a fixed order (the same
generator state gives the same frames). Amplitudes are given for a 270 px short side and
scale with the frame's height.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from pipeline.core.conditions import NORMAL, canonical_condition
from pipeline.core.video_io import codec_roundtrip

#: The night camera (:func:`night_sensor`): exposure relative to the day frame (~170x less
#: light), ISO gain, electrons at saturation of the unamplified signal, read noise (electrons).
NIGHT_EXPOSURE, NIGHT_GAIN, FULL_WELL, READ_NOISE = 0.006, 4.0, 6000.0, 3.0
#: Display gamma: linear light = (value / 255) ** GAMMA.
GAMMA = 2.2
#: Standard deviation (grey levels) of :func:`noise`.
NOISE_SIGMA = 12.0


def _check_frames(frames, name: str = "frames") -> np.ndarray:
    f = np.asarray(frames)
    if f.ndim != 4 or f.shape[-1] != 3 or f.dtype != np.uint8 or 0 in f.shape:
        raise ValueError(f"{name} must be a non-empty (N, H, W, 3) uint8 clip, got {f.dtype} {f.shape}")
    return f


def _to_uint8(frame: np.ndarray) -> np.ndarray:
    return np.clip(frame + 0.5, 0, 255).astype(np.uint8)


def _smooth_noise(rng: np.random.Generator, height: int, width: int, cell: float) -> np.ndarray:
    """(height, width) float32 smooth value noise in [-1, 1] with features of ~``cell`` px."""
    gh, gw = int(height / cell) + 3, int(width / cell) + 3
    small = rng.uniform(-1.0, 1.0, (gh, gw)).astype(np.float32)
    big = cv2.resize(small, (int(gw * cell), int(gh * cell)), interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(big, (0, 0), cell / 3.0)[:height, :width]


def _wrap(p: np.ndarray, width: int, height: int, margin: float) -> np.ndarray:
    """Positions wrapped into the frame plus ``margin`` on every side (particles re-enter)."""
    p[:, 0] = np.mod(p[:, 0] + margin, width + 2 * margin) - margin
    p[:, 1] = np.mod(p[:, 1] + margin, height + 2 * margin) - margin
    return p


def fog(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A dense airlight veil with drifting wisps, and a little sensor noise (module doc).

    Parameters
    ----------
    frames : (N, H, W, 3) uint8 BGR clip.
    rng : the generator every random draw comes from.

    Returns
    -------
    (N, H, W, 3) uint8.
    """
    clean = _check_frames(frames)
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
        out[i] = _to_uint8(frame)
    return out


def rain(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Bright, semi-transparent streaks falling together past the lens, under a light veil.

    One velocity for every drop (screen-attached rain), slightly slanted; each streak as long
    as the drop falls during the exposure; ~1800 drops at 480x270, as many per pixel at any
    size. Parameters and returns as :func:`fog`.
    """
    clean = _check_frames(frames)
    n, h, w = clean.shape[:3]
    k = h / 270.0
    count = int(1800 * (w * h) / (480 * 270))
    v = np.array([rng.uniform(-0.18, 0.18), 1.0]) * 26.0 * k
    p0 = rng.uniform([0, 0], [w, h], size=(count, 2))
    length = rng.uniform(0.35, 0.6, count)       # fraction of the per-frame travel
    alpha = rng.uniform(0.12, 0.45, count)
    thick = rng.random(count) < 0.2
    veil, veil_t = np.array([178.0, 176.0, 172.0], np.float32), 0.8
    out = np.empty_like(clean)
    for i in range(n):
        layer = np.zeros((h, w), np.float32)
        p = _wrap(p0 + v * i, w, h, 30.0 * k)
        tail = p - v[None] * length[:, None]
        for (x0, y0), (x1, y1), a, tk in zip(p, tail, alpha, thick):
            cv2.line(layer, (int(x0 * 16), int(y0 * 16)), (int(x1 * 16), int(y1 * 16)), float(a), 2 if tk else 1,
                     cv2.LINE_AA, 4)
        layer = np.clip(cv2.GaussianBlur(layer, (0, 0), 0.6) * 1.6, 0, 0.8)[..., None]
        frame = clean[i].astype(np.float32) * 0.9 * veil_t + veil * (1 - veil_t)
        frame = frame * (1 - layer) + 235.0 * layer
        frame += rng.normal(0.0, 1.0, frame.shape).astype(np.float32)
        out[i] = _to_uint8(frame)
    return out


def snow(frames: np.ndarray, rng: np.random.Generator, *, fps: float = 30.0) -> np.ndarray:
    """Bright flakes of several sizes drifting down together with sideways gusts, under a
    bright veil (most flakes small, a few large; nearly one common velocity).

    Parameters
    ----------
    frames, rng : as :func:`fog`.
    fps : the clip's frame rate (the gusts come every 2-4 s).

    Returns
    -------
    (N, H, W, 3) uint8.
    """
    clean = _check_frames(frames)
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    n, h, w = clean.shape[:3]
    k = h / 270.0
    count = int(1500 * (w * h) / (480 * 270))
    p0 = rng.uniform([0, 0], [w, h], size=(count, 2))
    size = rng.random(count) ** 2                          # most flakes small, a few large
    radius = (0.8 + 3.2 * size) * k
    alpha = 0.55 + 0.45 * size * rng.uniform(0.6, 1.0, count)
    speed = 1.0 + 0.12 * (size - 0.5) + rng.normal(0, 0.03, count)  # nearly coherent
    fall = 2.8 * k
    gust_f, gust_phase = rng.uniform(0.25, 0.45) / fps, rng.uniform(0, 2 * np.pi)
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
        p = _wrap(p0 + np.column_stack([sway[i] * speed, fall * i * speed]), w, h, margin)
        for (x, y), r, a in zip(p, radius, alpha):
            cv2.circle(layer, (int(x * 16), int(y * 16)), max(1, int(r * 16)), float(a), -1, cv2.LINE_AA, 4)
        layer = np.minimum(cv2.GaussianBlur(layer, (0, 0), 0.7 * k), 1.0)[..., None]
        frame = clean[i].astype(np.float32) * veil_t + veil * (1 - veil_t)
        frame = frame * (1 - layer) + 248.0 * layer
        frame += rng.normal(0.0, 1.0, frame.shape).astype(np.float32)
        out[i] = _to_uint8(frame)
    return out


def to_linear(image: np.ndarray) -> np.ndarray:
    """Linear light in [0, 1] (float32) of a uint8 image: ``(value / 255) ** GAMMA``."""
    return (np.asarray(image).astype(np.float32) / 255.0) ** GAMMA


def night_sensor(linear: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """What the night camera records of linear radiance (1 = the day frame's white).

    Per frame: :data:`NIGHT_EXPOSURE` of the light, Poisson shot noise at :data:`FULL_WELL`
    electrons and Gaussian read noise (:data:`READ_NOISE`), gained :data:`NIGHT_GAIN`
    times, clipped and gamma-encoded.

    Parameters
    ----------
    linear : (H, W, 3) or (N, H, W, 3) float array, >= 0 (negative values are clipped).
    rng : the generator of the noise, drawn frame by frame (shot, then read noise).

    Returns
    -------
    uint8 array of ``linear``'s shape.
    """
    lin = np.asarray(linear)
    if lin.ndim not in (3, 4) or lin.shape[-1] != 3 or not np.issubdtype(lin.dtype, np.floating):
        raise ValueError(f"linear must be a float (H, W, 3) frame or (N, H, W, 3) clip, got {lin.dtype} {lin.shape}")
    clip = lin[None] if lin.ndim == 3 else lin
    out = np.empty(clip.shape, np.uint8)
    for i, frame in enumerate(clip):
        signal = np.clip(frame, 0.0, None) * NIGHT_EXPOSURE
        electrons = rng.poisson(signal * FULL_WELL).astype(np.float32) + rng.normal(0, READ_NOISE, signal.shape)
        value = np.clip(NIGHT_GAIN * electrons / FULL_WELL, 0.0, 1.0) ** (1 / GAMMA)
        out[i] = np.clip(value * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return out[0] if lin.ndim == 3 else out


def night(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The clip shot at night: :func:`night_sensor` of its linear light (no lamps, no motion
    blur: the frames are already exposed). Parameters and returns as :func:`fog`."""
    return night_sensor(to_linear(_check_frames(frames)), rng)


def noise(frames: np.ndarray, rng: np.random.Generator, *, sigma: float = NOISE_SIGMA) -> np.ndarray:
    """Gaussian sensor noise of ``sigma`` grey levels, independent per pixel and frame.
    Parameters and returns as :func:`fog`."""
    clean = _check_frames(frames)
    return _to_uint8(clean.astype(np.float32) + rng.normal(0.0, sigma, clean.shape).astype(np.float32))


#: :func:`dense_fog`: transmission where the haze is thickest and where it is thinnest.
DENSE_FOG_T = (0.06, 0.30)
#: :func:`night_codec`: MPEG-4 Part 2 at this fixed quantiser (2 fine .. 31 coarse; ~250
#: kbit/s for a 480x270 night clip at 30 fps): an old phone or a cheap dashcam.
NIGHT_CODEC_Q = 10


def dense_fog(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Uneven haze fixed in the frame: transmission from ``DENSE_FOG_T[0]`` (the bottom and
    the thickest patches) to ``DENSE_FOG_T[1]``, static over the clip, plus sensor noise.
    Parameters and returns as :func:`fog`."""
    clean = _check_frames(frames)
    n, h, w = clean.shape[:3]
    rows = np.linspace(0.0, 1.0, h, dtype=np.float32)[:, None]
    patches = 0.5 + 0.5 * _smooth_noise(rng, h, w, cell=0.5 * h)    # [0, 1], large and static
    density = np.clip(0.55 * rows + 0.6 * patches - 0.1, 0.0, 1.0)    # thickest near the ground
    lo, hi = DENSE_FOG_T
    t = (hi - density * (hi - lo))[..., None].astype(np.float32)
    airlight = np.array([206.0, 204.0, 200.0], np.float32) * (1.0 + 0.04 * patches[..., None])
    veil = airlight * (1.0 - t)
    scatter = 0.004 * h  # forward scattering softens what the haze lets through
    out = np.empty_like(clean)
    for i in range(n):
        frame = cv2.GaussianBlur(clean[i].astype(np.float32), (0, 0), scatter) * t + veil
        frame += rng.normal(0.0, 1.5, frame.shape).astype(np.float32)
        out[i] = _to_uint8(frame)
    return out


def _drop_layer(rng: np.random.Generator, h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Static drops: per-pixel opacity (H, W, 1), refraction maps (H, W) x and y, and the
    rim-and-highlight shading (H, W, 1) to add."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    alpha = np.zeros((h, w), np.float32)
    shade = np.zeros((h, w), np.float32)
    map_x, map_y = xx.copy(), yy.copy()
    for _ in range(int(rng.integers(10, 18))):
        r = float(rng.uniform(0.04, 0.10)) * h
        cx, cy = rng.uniform(0.05 * w, 0.95 * w), rng.uniform(0.05 * h, 0.95 * h)
        d = np.hypot(xx - cx, yy - cy) / r
        inside = np.clip((1.0 - d) * r / 1.5, 0.0, 1.0)             # a 1.5 px soft edge
        # a drop is a small lens: it shows its surroundings inverted and minified
        take = inside > alpha
        map_x[take] = (cx - 1.8 * (xx - cx))[take]
        map_y[take] = (cy - 1.8 * (yy - cy))[take]
        alpha = np.maximum(alpha, inside)
        rim = np.exp(-((d - 0.9) / 0.12) ** 2) * inside
        spot = np.exp(-((xx - (cx - 0.35 * r)) ** 2 + (yy - (cy - 0.4 * r)) ** 2) / (2 * (0.12 * r) ** 2))
        shade += -70.0 * rim + 120.0 * spot * (d < 1)
    return alpha[..., None], map_x, map_y, shade[..., None]


def lens_drops(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Water drops on the lens, fixed to the screen (module doc). Parameters and returns as
    :func:`fog`."""
    clean = _check_frames(frames)
    n, h, w = clean.shape[:3]
    alpha, map_x, map_y, shade = _drop_layer(rng, h, w)
    sigma = 0.02 * h
    out = np.empty_like(clean)
    for i in range(n):
        frame = clean[i].astype(np.float32)
        blurred = cv2.GaussianBlur(frame, (0, 0), sigma)
        seen = cv2.remap(blurred, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT101)
        out[i] = _to_uint8(frame * (1.0 - alpha) + (seen * 0.85 + 20.0) * alpha + shade)
    return out


def fog_drops(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """:func:`dense_fog`, then :func:`lens_drops` on the lens in front of it. Parameters and
    returns as :func:`fog`."""
    return lens_drops(dense_fog(frames, rng), rng)


def night_codec(frames: np.ndarray, rng: np.random.Generator, *, fps: float = 30.0) -> np.ndarray:
    """:func:`night`, then :func:`block_codec`. Parameters and returns as :func:`fog`."""
    return block_codec(night(frames, rng), fps=fps)


def block_codec(frames: np.ndarray, *, fps: float = 30.0) -> np.ndarray:
    """``frames`` through MPEG-4 Part 2 at :data:`NIGHT_CODEC_Q`: :func:`night_codec`'s block
    damage, also for frames already dark (the yardstick renders its night itself)."""
    clip = _check_frames(frames)
    return codec_roundtrip(clip, codec="mpeg4", quantiser=NIGHT_CODEC_Q, fps=max(1, round(fps)))


#: The degradation of each condition of the vocabulary (``normal`` leaves the frames as they are).
DEGRADATIONS = {"fog": fog, "rain": rain, "snow": snow, "night": night, "noise": noise,
                "dense-fog": dense_fog, "lens-drops": lens_drops, "night-codec": night_codec, "fog-drops": fog_drops}


def degrade(frames: np.ndarray, condition: str, rng: np.random.Generator, *, fps: float = 30.0) -> np.ndarray:
    """``frames`` under ``condition`` (a name or alias of :mod:`pipeline.core.conditions`).

    ``normal`` returns a copy; ``fps`` goes to :func:`snow`. ValueError for an unknown name.
    """
    name = canonical_condition(condition)
    if name == NORMAL:
        return _check_frames(frames).copy()
    if name in ("snow", "night-codec"):
        return DEGRADATIONS[name](frames, rng, fps=fps)
    return DEGRADATIONS[name](frames, rng)
