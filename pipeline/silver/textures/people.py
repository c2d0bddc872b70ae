"""People's textures: skin and hair palettes, lat-long head maps with a face, and clothing
fabrics.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.silver.textures.basics import cv_colour, grain, jitter, modulate, noise, solid

SKIN = ((0.93, 0.76, 0.65), (0.85, 0.64, 0.5), (0.7, 0.5, 0.36), (0.5, 0.34, 0.24), (0.36, 0.24, 0.17))


HAIR = ((0.08, 0.06, 0.05), (0.25, 0.16, 0.09), (0.55, 0.4, 0.2), (0.75, 0.65, 0.45), (0.5, 0.5, 0.5),
        (0.45, 0.18, 0.08))


def head(rng: np.random.Generator, skin, hair, w: int = 64, h: int = 32) -> np.ndarray:
    """Lat-long map of a head: ``u`` = longitude with the face at u = 0.5, ``v`` up."""
    img = solid(h, w, skin)
    img = modulate(img, noise(rng, h, w, 4, 1.2), 0.04)
    ys = np.arange(h)[:, None] / (h - 1)          # 0 = top row (north pole)
    xs = np.arange(w)[None, :] / (w - 1)
    back = np.abs(xs - 0.5) > 0.5 * rng.uniform(0.45, 0.6)
    length = rng.uniform(0.3, 0.7)
    hair_m = (ys < 0.38) | (back & (ys < 0.38 + length * 0.5))
    img[hair_m] = np.asarray(hair, np.float32) * (0.9 + 0.2 * rng.random((int(hair_m.sum()), 1)).astype(np.float32))
    # eyes, brows, mouth around the front (u = 0.5)
    cx = w // 2
    ey = int(0.5 * h)
    for dx in (-w // 14, w // 14):
        cv2.circle(img, (cx + dx, ey), 1, cv_colour((0.1, 0.08, 0.08)), -1)
        cv2.line(img, (cx + dx - 2, ey - 3), (cx + dx + 2, ey - 3), cv_colour(np.asarray(hair) * 0.8), 1)
    cv2.line(img, (cx - 3, int(0.7 * h)), (cx + 3, int(0.7 * h)), cv_colour(np.asarray(skin) * 0.6), 1)
    img[int(0.55 * h):int(0.65 * h), cx] *= 0.85
    return img


CLOTH_COLOURS = ((0.1, 0.1, 0.12), (0.85, 0.85, 0.85), (0.15, 0.2, 0.4), (0.5, 0.1, 0.1), (0.2, 0.35, 0.2),
                 (0.55, 0.45, 0.3), (0.35, 0.35, 0.38), (0.75, 0.6, 0.2), (0.2, 0.3, 0.6), (0.6, 0.3, 0.45),
                 (0.9, 0.4, 0.1), (0.3, 0.2, 0.15))


def cloth(rng: np.random.Generator, colour, pattern: str | None = None, size_px: int = 64) -> np.ndarray:
    """Fabric: ``plain`` knit, ``stripes``, ``check``, ``denim``, with folds."""
    pattern = pattern if pattern is not None else str(rng.choice(["plain", "plain", "stripes", "check", "denim"]))
    h = w = size_px
    col = np.asarray(colour, np.float32)
    if pattern == "denim":
        col = jitter(rng, (0.2, 0.28, 0.45), 0.04)
    img = solid(h, w, col)
    if pattern == "stripes":
        period = int(rng.integers(4, 10))
        other = jitter(rng, CLOTH_COLOURS[int(rng.integers(0, len(CLOTH_COLOURS)))], 0.03)
        rows = (np.arange(h) % period < period // 2)[:, None, None]
        img = np.where(rows, img, other)
    elif pattern == "check":
        p = int(rng.integers(6, 14))
        other = np.clip(col * 0.6, 0, 1)
        a = ((np.arange(h)[:, None] // p + np.arange(w)[None, :] // p) % 2 == 0)
        img = np.where(a[..., None], img, other)
    img = modulate(img, grain(rng, h, w), 0.08 if pattern != "denim" else 0.18)
    img = modulate(img, noise(rng, h, w, 6, 1.2), 0.1)   # folds
    return np.clip(img, 0, 1)
