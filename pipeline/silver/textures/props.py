"""Street furniture materials: bench wood, metal, plastic containers, trash bags and
traffic-sign faces.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.silver.textures.basics import blend, cv_colour, grain, jitter, modulate, noise, solid
from pipeline.silver.textures.lettering import put_text_fit, random_word


def wood(rng: np.random.Generator, h: int = 64, w: int = 256, colour=None) -> np.ndarray:
    """Bench planks along the image width: grain lines, knots, plank gaps."""
    base = np.asarray(colour if colour is not None else jitter(rng, (0.5, 0.33, 0.18), 0.05), np.float32)
    img = solid(h, w, base)
    g = grain(rng, h, w)
    g = cv2.GaussianBlur(g, (0, 0), sigmaX=12.0, sigmaY=0.8)
    img = modulate(img, g / (g.std() + 1e-6), 0.15)
    img = modulate(img, grain(rng, h, w), 0.05)
    for k in range(1, 4):
        y = int(k * h / 4)
        img[y - 1:y + 1] *= 0.35
    for _ in range(int(rng.integers(1, 4))):
        cv2.ellipse(img, (int(rng.integers(0, w)), int(rng.integers(0, h))), (5, 2), 0, 0, 360, cv_colour(base * 0.6), -1)
    return np.clip(img, 0, 1)


def metal(rng: np.random.Generator, h: int = 64, w: int = 64, colour=(0.6, 0.61, 0.63), rust: float = 0.1) -> np.ndarray:
    img = solid(h, w, colour)
    br = cv2.GaussianBlur(grain(rng, h, w), (0, 0), sigmaX=0.5, sigmaY=6.0)
    img = modulate(img, br / (br.std() + 1e-6), 0.05)
    img = modulate(img, noise(rng, h, w, 8, 1.2), 0.06)
    r = np.clip((noise(rng, h, w, 4, 1.3) - (2.2 - rust * 4)), 0, 1)
    img = blend(img, (0.45, 0.25, 0.12), r)
    return np.clip(img, 0, 1)


def plastic(rng: np.random.Generator, h: int, w: int, colour, label: bool = True) -> np.ndarray:
    img = solid(h, w, colour)
    img = modulate(img, noise(rng, h, w, 6, 1.2), 0.05)
    img = modulate(img, grain(rng, h, w), 0.03)
    dirt_ = np.clip(np.linspace(-0.5, 1.0, h, dtype=np.float32)[:, None] * np.ones((1, w), np.float32), 0, 1)
    img = modulate(img, dirt_ * (0.5 + 0.5 * noise(rng, h, w, 4, 1.2)), -0.2)
    for k in range(1, 5):  # ribs
        img[:, int(k * w / 5)] *= 0.75
    if label:
        put_text_fit(img, str(rng.choice(["RECYCLE", "PAPER", "GLASS", "WASTE", "BIO", "PLASTIC"])),
                     (w // 6, h // 5, 5 * w // 6, h // 2), (0.95, 0.95, 0.95), rng)
    return np.clip(img, 0, 1)


def bag(rng: np.random.Generator, size_px: int = 128, colour=None) -> np.ndarray:
    """Trash-bag plastic: dark, with wrinkle highlights."""
    h = w = size_px
    base = np.asarray(colour if colour is not None else
                      [(0.05, 0.05, 0.06), (0.08, 0.1, 0.2), (0.15, 0.15, 0.15), (0.6, 0.6, 0.2)]
                      [int(rng.choice(4, p=[0.6, 0.15, 0.15, 0.1]))], np.float32)
    img = solid(h, w, base)
    wr = noise(rng, h, w, 6, 1.5)
    ridges = np.clip(1.0 - np.abs(wr) * 3.0, 0, 1) ** 3
    img = img + (ridges * 0.35)[..., None]
    img = modulate(img, noise(rng, h, w, 20, 1.0), 0.2)
    return np.clip(img, 0, 1)


def traffic_sign(rng: np.random.Generator, kind: str, size_px: int = 96) -> np.ndarray:
    """Sign faces: ``stop``, ``no_entry``, ``speed``, ``warning``, ``parking``, ``blue``, ``street``, ``poster``."""
    s = size_px
    img = solid(s, s, (0.6, 0.6, 0.62))  # the back/edge colour (outside the shape)
    c = (s // 2, s // 2)
    r = s // 2 - 3
    if kind == "no_entry":
        cv2.circle(img, c, r, cv_colour((0.8, 0.08, 0.08)), -1)
        cv2.rectangle(img, (s // 5, s // 2 - s // 10), (4 * s // 5, s // 2 + s // 10), cv_colour((0.95, 0.95, 0.95)), -1)
    elif kind == "speed":
        cv2.circle(img, c, r, cv_colour((0.8, 0.08, 0.08)), -1)
        cv2.circle(img, c, int(r * 0.78), cv_colour((0.95, 0.95, 0.95)), -1)
        put_text_fit(img, str(rng.choice(["30", "50", "20", "40", "60"])), (s // 5, s // 4, 4 * s // 5, 3 * s // 4),
                     (0.05, 0.05, 0.05), rng, font=cv2.FONT_HERSHEY_DUPLEX)
    elif kind == "stop":
        pts = np.array([[c[0] + r * np.cos(a), c[1] + r * np.sin(a)] for a in np.arange(8) * np.pi / 4 + np.pi / 8],
                       np.int32)
        cv2.fillPoly(img, [pts], cv_colour((0.8, 0.08, 0.08)))
        put_text_fit(img, "STOP", (s // 6, s // 3, 5 * s // 6, 2 * s // 3), (0.95, 0.95, 0.95), rng,
                     font=cv2.FONT_HERSHEY_DUPLEX)
    elif kind == "warning":
        pts = np.array([[c[0], 4], [s - 4, s - 8], [4, s - 8]], np.int32)
        cv2.fillPoly(img, [pts], cv_colour((0.8, 0.08, 0.08)))
        inner = ((pts - np.array(c)) * 0.7 + np.array([c[0], c[1] + 4])).astype(np.int32)
        cv2.fillPoly(img, [inner], cv_colour((0.95, 0.95, 0.9)))
        cv2.putText(img, "!", (c[0] - s // 16, s - s // 4), cv2.FONT_HERSHEY_DUPLEX, s / 60, cv_colour((0, 0, 0)), 2)
    elif kind == "parking":
        cv2.rectangle(img, (4, 4), (s - 4, s - 4), cv_colour((0.1, 0.3, 0.7)), -1)
        put_text_fit(img, "P", (s // 5, s // 6, 4 * s // 5, 5 * s // 6), (0.95, 0.95, 0.95), rng,
                     font=cv2.FONT_HERSHEY_DUPLEX)
    elif kind == "blue":
        cv2.circle(img, c, r, cv_colour((0.1, 0.3, 0.7)), -1)
        cv2.arrowedLine(img, (c[0], s - s // 5), (c[0], s // 5), cv_colour((0.95, 0.95, 0.95)), max(2, s // 12),
                        tipLength=0.35)
    elif kind == "street":
        img[:] = (0.1, 0.3, 0.6) if rng.random() < 0.5 else (0.1, 0.4, 0.2)
        cv2.rectangle(img, (2, 2), (s - 3, s - 3), cv_colour((0.95, 0.95, 0.95)), 2)
        put_text_fit(img, random_word(rng)[:8] + " ST", (6, s // 4, s - 6, 3 * s // 4), (0.95, 0.95, 0.95), rng)
    else:  # poster / advertisement
        img[:] = rng.random(3) * 0.8 + 0.1
        for _ in range(int(rng.integers(3, 8))):
            cv2.rectangle(img, tuple(int(v) for v in rng.integers(0, s, 2)), tuple(int(v) for v in rng.integers(0, s, 2)),
                          cv_colour(rng.random(3)), -1)
        put_text_fit(img, random_word(rng), (4, s // 10, s - 4, s // 3), (0.98, 0.98, 0.98), rng)
        put_text_fit(img, str(rng.choice(["SALE", "NEW", "2025", "LIVE", "TOUR", "OPEN"])), (4, 2 * s // 3, s - 4, s - 6),
                     (0.05, 0.05, 0.05), rng)
    return img
