"""Ground materials: asphalt (grain, aggregate, cracks, patches, manholes, drains), worn road
paint, paving, kerbs, grass, dirt, snow, and the wet look of rain.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.silver.textures.basics import GROUND_PPM, blend, cv_colour, grain, jitter, modulate, noise, solid


def snow_tex(rng: np.random.Generator, h: int, w: int, ppm: float = GROUND_PPM, tracks: bool = False) -> np.ndarray:
    """Bright snow: subtle drifts, sparkle, optional tyre tracks / footprints (slush)."""
    img = solid(h, w, (0.9, 0.92, 0.96))
    img = modulate(img, noise(rng, h, w, 0.5 * ppm, 1.2), 0.035)
    img = modulate(img, noise(rng, h, w, 0.05 * ppm, 1.5), 0.03)
    img = modulate(img, grain(rng, h, w), 0.02)
    if tracks:  # wheel tracks at fixed u (1.6 m apart) so they line up along a column of tiles
        slush = noise(rng, h, w, 0.08 * ppm, 1.5)
        xs = (np.arange(w, dtype=np.float32)[None, :] + 0.5) / ppm
        for c in (0.7, 2.3):
            if c < w / ppm:
                band = np.exp(-((xs - c) / 0.13) ** 2) * np.ones((h, 1), np.float32)
                img = blend(img, (0.5, 0.51, 0.53), band * np.clip(0.55 + 0.3 * slush, 0, 1))
    return np.clip(img, 0, 1)


def asphalt(rng: np.random.Generator, size_px: int, ppm: float = GROUND_PPM, *, variant: str = "plain",
            wet: bool = False) -> np.ndarray:
    """A periodic asphalt tile: grain, aggregate, tone variation, cracks/patches/manhole."""
    h = w = int(size_px)
    g = rng.uniform(0.22, 0.32)
    img = solid(h, w, (g, g, g * 1.02))
    img = modulate(img, noise(rng, h, w, 0.8 * ppm, 1.2), 0.1)      # large tone
    img = modulate(img, noise(rng, h, w, 0.04 * ppm, 1.5), 0.12)    # small-scale
    img = modulate(img, grain(rng, h, w), 0.16)                      # aggregate
    spk = rng.random((h, w), dtype=np.float32)
    img = blend(img, (0.55, 0.55, 0.53), (spk > 0.985).astype(np.float32) * 0.6)
    img = blend(img, (0.08, 0.08, 0.08), (spk < 0.02).astype(np.float32) * 0.6)
    # tyre polish / oil stains
    oil = np.clip(noise(rng, h, w, 0.3 * ppm, 1.0) - 1.2, 0, None)
    img = modulate(img, -oil, 0.3)
    if variant in ("cracked", "patched"):
        for _ in range(int(rng.integers(2, 6))):
            p = rng.uniform(0.1, 0.9, 2) * [w, h]
            pts = [p.copy()]
            ang = rng.uniform(0, 2 * np.pi)
            for _ in range(int(rng.integers(6, 20))):
                ang += rng.normal(0, 0.6)
                p = p + np.array([np.cos(ang), np.sin(ang)]) * rng.uniform(3, 12)
                pts.append(p.copy())
            cv2.polylines(img, [np.asarray(pts, np.int32)], False, cv_colour((0.06, 0.06, 0.06)), 1, cv2.LINE_AA)
    if variant == "patched":
        x0, y0 = int(rng.integers(5, w // 2)), int(rng.integers(5, h // 2))
        x1, y1 = x0 + int(rng.integers(w // 5, w // 2)), y0 + int(rng.integers(h // 5, h // 2))
        tone = rng.choice([0.7, 1.3])
        img[y0:y1, x0:x1] *= tone
        cv2.rectangle(img, (x0, y0), (x1, y1), cv_colour((0.07, 0.07, 0.07)), 2)
    if variant == "manhole":
        c = (int(w * rng.uniform(0.3, 0.7)), int(h * rng.uniform(0.3, 0.7)))
        r = int(0.32 * ppm)
        cv2.circle(img, c, r + 3, cv_colour((0.2, 0.2, 0.2)), -1)
        cv2.circle(img, c, r, cv_colour((0.24, 0.23, 0.22)), -1)
        for k in range(-r, r, 6):
            cv2.line(img, (c[0] - r, c[1] + k), (c[0] + r, c[1] + k), cv_colour((0.16, 0.16, 0.16)), 2)
        cv2.circle(img, c, r, cv_colour((0.1, 0.1, 0.1)), 2)
    if variant == "drain":
        x0 = int(0.05 * w)
        y0 = int(rng.uniform(0.2, 0.6) * h)
        cv2.rectangle(img, (x0, y0), (x0 + int(0.4 * ppm), y0 + int(0.6 * ppm)), cv_colour((0.12, 0.12, 0.12)), -1)
        for k in range(y0 + 3, y0 + int(0.6 * ppm), 5):
            cv2.line(img, (x0 + 2, k), (x0 + int(0.4 * ppm) - 2, k), cv_colour((0.3, 0.3, 0.3)), 1)
    if wet:
        img = wet_look(rng, img, ppm)
    return np.clip(img, 0, 1)


def wet_look(rng: np.random.Generator, img: np.ndarray, ppm: float) -> np.ndarray:
    """Rain: darker, more saturated, with puddles (still darker, smoother)."""
    h, w = img.shape[:2]
    img = img * 0.62
    puddle = np.clip((noise(rng, h, w, 0.6 * ppm, 1.0) - 0.7) * 2.0, 0, 1)
    smooth = cv2.GaussianBlur(img, (0, 0), 3)
    img = img * (1 - puddle[..., None]) + (smooth * 0.55 + np.asarray((0.05, 0.06, 0.08), np.float32)) * puddle[..., None]
    return img


def paint(rng: np.random.Generator, h: int, w: int, base: np.ndarray, mask: np.ndarray,
          rgb=(0.88, 0.88, 0.84), wear: float = 0.25) -> np.ndarray:
    """Worn road paint over ``base`` where ``mask`` (h, w) is 1."""
    wr = noise(rng, h, w, 6.0, 1.5)
    a = mask * np.clip(1.2 - wear * 2 - 0.35 * wr, 0, 1) * (0.75 + 0.25 * grain(rng, h, w).clip(-1, 1))
    return blend(base, rgb, a)


def pavers(rng: np.random.Generator, size_px: int, ppm: float = GROUND_PPM, *, pattern: str = "slabs",
           colour=None, wet: bool = False) -> np.ndarray:
    """Sidewalk paving: ``slabs`` (square 0.4-0.6 m), ``bricks`` (running bond), ``hex``-ish offset."""
    h = w = int(size_px)
    size_m = w / ppm
    base = np.asarray(colour if colour is not None else
                      [(0.62, 0.6, 0.57), (0.55, 0.4, 0.35), (0.7, 0.66, 0.58), (0.48, 0.48, 0.5)]
                      [int(rng.integers(0, 4))], np.float32)
    ys = (np.arange(h, dtype=np.float32)[:, None] + 0.5) / ppm
    xs = (np.arange(w, dtype=np.float32)[None, :] + 0.5) / ppm
    if pattern == "bricks":
        n = max(1, int(round(size_m / 0.2)))
        L, Hh = size_m / n, size_m / (2 * n)
        row = np.floor(ys / Hh).astype(np.int32)
        xo = xs + (row % 2) * L / 2
        col = np.floor(xo / L).astype(np.int32)
        fy, fx = ys / Hh - row, xo / L - col
        jt = 0.006
        joint = (fy * Hh < jt) | (fx * L < jt)
    else:
        n = max(1, int(round(size_m / (0.5 if pattern == "slabs" else 0.3))))
        s = size_m / n
        row = np.floor(ys / s).astype(np.int32)
        xo = xs + ((row % 2) * s / 2 if pattern == "offset" else 0)
        col = np.floor(xo / s).astype(np.int32)
        fy, fx = ys / s - row, xo / s - col
        jt = 0.008
        joint = (fy * s < jt) | (fx * s < jt)
    table = rng.normal(0, 0.012, (41, 43, 3)).astype(np.float32)
    table += rng.normal(0, 0.07, (41, 43, 1)).astype(np.float32)
    img = base * (1.0 + table[row % 41, col % 43])
    img = modulate(img, noise(rng, h, w, 0.03 * ppm, 1.5), 0.06)
    img = modulate(img, grain(rng, h, w), 0.08)
    img = modulate(img, np.clip(noise(rng, h, w, 0.25 * ppm, 1.0) - 1.0, 0, None), -0.25)  # stains
    img = blend(img, base * 0.35, joint.astype(np.float32) * 0.85)
    for _ in range(int(rng.integers(0, 4))):  # chewing gum / dark spots
        cv2.circle(img, (int(rng.integers(0, w)), int(rng.integers(0, h))), int(rng.integers(1, 3)),
                   cv_colour((0.2, 0.2, 0.2)), -1)
    if wet:
        img = wet_look(rng, img, ppm)
    return np.clip(img, 0, 1)


def kerb(rng: np.random.Generator, h: int, w: int, ppm: float = GROUND_PPM, wet: bool = False) -> np.ndarray:
    """Granite kerb stones (long axis along the image rows' direction = v)."""
    g = rng.uniform(0.55, 0.68)
    img = solid(h, w, (g, g, g * 0.98))
    img = modulate(img, grain(rng, h, w), 0.12)
    spk = rng.random((h, w), dtype=np.float32)
    img = blend(img, (0.15, 0.15, 0.15), (spk < 0.05).astype(np.float32) * 0.5)
    img = modulate(img, noise(rng, h, w, 0.2 * ppm, 1.0), 0.05)
    stone = max(4, int(1.0 * ppm))
    for y in range(0, h, stone):
        img[y:y + 2] *= 0.4
    if wet:
        img = wet_look(rng, img, ppm)
    return np.clip(img, 0, 1)


def grass(rng: np.random.Generator, size_px: int, ppm: float = GROUND_PPM, dirt: float = 0.2) -> np.ndarray:
    h = w = int(size_px)
    base = jitter(rng, (0.28, 0.42, 0.16), 0.03)
    img = solid(h, w, base)
    img = modulate(img, noise(rng, h, w, 0.3 * ppm, 1.2), 0.15)
    blades = grain(rng, h, w)
    blades = cv2.GaussianBlur(blades, (0, 0), sigmaX=0.5, sigmaY=1.5)
    img = modulate(img, blades, 0.5)
    d = np.clip((noise(rng, h, w, 0.4 * ppm, 1.0) - (1.0 - dirt * 2)) * 1.5, 0, 1)
    img = blend(img, jitter(rng, (0.4, 0.32, 0.22), 0.03) * (1 + 0.2 * grain(rng, h, w)[..., None]), d)
    return np.clip(img, 0, 1)


def dirt(rng: np.random.Generator, size_px: int, ppm: float = GROUND_PPM) -> np.ndarray:
    h = w = int(size_px)
    img = solid(h, w, jitter(rng, (0.38, 0.3, 0.22), 0.03))
    img = modulate(img, noise(rng, h, w, 0.1 * ppm, 1.4), 0.15)
    img = modulate(img, grain(rng, h, w), 0.15)
    for _ in range(int(rng.integers(5, 15))):  # pebbles / leaves
        cv2.circle(img, (int(rng.integers(0, w)), int(rng.integers(0, h))), int(rng.integers(1, 4)),
                   cv_colour(jitter(rng, (0.55, 0.5, 0.4), 0.1)), -1)
    return np.clip(img, 0, 1)
