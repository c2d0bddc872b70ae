"""Car textures: number plates (EU and US), wheels and the shared detail tiles (tyres, glass,
lights, grille, trim).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.silver.textures.basics import cv_colour, grain, jitter, modulate, noise, solid
from pipeline.silver.textures.lettering import put_text_fit

PLATE_ASPECT = 520.0 / 110.0   # EU plate; US plates are 305 x 152 mm


def plate(rng: np.random.Generator, style: str | None = None, height_px: int = 40) -> np.ndarray:
    """A number plate with random letters/digits: ``eu`` (blue band) or ``us`` (state text)."""
    style = style if style is not None else str(rng.choice(["eu", "us"], p=[0.65, 0.35]))
    L = "ABCDEFGHJKLMNPRSTUVWXYZ"
    D = "0123456789"
    if style == "eu":
        h, w = height_px, int(round(height_px * PLATE_ASPECT))
        img = solid(h, w, (0.95, 0.95, 0.92) if rng.random() < 0.85 else (0.95, 0.8, 0.1))
        band = max(4, w // 12)
        img[:, :band] = (0.0, 0.2, 0.6)
        put_text_fit(img, str(rng.choice(list("DFINLBEAPS"))), (0, h // 2, band, h), (0.95, 0.95, 0.95), rng,
                     font=cv2.FONT_HERSHEY_SIMPLEX, thickness=1)
        f = int(rng.integers(0, 3))
        if f == 0:
            text = "".join(rng.choice(list(L), 2)) + "-" + "".join(rng.choice(list(D), 3)) + "-" + "".join(rng.choice(list(L), 2))
        elif f == 1:
            text = "".join(rng.choice(list(L), int(rng.integers(1, 3)))) + " " + "".join(rng.choice(list(L), 2)) + " " + \
                "".join(rng.choice(list(D), int(rng.integers(2, 5))))
        else:
            text = "".join(rng.choice(list(D), 1)) + "".join(rng.choice(list(L), 3)) + "".join(rng.choice(list(D), 3))
        put_text_fit(img, text, (band + 2, 2, w - 2, h - 2), (0.05, 0.05, 0.05), rng, font=cv2.FONT_HERSHEY_DUPLEX,
                     thickness=max(1, h // 16))
    else:
        h, w = height_px, int(round(height_px * 2.0))
        img = solid(h, w, (0.95, 0.95, 0.95))
        ink = [(0.1, 0.15, 0.5), (0.5, 0.05, 0.05), (0.05, 0.05, 0.05)][int(rng.integers(0, 3))]
        if rng.random() < 0.4:
            grad = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
            img = img * (1 - 0.3 * grad) + np.asarray((0.9, 0.6, 0.3), np.float32) * 0.3 * grad
        put_text_fit(img, str(rng.choice(["CALIFORNIA", "TEXAS", "OHIO", "NEVADA", "OREGON", "MAINE", "IOWA",
                                          "FLORIDA"])), (4, 1, w - 4, h // 4), ink, rng, thickness=1)
        text = "".join(rng.choice(list(D), 1)) + "".join(rng.choice(list(L), 3)) + "".join(rng.choice(list(D), 3))
        put_text_fit(img, text, (3, h // 4, w - 3, h - h // 8), ink, rng, font=cv2.FONT_HERSHEY_DUPLEX,
                     thickness=max(1, h // 14))
    cv2.rectangle(img, (0, 0), (img.shape[1] - 1, img.shape[0] - 1), cv_colour((0.1, 0.1, 0.1)), 1)
    return img


def wheel(rng: np.random.Generator, size_px: int = 64) -> np.ndarray:
    """Tyre with a rim (for the wheel's outer disc); the tread face uses the tyre colour."""
    s = size_px
    img = solid(s, s, (0.06, 0.06, 0.06))
    c = (s // 2, s // 2)
    rim = jitter(rng, [(0.7, 0.7, 0.72), (0.2, 0.2, 0.22), (0.5, 0.5, 0.52)][int(rng.integers(0, 3))], 0.03)
    cv2.circle(img, c, int(s * 0.3), cv_colour(rim), -1)
    n = int(rng.integers(5, 11))
    for k in range(n):
        a = 2 * np.pi * k / n
        cv2.line(img, c, (int(c[0] + s * 0.28 * np.cos(a)), int(c[1] + s * 0.28 * np.sin(a))), cv_colour(rim * 0.5), 2)
    cv2.circle(img, c, int(s * 0.07), cv_colour(rim * 0.7), -1)
    return img


def car_details(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Shared car tiles: tyre tread, headlight, taillight, grille, trim, lights-on."""
    t = {"tyre": modulate(solid(32, 32, (0.07, 0.07, 0.07)), grain(rng, 32, 32), 0.2),
         "trim": modulate(solid(16, 16, (0.08, 0.08, 0.09)), grain(rng, 16, 16), 0.1)}
    # windows: sky reflection gradient inside black rubber frames and pillars
    ys = np.linspace(0, 1, 48, dtype=np.float32)[:, None, None]
    for name, w, pillars in (("glass_side", 160, (0.0, 0.5, 1.0)), ("glass_front", 96, (0.0, 1.0))):
        g = np.asarray((0.32, 0.38, 0.45), np.float32) * (1 - ys) + np.asarray((0.06, 0.07, 0.08), np.float32) * ys
        g = np.broadcast_to(g, (48, w, 3)).copy()
        g = modulate(g, noise(rng, 48, w, 12, 1.0), 0.15)
        xs = np.arange(w, dtype=np.float32)[None, :]
        d = np.abs((xs - np.arange(48, dtype=np.float32)[:, None] * 0.8) - w * 0.4) / w
        g += (np.clip(0.08 - d, 0, None) * 2.5)[..., None]          # a glare streak
        g[-4:] = 0.03
        g[:3] = 0.03
        for p in pillars:
            x = int(p * (w - 1))
            g[:, max(0, x - 4):x + 4] = 0.03
        t[name] = np.clip(g, 0, 1)
    hl = solid(32, 64, (0.8, 0.82, 0.85))
    cv2.ellipse(hl, (20, 16), (14, 10), 0, 0, 360, cv_colour((0.95, 0.95, 0.9)), -1)
    cv2.ellipse(hl, (46, 16), (10, 8), 0, 0, 360, cv_colour((0.7, 0.72, 0.78)), -1)
    t["headlight"] = hl
    tl = solid(32, 64, (0.55, 0.02, 0.02))
    tl[:, 44:] = (0.85, 0.45, 0.05)
    tl[12:20] *= 1.4
    t["taillight"] = np.clip(tl, 0, 1)
    gr = solid(32, 128, (0.1, 0.1, 0.11))
    for x in range(0, 128, 6):
        gr[:, x:x + 2] = (0.25, 0.25, 0.27)
    gr[12:20, 56:72] = (0.75, 0.75, 0.78)  # badge
    t["grille"] = gr
    return t
