"""Vegetation: foliage (leaf clumps, autumn colours, snow on leaves) and bark.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.silver.textures.basics import blend, cv_colour, grain, jitter, modulate, noise, solid


def foliage(rng: np.random.Generator, size_px: int = 256, snow: bool = False, autumn: float = 0.0) -> np.ndarray:
    """Dense leaves: clumps with dark gaps, then many small leaves in varied greens."""
    h = w = int(size_px)
    leaf = np.array([0.2, 0.36, 0.1], np.float32) * (1 - autumn) + np.array([0.55, 0.38, 0.1], np.float32) * autumn
    leaf = jitter(rng, leaf, 0.02)
    clumps = noise(rng, h, w, 10, 1.0)
    img = solid(h, w, leaf * 0.25)
    img = blend(img, leaf * 0.7, np.clip(clumps * 0.8 + 0.5, 0, 1))
    n = int(h * w / 9)
    xs, ys = rng.integers(0, w, n), rng.integers(0, h, n)
    light = np.clip(clumps[ys, xs] * 0.35 + 1.0, 0.3, 1.6) * rng.uniform(0.6, 1.25, n)
    hue = rng.normal(0, 0.03, (n, 3))
    ang = rng.uniform(0, 180, n)
    size = rng.integers(1, 4, n)
    for i in range(n):
        c = np.clip(leaf * light[i] + hue[i], 0, 1)
        cv2.ellipse(img, (int(xs[i]), int(ys[i])), (int(size[i]) + 1, int(size[i])), float(ang[i]), 0, 360, cv_colour(c), -1)
    img = modulate(img, grain(rng, h, w), 0.08)
    if snow:
        s = np.clip((noise(rng, h, w, 6, 1.3) - 0.2) * 2, 0, 1)
        img = blend(img, (0.9, 0.92, 0.95), s * 0.85)
    return np.clip(img, 0, 1)


def bark(rng: np.random.Generator, h: int = 256, w: int = 128) -> np.ndarray:
    base = jitter(rng, (0.33, 0.27, 0.21), 0.04)
    img = solid(h, w, base)
    streak = grain(rng, h, w)
    streak = cv2.GaussianBlur(streak, (0, 0), sigmaX=1.0, sigmaY=8.0)
    img = modulate(img, streak / (streak.std() + 1e-6), 0.25)
    img = modulate(img, noise(rng, h, w, 10, 1.2), 0.12)
    img = modulate(img, grain(rng, h, w), 0.08)
    return np.clip(img, 0, 1)
