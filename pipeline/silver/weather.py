"""Weather and night as depth-aware post-processing of rendered frames.

Everything here works on one rendered frame at a time (BGR uint8 + depth in metres along
the optical axis, 0 = sky) and is seeded by ``recipe.seed``; the weather is **temporally
coherent**: rain drops and snow flakes are particles in *world* space with their own
motion (fall speed, wind with gusts, wobble), kept in a box that follows the camera
(positions wrap around it), projected every frame with the real (shaky) camera pose.
So the particles move across the image by their own motion, which dominates, plus the
parallax the camera gives them at their depth: the coherent distractor motion that makes
feature-based stabilizers lock onto weather. A particle's position is an analytic function
of ``t`` (no hidden state), so a frame does not depend on which frames were made before.

Conditions (from the recipe: ``weather`` in rain / fog / snow, ``night``, and
``weather_strength`` in [0, 1]; the numbers per weather are in :data:`WEATHER_PARAMS`):

- **fog**: ``I = I exp(-beta d) + A (1 - exp(-beta d))``, sky at infinite distance;
  visibility (5 % contrast) from 400 m at strength 0 down to 20 m at strength 1;
  airlight grey-white by day, dark by night (lamps then glow through bloom).
- **rain**: streaks, bright and semi-transparent, slanted by the wind, each as long as its
  fall during the exposure; drawn only where the drop is nearer than the scene; near
  drops wide and soft, far ones thin and faint; a rain veil (light fog), slight darkening
  and contrast loss; optionally a few drops on the lens (static refraction blobs).
- **snow**: soft flakes of random size falling slowly with wind drift and wobble, defocused
  when near; a snow cover on upward-facing surfaces (normals from depth; patchy in world
  coordinates, so it stays put as the camera moves), haze, brighter and lower contrast.
- **night** (the renderer already has low ambient and lamps): gain, bloom around bright
  lights, slight blur, and Poisson-Gaussian sensor noise (stronger, relatively, in dark
  regions).
- **all**: motion blur along the frame-to-frame image motion of the camera (from the
  previous pose; a global line kernel as long as the motion during the exposure,
  ``shutter`` = exposed fraction of the frame interval, 0.5 by default, which also sets the
  rain streak length) and weak per-frame sensor noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.silver.recipe import NORMAL_WEATHERS, SceneRecipe
from pipeline.silver.world import GL_TO_CV, project

_STREAM_PARTICLES = 0x5EA7
_STREAM_NOISE = 0x0153
_STREAM_STYLE = 0x57E1


def _luma(img: np.ndarray) -> np.ndarray:
    """Luma of a float BGR image in [0, 1]."""
    return img[..., 0] * 0.114 + img[..., 1] * 0.587 + img[..., 2] * 0.299


def _local_luma(img: np.ndarray, scale: int = 8, sigma: float = 2.0) -> np.ndarray:
    """Smooth local brightness (a cheap low-pass of the luma) at full resolution."""
    h, w = img.shape[:2]
    small = cv2.resize(_luma(img), (max(1, w // scale), max(1, h // scale)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def _splat(shape: tuple[int, int], u: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Bilinear splat of weights ``w`` at sub-pixel positions into a float32 (H, W) layer."""
    h, wd = shape
    out = np.zeros(h * wd, dtype=np.float64)
    if len(u) == 0:
        return out.reshape(h, wd).astype(np.float32)
    u0 = np.floor(u).astype(np.int64)
    v0 = np.floor(v).astype(np.int64)
    fu, fv = u - u0, v - v0
    gu, gv = 1 - fu, 1 - fv
    inside_u = ((u0 >= 0) & (u0 < wd), (u0 >= -1) & (u0 < wd - 1))   # columns u0, u0 + 1
    inside_v = ((v0 >= 0) & (v0 < h), (v0 >= -1) & (v0 < h - 1))      # rows v0, v0 + 1
    flat = v0 * wd + u0
    for du, dv, ww in ((0, 0, gu * gv), (1, 0, fu * gv), (0, 1, gu * fv), (1, 1, fu * fv)):
        ok = inside_u[du] & inside_v[dv]
        out += np.bincount(flat[ok] + (dv * wd + du), weights=(w * ww)[ok], minlength=h * wd)
    return out.reshape(h, wd).astype(np.float32)


