"""Texture atlases: many named tiles packed into one image, with UV rectangles.

:func:`pack_atlas` returns UV rectangles ``(u0, v0, u1, v1)`` in the OpenGL/glTF convention
trimesh and pyrender use: ``u`` right, ``v`` **up** (``v = 0`` is the image's bottom row).
Tiles get replicated gutters (:data:`GUTTER`) so mipmapping does not bleed neighbours into
each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

GUTTER = 4          # replicated border around every atlas tile, texels


Rect = tuple[float, float, float, float]


@dataclass
class Atlas:
    """One image holding many tiles; ``rects[name]`` is its UV rectangle (u0, v0, u1, v1)."""

    image: np.ndarray
    rects: dict[str, Rect]
    pixel_boxes: dict[str, tuple[int, int, int, int]] = field(default_factory=dict)  # x0, y0, x1, y1 (rows down)

    def rect(self, name: str) -> Rect:
        return self.rects[name]


def pack_atlas(tiles: dict[str, np.ndarray], width: int = 2048, gutter: int = GUTTER,
               fill=(128, 128, 128)) -> Atlas:
    """Shelf-pack ``tiles`` (name -> (h, w, 3) uint8) into one image of the given width.

    Tiles are placed tallest first; the height is the used height rounded up to a multiple
    of 64. Each tile is surrounded by ``gutter`` texels of its own replicated border, and its
    UV rectangle covers the tile's texel *centres* inset by half a texel, so bilinear
    filtering never samples a neighbour. Deterministic for a given dict order.
    """
    names = list(tiles)
    order = sorted(names, key=lambda n: (-tiles[n].shape[0], names.index(n)))
    placements: dict[str, tuple[int, int]] = {}
    x = y = shelf_h = 0
    for n in order:
        th, tw = tiles[n].shape[:2]
        ph, pw = th + 2 * gutter, tw + 2 * gutter
        if pw > width:
            raise ValueError(f"tile {n!r} ({tw} px) is wider than the atlas ({width} px)")
        if x + pw > width:
            x, y, shelf_h = 0, y + shelf_h, 0
        placements[n] = (x, y)
        x += pw
        shelf_h = max(shelf_h, ph)
    height = max(64, int(np.ceil((y + shelf_h) / 64.0)) * 64)
    img = np.empty((height, width, 3), np.uint8)
    img[:] = np.asarray(fill, np.uint8)
    rects: dict[str, Rect] = {}
    boxes: dict[str, tuple[int, int, int, int]] = {}
    for n in names:
        px, py = placements[n]
        t = tiles[n]
        th, tw = t.shape[:2]
        padded = cv2.copyMakeBorder(t, gutter, gutter, gutter, gutter, cv2.BORDER_REPLICATE)
        img[py:py + th + 2 * gutter, px:px + tw + 2 * gutter] = padded
        x0, y0 = px + gutter, py + gutter
        boxes[n] = (x0, y0, x0 + tw, y0 + th)
        u0 = (x0 + 0.5) / width
        u1 = (x0 + tw - 0.5) / width
        v1 = 1.0 - (y0 + 0.5) / height          # top row of the tile
        v0 = 1.0 - (y0 + th - 0.5) / height     # bottom row
        rects[n] = (u0, v0, u1, v1)
    return Atlas(img, rects, boxes)


def sub_rect(rect: Rect, fu0: float, fv0: float, fu1: float, fv1: float) -> Rect:
    """A fraction of a UV rectangle (fractions measured from its bottom-left)."""
    u0, v0, u1, v1 = rect
    return (u0 + (u1 - u0) * fu0, v0 + (v1 - v0) * fv0, u0 + (u1 - u0) * fu1, v0 + (v1 - v0) * fv1)
