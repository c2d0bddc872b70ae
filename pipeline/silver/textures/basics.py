"""The building blocks of every texture: periodic noise, per-texel grain, colours and blending.

Work is done in float32 RGB in [0, 1] and :func:`to_u8` converts at the end. Noise is
synthesised in the Fourier domain, so it is periodic: tiles that repeat over neighbouring
quads meet without seams. Physical sizes are in metres; ``ppm`` is texels per metre
(:data:`FACADE_PPM`, :data:`GROUND_PPM`).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.fft as sfft

FACADE_PPM = 48.0   # texels per metre on facades (a 1.2 m window is ~58 texels)


GROUND_PPM = 96.0   # texels per metre on the ground (seen close, at grazing angles)


def to_u8(img: np.ndarray) -> np.ndarray:
    """float [0, 1] -> uint8, contiguous RGB."""
    return np.ascontiguousarray(np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8))


@lru_cache(maxsize=256)
def _filter(h: int, w: int, sy: float, sx: float, roughness: float) -> np.ndarray:
    fy = np.fft.fftfreq(h).astype(np.float32)[:, None] * np.float32(sy)
    fx = np.fft.rfftfreq(w).astype(np.float32)[None, :] * np.float32(sx)
    return ((1.0 + fx * fx + fy * fy) ** (-1.0 / max(roughness, 1e-3))).astype(np.float32)


def noise(rng: np.random.Generator, h: int, w: int, scale_px, roughness: float = 1.0) -> np.ndarray:
    """Periodic band-limited noise (h, w) float32 with zero mean and unit std.

    Features are about ``scale_px`` texels and larger (a number, or ``(sy, sx)`` for
    anisotropic streaks); ``roughness`` > 1 keeps more fine detail.
    """
    h, w = int(h), int(w)
    sy, sx = (scale_px, scale_px) if np.isscalar(scale_px) else scale_px
    white = rng.random((h, w), dtype=np.float32)   # uniform: cheaper; filtered it is ~Gaussian anyway
    spec = sfft.rfft2(white)
    spec[0, 0] = 0.0
    spec *= _filter(h, w, round(float(sy), 2), round(float(sx), 2), round(float(roughness), 2))
    out = sfft.irfft2(spec, s=(h, w))
    out /= out.std() + 1e-8
    return out.astype(np.float32, copy=False)


def grain(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Per-texel white noise (h, w) float32, unit std (periodic by construction)."""
    g = rng.random((int(h), int(w)), dtype=np.float32)
    g -= 0.5
    g *= np.float32(3.4641016)  # unit std
    return g


def px(metres: float, ppm: float, multiple: int = 8) -> int:
    """Texels for a length, rounded to a multiple of 8 (fast FFT sizes)."""
    return max(multiple, int(round(metres * ppm / multiple)) * multiple)


def solid(h: int, w: int, rgb) -> np.ndarray:
    return np.broadcast_to(np.asarray(rgb, np.float32), (int(h), int(w), 3)).copy()


def jitter(rng: np.random.Generator, rgb, amount: float = 0.05) -> np.ndarray:
    return np.clip(np.asarray(rgb, np.float32) + rng.normal(0, amount, 3).astype(np.float32), 0.0, 1.0)


def cv_colour(rgb) -> tuple[float, float, float]:
    """A colour for cv2 drawing on float images."""
    return tuple(float(x) for x in np.asarray(rgb, np.float32)[:3])


def modulate(img: np.ndarray, field_: np.ndarray, amount: float) -> np.ndarray:
    """Multiply brightness by ``1 + amount * field``."""
    return img * (1.0 + amount * field_)[..., None]


def blend(img: np.ndarray, rgb, alpha: np.ndarray) -> np.ndarray:
    """Blend a colour (or image) over ``img`` with per-texel alpha (h, w)."""
    a = np.clip(alpha, 0.0, 1.0)[..., None]
    return img * (1.0 - a) + np.asarray(rgb, np.float32) * a