def _in_front(depth: np.ndarray, u: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
    """True where a particle sample at (u, v) with depth z is nearer than the scene."""
    h, w = depth.shape
    ui = np.clip(np.rint(u).astype(np.int64), 0, w - 1)
    vi = np.clip(np.rint(v).astype(np.int64), 0, h - 1)
    d = depth[vi, ui]
    return (d <= 0) | (d > z)


def fog(img: np.ndarray, depth: np.ndarray, beta: float, airlight) -> np.ndarray:
    """Koschmieder fog on a float image: sky (depth 0) is at infinite distance."""
    d = np.where(depth > 0, depth, np.inf).astype(np.float32)
    trans = np.exp(-float(beta) * d)[..., None]
    return img * trans + np.asarray(airlight, dtype=np.float32) * (1.0 - trans)


def fog_beta(strength: float, v_clear: float = 400.0, v_dense: float = 20.0) -> float:
    """Extinction coefficient for a strength in [0, 1]: visibility (5 % contrast, 3/beta)
    interpolated geometrically from ``v_clear`` to ``v_dense`` metres."""
    s = float(np.clip(strength, 0.0, 1.0))
    vis = v_clear * (v_dense / v_clear) ** s
    return 3.0 / vis


def sensor_noise(img: np.ndarray, rng: np.random.Generator, shot: float, read: float) -> np.ndarray:
    """Poisson-Gaussian noise (Gaussian approximation): variance ``shot * I + read^2``."""
    sigma = np.sqrt(np.clip(img, 0.0, 1.0) * shot + read * read)
    return img + sigma * rng.standard_normal(img.shape, dtype=np.float32)


def _line_kernel(dx: float, dy: float) -> np.ndarray | None:
    """Normalised line kernel of the given extent (pixels), None when under a pixel."""
    length = float(np.hypot(dx, dy))
    if length < 1.0:
        return None
    n = int(np.ceil(length)) | 1
    k = np.zeros((n, n), np.float32)
    c = n // 2
    for s in np.linspace(-0.5, 0.5, 4 * n):
        x, y = c + s * dx, c + s * dy
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - x0, y - y0
        for xx, yy, ww in ((x0, y0, (1 - fx) * (1 - fy)), (x0 + 1, y0, fx * (1 - fy)),
                           (x0, y0 + 1, (1 - fx) * fy), (x0 + 1, y0 + 1, fx * fy)):
            if 0 <= xx < n and 0 <= yy < n:
                k[yy, xx] += ww
    return k / k.sum()


@dataclass(frozen=True)
class ParticleParams:
    """Rain drops or snow flakes of one weather (ranges are drawn per video)."""

    kind: str                           # "rain" (streaks) or "snow" (soft dots)
    density: tuple[float, float]        # particles per m^3: a + b * strength
    radius_m: float                     # half-width of the box around the camera
    height_m: float                     # box height above the ground
    wind_mps: tuple[float, float]       # wind speed range (direction uniform)
    fall_mps: tuple[float, float]
    gust: tuple[float, float]           # relative gust amplitude range
    gust_period_s: tuple[float, float]
    size_m: tuple[float, float]         # diameters (log-uniform)
    wobble_m: tuple[float, float] = (0.0, 0.0)
    wobble_hz: tuple[float, float] = (0.5, 1.5)


@dataclass(frozen=True)
class WeatherParams:
    """Everything that differs between weathers (see the module doc); None: not this weather's."""

    particles: ParticleParams | None = None
    haze: tuple[float, float] | None = None            # fog strength a + b * strength, for fog_beta
    airlight_day: tuple[float, float] = (0.0, 0.0)     # airlight grey range by day ...
    airlight_night: tuple[float, float] = (0.0, 0.0)   # ... and by night
    tint_day: tuple[float, float, float] = (1.0, 1.0, 1.0)    # BGR factors on the airlight grey
    tint_night: tuple[float, float, float] = (1.0, 1.0, 1.0)
    snow_cover: tuple[float, float] | None = None      # cover on upward surfaces a + b * strength
    lens_drop_chance: float = 0.0                      # chance of drops on the lens (default lens_drops)
    night_bloom: tuple[float, float] = (0.45, 0.025)   # glow amount, blur sigma (fraction of width)


_CLEAR = WeatherParams()
#: Every weather of a recipe: good weather (:data:`~pipeline.silver.recipe.NORMAL_WEATHERS`) is
#: clear; fog, rain and snow are named as the conditions are (:mod:`pipeline.core.conditions`).
WEATHER_PARAMS = {
    **{name: _CLEAR for name in NORMAL_WEATHERS},
    "fog": WeatherParams(haze=(0.0, 1.0), airlight_day=(0.72, 0.88), airlight_night=(0.05, 0.09),
                         tint_day=(1.02, 1.0, 0.98), tint_night=(0.9, 1.0, 1.15), night_bloom=(0.8, 0.05)),
    "rain": WeatherParams(
        particles=ParticleParams("rain", density=(3.0, 12.0), radius_m=10.0, height_m=8.0, wind_mps=(0.3, 2.5),
                                 fall_mps=(6.0, 9.0), gust=(0.1, 0.4), gust_period_s=(3.0, 8.0),
                                 size_m=(0.0015, 0.0035)),
        haze=(0.15, 0.45), airlight_day=(0.55, 0.7), airlight_night=(0.04, 0.07), lens_drop_chance=0.3,
        night_bloom=(0.8, 0.05)),
    "snow": WeatherParams(
        particles=ParticleParams("snow", density=(4.0, 16.0), radius_m=9.0, height_m=8.0, wind_mps=(0.2, 1.5),
                                 fall_mps=(0.6, 1.4), gust=(0.2, 0.6), gust_period_s=(3.0, 9.0),
                                 size_m=(0.006, 0.03), wobble_m=(0.03, 0.2), wobble_hz=(0.3, 1.2)),
        haze=(0.2, 0.5), airlight_day=(0.82, 0.92), airlight_night=(0.06, 0.1), tint_day=(1.03, 1.0, 0.98),
        tint_night=(1.03, 1.0, 0.98), snow_cover=(0.35, 0.65)),
}

class ParticleField:
    """Rain drops or snow flakes in world space, in a box that follows the camera.

    Positions are analytic in ``t``: ``p0 + wind displacement + fall + wobble``, wrapped
    into the box ``[eye_x - R, eye_x + R] x [eye_y - R, eye_y + R] x [0, height]``.
    """

    def __init__(self, rng: np.random.Generator, n: int, radius_m: float, height_m: float,
                 fall_mps: tuple[float, float], wind_mps: np.ndarray, gust: float, gust_period_s: float,
                 wobble_m: tuple[float, float] = (0.0, 0.0), wobble_hz: tuple[float, float] = (0.5, 1.5),
                 size_m: tuple[float, float] = (0.002, 0.004)):
        self.n, self.radius, self.height = int(n), float(radius_m), float(height_m)
        self.size = np.array([2 * self.radius, 2 * self.radius, self.height])
        self.p0 = rng.uniform(0.0, 1.0, (self.n, 3)) * self.size
        self.fall = rng.uniform(*fall_mps, self.n)
        self.wind_gain = rng.uniform(0.8, 1.2, self.n)
        self.wind = np.array([wind_mps[0], wind_mps[1], 0.0])
        self.gust, self.gust_period, self.gust_phase = float(gust), float(gust_period_s), rng.uniform(0, 2 * np.pi)
        self.wob_amp = rng.uniform(*wobble_m, (self.n, 2))
        self.wob_w = 2 * np.pi * rng.uniform(*wobble_hz, (self.n, 2))
        self.wob_ph = rng.uniform(0, 2 * np.pi, (self.n, 2))
        self._wobbles = bool(np.any(self.wob_amp != 0))
        # the same, one row per axis: per-axis constants then broadcast along whole rows
        # (on (N, 3) arrays numpy loops over rows of 3, several times slower)
        self._p0_t = np.ascontiguousarray(self.p0.T)
        self._wob_t = tuple(np.ascontiguousarray(a.T) for a in (self.wob_amp, self.wob_w, self.wob_ph))
        # log-uniform sizes (diameters, metres)
        self.diam = np.exp(rng.uniform(np.log(size_m[0]), np.log(size_m[1]), self.n))
        self.brightness = rng.uniform(0.6, 1.0, self.n)

    def _wind_disp(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Shared wind displacement (3,) since t = 0 and wind velocity (3,) at ``t``."""
        w = 2 * np.pi / self.gust_period
        g = 1.0 + self.gust * np.sin(w * t + self.gust_phase)
        disp = self.wind * (t - self.gust / w * (np.cos(w * t + self.gust_phase) - np.cos(self.gust_phase)))
        return disp, self.wind * g

    def state(self, t: float, eye: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (N, 3) and velocities (N, 3) at time ``t`` (views of (3, N) arrays)."""
        disp, wvel = self._wind_disp(t)
        q = self._p0_t + self.wind_gain[None, :] * disp[:, None]
        q[2] -= self.fall * t
        vel = self.wind_gain[None, :] * wvel[:, None]
        vel[2] = -self.fall
        if self._wobbles:  # (rain has none: adding its zero wobble changes nothing)
            amp, w, ph = self._wob_t
            phase = w * t + ph
            q[:2] += amp * np.sin(phase)
            vel[:2] += amp * w * np.cos(phase)
        lo = np.array([eye[0] - self.radius, eye[1] - self.radius, 0.0])[:, None]
        pos = lo + np.mod(q - lo, self.size[:, None])
        return pos.T, vel.T


def _particle_field(p: ParticleParams, style: np.random.Generator, prng: np.random.Generator, strength: float,
                    wind_dir: float) -> ParticleField:
    """The particles of ``p`` at ``strength``: wind speed and gusts from ``style``, the
    particles themselves from ``prng``."""
    wind = style.uniform(*p.wind_mps) * np.array([np.cos(wind_dir), np.sin(wind_dir)])
    density = p.density[0] + p.density[1] * strength
    return ParticleField(prng, int(density * (2 * p.radius_m) ** 2 * p.height_m), p.radius_m, p.height_m,
                         fall_mps=p.fall_mps, wind_mps=wind, gust=style.uniform(*p.gust),
                         gust_period_s=style.uniform(*p.gust_period_s), wobble_m=p.wobble_m,
                         wobble_hz=p.wobble_hz, size_m=p.size_m)


class WeatherEffect:
    """Stateful post-processing of one video (seeded; see the module doc).

    ``apply(bgr, depth, cam_pose, t) -> bgr``; ``cam_pose`` is the 4x4 camera-to-world
    (OpenGL) pose the frame was rendered with, ``t`` its time in seconds.
    """

    def __init__(self, recipe: SceneRecipe, K: np.ndarray, width: int, height: int, *,
                 strength: float | None = None, shutter: float = 0.5, motion_blur: bool = True,
                 noise: bool = True, lens_drops: bool | None = None):
        self.recipe = recipe
        self.K = np.asarray(K, dtype=np.float64)
        self.width, self.height = int(width), int(height)
        self.fps = float(recipe.fps)
        self.weather = recipe.weather
        self.night = bool(recipe.night)
        self.strength = float(np.clip(recipe.weather_strength if strength is None else strength, 0.0, 1.0))
        self.shutter = float(np.clip(shutter, 0.0, 1.0))
        self.motion_blur = bool(motion_blur)
        self.noise = bool(noise)
        self.exposure = self.shutter / self.fps   # seconds; rain streak length = speed x exposure
        seed = int(recipe.seed)
        self._seed = seed
        style = np.random.default_rng([seed, _STREAM_STYLE])
        prng = np.random.default_rng([seed, _STREAM_PARTICLES])
        s = self.strength
        if self.weather not in WEATHER_PARAMS:
            raise ValueError(f"unknown weather {self.weather!r}; choose one of {', '.join(WEATHER_PARAMS)}")
        params = self.params = WEATHER_PARAMS[self.weather]
        wind_dir = style.uniform(0, 2 * np.pi)
        self.fog_beta = 0.0
        self.airlight = np.array([0.0, 0.0, 0.0], np.float32)
        self.particles: ParticleField | None = None
        self.kind = "none" if params.particles is None else params.particles.kind
        self.snow_cover = 0.0
        if params.particles is not None:
            self.particles = _particle_field(params.particles, style, prng, s, wind_dir)
        if params.haze is not None:
            self.fog_beta = fog_beta(params.haze[0] + params.haze[1] * s)
            grey = style.uniform(*(params.airlight_night if self.night else params.airlight_day))
            tint = params.tint_night if self.night else params.tint_day
            self.airlight = (grey * np.array(tint)).astype(np.float32)
        if params.snow_cover is not None:
            self.snow_cover = float(np.clip(params.snow_cover[0] + params.snow_cover[1] * s, 0, 1))
            self._cover_freqs = style.uniform(0.05, 0.4, (4, 2)) * style.choice([-1, 1], (4, 2))
            self._cover_phase = style.uniform(0, 2 * np.pi, 4)
        # night look
        self.gain = float(style.uniform(1.2, 2.0)) if self.night else 1.0
        # sensor noise: variance = shot * I + read^2 (display units)
        if self.night:
            self.shot, self.read = 0.0015 * self.gain, 0.010 * self.gain
        else:
            self.shot, self.read = 0.0004, 0.002
        # lens drops (optional; only where the weather has a chance of them)
        if lens_drops is None:
            lens_drops = params.lens_drop_chance > 0 and style.random() < params.lens_drop_chance
        self._lens_map = self._make_lens_drops(style) if (lens_drops and params.lens_drop_chance > 0) else None
        self._prev: tuple[float, np.ndarray] | None = None
        self._rays = None

    # ------------------------------------------------------------------ helpers
    def _frame_rng(self, t: float) -> np.random.Generator:
        return np.random.default_rng([self._seed, _STREAM_NOISE, int(round(t * self.fps))])

    def _make_lens_drops(self, rng: np.random.Generator):
        h, w = self.height, self.width
        n = int(rng.integers(3, 9))
        map_x, map_y = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        rim = np.zeros((h, w), np.float32)
        mask = np.zeros((h, w), np.float32)
        for _ in range(n):
            r = float(rng.uniform(0.02, 0.07) * min(h, w))
            cx, cy = rng.uniform(0, w), rng.uniform(0, h)
            dx, dy = map_x - cx, map_y - cy
            rr = np.sqrt(dx * dx + dy * dy) / r
            inside = rr < 1.0
            # inside: a small inverted, magnified view of what is behind the drop
            k = -0.6
            map_x = np.where(inside, cx + dx * k * (1.0 - 0.3 * rr ** 2), map_x)
            map_y = np.where(inside, cy + dy * k * (1.0 - 0.3 * rr ** 2) - 0.5 * r, map_y)
            mask = np.maximum(mask, np.clip((1.0 - rr) * 6.0, 0, 1))
            rim = np.maximum(rim, np.exp(-((rr - 0.95) / 0.08) ** 2) * 0.35)
        return map_x, map_y, mask, rim

    def _snow_cover(self, img: np.ndarray, depth: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """Whiten upward-facing surfaces (normals from depth), patchy in world x, y."""
        h, w = depth.shape
        if self._rays is None or self._rays[0].shape != (h, w):
            K = self.K
            u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
            # float32 like the rest (K's float64 scalars would make these, and every later
            # step of a snowy frame, float64: twice the memory traffic and a slow sin)
            self._rays = (((u - K[0, 2]) / K[0, 0]).astype(np.float32), ((v - K[1, 2]) / K[1, 1]).astype(np.float32))
        rx, ry = self._rays
        z = depth.astype(np.float32)
        cam = (pose @ GL_TO_CV).astype(np.float32)  # OpenCV camera -> world
        R, o = cam[:3, :3], cam[:3, 3]
        # world coordinates of every pixel (x, y for the pattern, all three for normals)
        X = [(R[i, 0] * rx + R[i, 1] * ry + R[i, 2]) * z + o[i] for i in range(3)]

        def grad(a, axis):
            g = np.zeros_like(a)
            if axis == 1:
                g[:, 1:-1] = a[:, 2:] - a[:, :-2]
            else:
                g[1:-1] = a[2:] - a[:-2]
            return g

        du = [grad(a, 1) for a in X]
        dv = [grad(a, 0) for a in X]
        nz = du[0] * dv[1] - du[1] * dv[0]                      # world z of du x dv (inward)
        norm = np.sqrt((du[1] * dv[2] - du[2] * dv[1]) ** 2 + (du[2] * dv[0] - du[0] * dv[2]) ** 2 + nz ** 2)
        n_up = -nz / (norm + 1e-9)
        n_up[(z <= 0)] = 0.0
        n_up[:, [0, -1]] = 0.0
        n_up[[0, -1], :] = 0.0
        patch = np.zeros((h, w), np.float32)
        for (fx, fy), ph in zip(self._cover_freqs.astype(np.float32), self._cover_phase.astype(np.float32)):
            patch += np.sin(fx * X[0] + fy * X[1] + ph)
        patch = np.clip(0.75 + 0.175 * patch, 0.0, 1.0)
        up = np.clip((n_up - 0.55) * (1.0 / 0.3), 0.0, 1.0)
        cover = cv2.GaussianBlur(up * patch * np.float32(self.snow_cover), (0, 0), 0.8)[..., None]
        lum = cv2.GaussianBlur(_luma(img), (0, 0), 1.5)[..., None]
        snow = np.clip(2.2 * lum * np.array([1.04, 1.0, 0.97], np.float32), 0.0, 0.97)
        return img * (1.0 - cover) + snow * cover

    def particle_alpha(self, depth: np.ndarray, cam_pose: np.ndarray, t: float) -> np.ndarray:
        """Coverage (H, W) float32 in [0, 1] of the rain streaks / snow flakes at ``t`` (zeros
        without particles): where, and how opaquely, they are drawn over the scene."""
        depth = np.asarray(depth, dtype=np.float32)
        h, w = depth.shape
        pf = self.particles
        if pf is None:
            return np.zeros((h, w), np.float32)
        pose = np.asarray(cam_pose, dtype=np.float64)
        pos, vel = pf.state(t, pose[:3, 3])
        uv, z = project(pos, pose, self.K)
        f = float(self.K[1, 1])
        margin = 40.0
        vis = ((z > 0.3) & (uv[:, 0] > -margin) & (uv[:, 0] < w + margin)
               & (uv[:, 1] > -margin) & (uv[:, 1] < h + margin))
        idx = np.nonzero(vis)[0]
        if self.kind == "rain":
            tail = pos[idx] - vel[idx] * self.exposure
            uv1, z1 = project(tail, pose, self.K)
            ok = z1 > 0.2
            idx, uv1, z1 = idx[ok], uv1[ok], z1[ok]
            uv0, z0 = uv[idx], z[idx]
            length = np.linalg.norm(uv1 - uv0, axis=1)
            ns = np.clip(np.ceil(length / 0.7).astype(np.int64) + 1, 2, 400)
            width = f * pf.diam[idx] * 1.6 / z0                 # apparent width (px), motion-softened
            alpha = 0.8 * pf.brightness[idx] * np.minimum(1.0, 1.5 * width)
            thick = width > 1.6
            acc = np.zeros((h, w), np.float32)
            for sel, near in ((~thick, False), (thick, True)):
                ii = np.nonzero(sel)[0]
                if len(ii) == 0:
                    continue
                rep = np.repeat(ii, ns[ii])
                start = np.cumsum(ns[ii]) - ns[ii]
                k = np.arange(len(rep)) - np.repeat(start, ns[ii])
                s = k / (ns[rep] - 1.0)
                su = uv0[rep, 0] + s * (uv1[rep, 0] - uv0[rep, 0])
                sv = uv0[rep, 1] + s * (uv1[rep, 1] - uv0[rep, 1])
                sz = z0[rep] + s * (z1[rep] - z0[rep])
                spacing = (length[rep] / (ns[rep] - 1.0)).clip(1e-3, None)
                # splat along the streak, then blur across it: peak coverage ~ alpha
                sig = float(np.clip(np.median(width[ii]) / 2.5, 0.8, 4.0)) if near else 0.55
                wgt = alpha[rep] * spacing * np.sqrt(2 * np.pi) * sig * (0.7 if near else 1.0)
                keep = _in_front(depth, su, sv, sz)
                acc += cv2.GaussianBlur(_splat((h, w), su[keep], sv[keep], wgt[keep]), (0, 0), sig)
            return np.clip(acc, 0.0, 0.8)
        # snow: soft dots, blurred more when near (defocus)
        r = f * pf.diam[idx] / (2.0 * z[idx])
        mass = 1.0 * pf.brightness[idx] * np.pi * np.maximum(r, 0.3) ** 2
        sig = np.maximum(0.55, r / 1.3)
        sig = np.where(z[idx] < 1.2, sig * 1.8, sig)              # close flakes are out of focus
        classes = np.array([0.55, 1.1, 2.2, 4.4, 8.8])
        cls = np.argmin(np.abs(np.log(sig[:, None]) - np.log(classes[None, :])), axis=1)
        keep = _in_front(depth, uv[idx, 0], uv[idx, 1], z[idx])
        acc = np.zeros((h, w), np.float32)
        for c, sc in enumerate(classes):
            sel = keep & (cls == c)
            if sel.any():
                layer = _splat((h, w), uv[idx[sel], 0], uv[idx[sel], 1], mass[sel])
                acc += cv2.GaussianBlur(layer, (0, 0), float(sc))
        return np.clip(acc, 0.0, 0.95)

    def _particles(self, img: np.ndarray, depth: np.ndarray, pose: np.ndarray, t: float) -> np.ndarray:
        a = self.particle_alpha(depth, pose, t)[..., None]
        local = _local_luma(img)
        if self.kind == "rain":
            # drops refract light from a wide cone: brighter than what is behind them
            base, gain = (0.06, 1.3) if self.night else (0.45, 0.8)
            L = np.clip(np.maximum(base + gain * local, 1.15 * local), 0.0, 1.0)[..., None] * np.ones(3, np.float32)
        else:
            base = 0.06 if self.night else 0.55
            L = np.clip(base + 1.2 * local, 0.0, 1.0)[..., None] * np.array([1.03, 1.0, 0.98], np.float32)
        return img * (1.0 - a) + L * a

    def _motion_blur(self, img: np.ndarray, pose: np.ndarray, t: float) -> np.ndarray:
        prev = self._prev
        if prev is None or not self.motion_blur or self.shutter <= 0:
            return img
        t0, p0 = prev
        dt = t - t0
        if not (0 < dt <= 1.5 / self.fps):
            return img
        # image motion of a few points at a nominal 10 m depth (rotation dominates)
        h, w = img.shape[:2]
        K = self.K
        pts = np.array([[w * 0.25, h * 0.25], [w * 0.75, h * 0.25], [w * 0.5, h * 0.5],
                        [w * 0.25, h * 0.75], [w * 0.75, h * 0.75]])
        d_cv = np.column_stack([(pts[:, 0] - K[0, 2]) / K[0, 0], (pts[:, 1] - K[1, 2]) / K[1, 1], np.ones(5)]) * 10.0
        cam_to_world = pose @ GL_TO_CV
        world = d_cv @ cam_to_world[:3, :3].T + cam_to_world[:3, 3]
        uv_prev, _ = project(world, p0, K)
        motion = (pts - uv_prev).mean(axis=0) * (self.exposure / dt)
        kern = _line_kernel(float(motion[0]), float(motion[1]))
        if kern is None:
            return img
        return cv2.filter2D(img, -1, kern, borderType=cv2.BORDER_REFLECT)

    def _bloom(self, img: np.ndarray, amount: float, sigma_frac: float) -> np.ndarray:
        bright = np.clip(img - 0.75, 0.0, None)
        h, w = img.shape[:2]
        small = cv2.resize(bright, (max(1, w // 4), max(1, h // 4)), interpolation=cv2.INTER_AREA)
        small = cv2.GaussianBlur(small, (0, 0), max(1.0, sigma_frac * w / 4))
        glow = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
        return img + amount * glow

    # ------------------------------------------------------------------ main
    def apply(self, bgr: np.ndarray, depth: np.ndarray, cam_pose: np.ndarray, t: float) -> np.ndarray:
        """The frame with this video's weather, night look, blur and noise (BGR uint8)."""
        if bgr.shape[:2] != depth.shape:
            raise ValueError(f"frame {bgr.shape} and depth {depth.shape} differ")
        pose = np.asarray(cam_pose, dtype=np.float64)
        img = bgr.astype(np.float32) * (1.0 / 255.0)
        depth = np.asarray(depth, dtype=np.float32)
        s = self.strength
        if self.snow_cover > 0:
            img = self._snow_cover(img, depth, pose)
        if self.fog_beta > 0:
            airlight = self.airlight
            if self.night:  # lamps light the haze around them (crude in-scattering)
                glow = _local_luma(img, scale=8, sigma=4.0)[..., None]
                airlight = airlight + 0.8 * glow * np.array([0.9, 1.0, 1.1], np.float32)
            img = fog(img, depth, self.fog_beta, airlight)
        if self.kind == "rain":
            img = img * (1.0 - 0.12 * s)
            img = img * (1.0 - 0.1 * s) + (0.1 * s) * img.mean(axis=(0, 1), keepdims=True)
        if self.kind == "snow":
            img = img * (1.0 - 0.12 * s) + (0.12 * s) * self.airlight
        if self.particles is not None:
            img = self._particles(img, depth, pose, t)
        if self._lens_map is not None:
            mx, my, mask, rim = self._lens_map
            refr = cv2.GaussianBlur(cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT),
                                    (0, 0), 1.2)
            m = mask[..., None]
            img = img * (1 - m) + (refr * 1.05) * m
            img = img * (1.0 - rim[..., None])
        if self.night:
            img = img * self.gain
            img = self._bloom(img, *self.params.night_bloom)
            img = cv2.GaussianBlur(img, (0, 0), 0.6)
        img = self._motion_blur(img, pose, t)
        self._prev = (float(t), pose.copy())
        if self.noise:
            img = sensor_noise(img, self._frame_rng(t), self.shot, self.read)
        return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)

    def reset(self) -> None:
        """Forget the previous frame (motion blur restarts)."""
        self._prev = None


def make_weather(recipe: SceneRecipe, K: np.ndarray, **kwargs) -> WeatherEffect:
    """The weather of ``recipe`` for frames of ``recipe.width x recipe.height``."""
    return WeatherEffect(recipe, K, recipe.width, recipe.height, **kwargs)
