"""Wall materials of the buildings: facade styles, brick and stone bonds, concrete panels,
plaster, siding, and the cornices and roofs above them.

Brick courses are sized to divide the tile, so a wall tile repeats without seams.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.silver.textures.basics import FACADE_PPM, blend, cv_colour, grain, jitter, modulate, noise, px, solid
from pipeline.silver.textures.ground import snow_tex

WALL_KINDS = ("brick", "concrete", "plaster", "glass", "siding", "stone")


@dataclass
class FacadeStyle:
    """The look of one family of buildings; sizes in metres."""

    kind: str
    wall: np.ndarray
    trim: np.ndarray            # frames, sills, cornices
    bay_w: float
    floor_h: float
    ground_h: float
    win_w: float
    win_h: float
    sill_h: float               # window bottom above the floor
    mullion: str                # none | cross | vertical | tee | grid
    shutters: bool
    balcony: bool               # geometry hint for the scene builder
    shop_prob: float            # how likely a ground tile is a shop front

    @property
    def tile_w(self) -> float:
        return 2 * self.bay_w

    @property
    def tile_h(self) -> float:
        return 2 * self.floor_h


def random_style(rng: np.random.Generator, kind: str | None = None) -> FacadeStyle:
    kind = str(rng.choice(WALL_KINDS, p=[0.28, 0.18, 0.26, 0.08, 0.08, 0.12])) if kind is None else kind
    if kind == "brick":
        wall = jitter(rng, [(0.55, 0.27, 0.18), (0.62, 0.38, 0.26), (0.45, 0.25, 0.2), (0.7, 0.58, 0.42),
                            (0.5, 0.44, 0.4)][int(rng.integers(0, 5))], 0.04)
    elif kind == "concrete":
        g = rng.uniform(0.5, 0.72)
        wall = jitter(rng, (g, g * 0.98, g * 0.94), 0.03)
    elif kind == "glass":
        wall = jitter(rng, [(0.25, 0.35, 0.42), (0.2, 0.3, 0.28), (0.35, 0.38, 0.42), (0.18, 0.22, 0.3)]
                      [int(rng.integers(0, 4))], 0.03)
    elif kind == "stone":
        wall = jitter(rng, (0.72, 0.66, 0.56), 0.05)
    elif kind == "siding":
        wall = jitter(rng, [(0.75, 0.75, 0.7), (0.55, 0.62, 0.66), (0.7, 0.62, 0.5), (0.45, 0.5, 0.45)]
                      [int(rng.integers(0, 4))], 0.04)
    else:  # plaster: the classic European palette
        wall = jitter(rng, [(0.86, 0.8, 0.66), (0.82, 0.66, 0.52), (0.74, 0.76, 0.72), (0.9, 0.86, 0.8),
                            (0.7, 0.52, 0.42), (0.78, 0.74, 0.56), (0.62, 0.7, 0.72), (0.86, 0.72, 0.7)]
                      [int(rng.integers(0, 8))], 0.04)
    trim = jitter(rng, [(0.92, 0.92, 0.9), (0.2, 0.2, 0.22), (0.45, 0.3, 0.2), (0.35, 0.4, 0.38),
                        (0.75, 0.72, 0.65)][int(rng.integers(0, 5))], 0.03)
    bay_w = float(rng.uniform(2.4, 3.6)) if kind != "glass" else float(rng.uniform(1.5, 2.2))
    floor_h = float(rng.uniform(2.9, 3.6))
    win_w = float(np.clip(rng.normal(1.25, 0.18), 0.8, bay_w - 0.5)) if kind != "glass" else bay_w - 0.12
    win_h = float(np.clip(rng.normal(1.5, 0.2), 1.0, floor_h - 1.0)) if kind != "glass" else floor_h - 0.9
    return FacadeStyle(
        kind=kind, wall=wall, trim=trim, bay_w=bay_w, floor_h=floor_h, ground_h=float(rng.uniform(3.6, 4.6)),
        win_w=win_w, win_h=win_h, sill_h=float(rng.uniform(0.75, 0.95)) if kind != "glass" else 0.45,
        mullion=str(rng.choice(["none", "cross", "vertical", "tee", "grid"])),
        shutters=bool(kind in ("plaster", "stone") and rng.random() < 0.35),
        balcony=bool(kind in ("plaster", "concrete", "brick") and rng.random() < 0.3),
        shop_prob=float(rng.uniform(0.5, 0.95)),
    )


def _running_bond(h, w, ppm, tile_w_m, tile_h_m, unit_len_m, unit_h_m):
    """Brick/stone layout: per-pixel course ``row``, unit ``col`` and fractional position
    ``fx, fy`` within the unit (odd courses offset by half a unit), tiling the texture."""
    n_len = max(1, int(round(tile_w_m / unit_len_m)))
    n_course = max(2, 2 * int(round(tile_h_m / unit_h_m / 2)))
    length, course = tile_w_m / n_len, tile_h_m / n_course
    ys = (np.arange(h, dtype=np.float32)[:, None] + 0.5) / ppm
    xs = (np.arange(w, dtype=np.float32)[None, :] + 0.5) / ppm
    row = np.floor(ys / course).astype(np.int32)
    fy = ys / course - row
    xo = xs + (row % 2) * (length / 2)
    col = np.floor(xo / length).astype(np.int32)
    fx = xo / length - col
    return row, col, fx, fy, length, course


def _brick(rng, h, w, ppm, base, tile_w_m, tile_h_m) -> np.ndarray:
    row, col, fx, fy, length, course = _running_bond(h, w, ppm, tile_w_m, tile_h_m, 0.24, 0.075)
    jt = 0.012
    mortar_a = np.maximum(np.clip(1.0 - fy * course / jt, 0, 1), np.clip(1.0 - fx * length / jt, 0, 1))
    table = rng.normal(0, 0.015, (61, 67, 3)).astype(np.float32) + rng.normal(0, 0.08, (61, 67, 1)).astype(np.float32)
    dark = (rng.random((61, 67)) < 0.06).astype(np.float32)[..., None] * -0.18
    table += dark
    img = np.asarray(base, np.float32) * (1.0 + table[row % 61, col % 67])
    img = modulate(img, grain(rng, h, w), 0.06)
    mortar = jitter(rng, (0.72, 0.7, 0.66), 0.04)
    return blend(img, mortar, mortar_a * 0.85)


def _stone(rng, h, w, ppm, base, tile_w_m, tile_h_m) -> np.ndarray:
    row, col, fx, fy, length, course = _running_bond(h, w, ppm, tile_w_m, tile_h_m, 0.6, 0.35)
    joint = np.maximum(np.clip(1 - fy * course / 0.01, 0, 1), np.clip(1 - fx * length / 0.01, 0, 1))
    table = rng.normal(0, 0.012, (31, 37, 3)).astype(np.float32) + rng.normal(0, 0.06, (31, 37, 1)).astype(np.float32)
    img = np.asarray(base, np.float32) * (1.0 + table[row % 31, col % 37])
    img = modulate(img, noise(rng, h, w, 4 * ppm / 48, 1.6), 0.05)
    img = modulate(img, grain(rng, h, w), 0.05)
    return blend(img, np.asarray(base) * 0.55, joint * 0.8)


def wall_base(rng: np.random.Generator, style: FacadeStyle, h: int, w: int, ppm: float,
              tile_w_m: float, tile_h_m: float, *, panels: bool = True) -> np.ndarray:
    """The bare wall material of a style (no openings), periodic across the tile."""
    base = style.wall
    if style.kind == "brick":
        img = _brick(rng, h, w, ppm, base, tile_w_m, tile_h_m)
    elif style.kind == "stone":
        img = _stone(rng, h, w, ppm, base, tile_w_m, tile_h_m)
    elif style.kind == "siding":
        img = solid(h, w, base)
        board = max(3, int(round(0.2 * ppm)))
        rows = np.arange(h)[:, None] % board
        img *= (1.0 - 0.18 * (rows == 0) - 0.08 * (rows == 1) + 0.04 * (rows > board // 2))[..., None]
        img = modulate(img, noise(rng, h, w, 0.5 * ppm, 1.2), 0.04)
        img = modulate(img, grain(rng, h, w), 0.03)
    else:
        img = solid(h, w, base)
        img = modulate(img, noise(rng, h, w, 0.8 * ppm, 1.3), 0.06 if style.kind != "glass" else 0.03)
        img = modulate(img, noise(rng, h, w, 0.06 * ppm, 1.5), 0.04)
        img = modulate(img, grain(rng, h, w), 0.035)
        if style.kind == "concrete" and panels:
            # panel joints every half bay / half floor, per-panel tint, rain streaks
            pw_px, ph_px = w / 4.0, h / 4.0
            ys = np.arange(h)[:, None]
            xs = np.arange(w)[None, :]
            pr = (ys // ph_px).astype(int)
            pc = (xs // pw_px).astype(int)
            tint = rng.normal(0, 0.035, (4, 4)).astype(np.float32)
            img *= (1.0 + tint[pr % 4, pc % 4])[..., None]
            joint = ((ys % ph_px) < 1.5) | ((xs % pw_px) < 1.5)
            img = blend(img, base * 0.55, joint.astype(np.float32) * 0.8)
    # stains: vertical streaks (run-off), darker at random columns
    streak = np.clip(noise(rng, h, w, (0.9 * ppm, 0.08 * ppm), 1.0) - 0.5, 0, None)
    amt = {"concrete": 0.35, "plaster": 0.22, "stone": 0.2, "brick": 0.1}.get(style.kind, 0.08)
    img = modulate(img, -streak, amt)
    return img


def cornice(rng: np.random.Generator, style: FacadeStyle, ppm: float = FACADE_PPM) -> np.ndarray:
    """Top band of a building (parapet/cornice), 0.8 m tall, one tile wide."""
    w, h = px(style.tile_w, ppm), px(0.8, ppm)
    img = wall_base(rng, style if style.kind != "glass" else random_style(rng, "concrete"), h, w, ppm,
                    style.tile_w, 0.8, panels=False)
    c = np.clip(style.trim * 0.7 + style.wall * 0.3, 0, 1)
    img[h - int(0.25 * ppm):h - int(0.15 * ppm)] = c * 0.6       # shadow under the moulding
    img[h - int(0.4 * ppm):h - int(0.25 * ppm)] = c * 1.05
    img[:int(0.12 * ppm)] = c * 0.9
    if rng.random() < 0.5:  # dentils
        d = max(2, int(0.1 * ppm))
        for x in range(0, w, 2 * d):
            img[h - int(0.15 * ppm):h - int(0.05 * ppm), x:x + d] = c * 0.8
    return img


def roof(rng: np.random.Generator, size_px: int = 256, snow: bool = False) -> np.ndarray:
    """A flat roof seen from above: bitumen/gravel with seams and vents, or snow."""
    if snow:
        return snow_tex(rng, size_px, size_px)
    g = rng.uniform(0.25, 0.45)
    img = solid(size_px, size_px, (g, g * 0.98, g * 0.95))
    img = modulate(img, noise(rng, size_px, size_px, 20, 1.2), 0.12)
    img = modulate(img, grain(rng, size_px, size_px), 0.12)
    for k in range(1, 4):
        img[int(k * size_px / 4)] *= 0.7
    for _ in range(int(rng.integers(1, 4))):
        x, y, s = int(rng.integers(10, size_px - 30)), int(rng.integers(10, size_px - 30)), int(rng.integers(8, 20))
        cv2.rectangle(img, (x, y), (x + s, y + s), cv_colour((0.6, 0.6, 0.62)), -1)
    return img
