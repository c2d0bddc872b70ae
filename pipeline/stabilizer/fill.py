"""Full-frame output: the borders a correction uncovers, filled from neighbouring frames.

A stabilizing correction moves frame ``i`` inside the output, so a ring of the output is not
covered by it. Instead of cropping that ring away, each output pixel is composited front to
back from a list of sources, each a frame warped into output ``i``: the current frame first,
then its neighbours in time (``i-1, i+1, i-2, i+2, ...``, motion-compensated by the chained
pair motions, never across a shot cut), in the spirit of Matsushita et al. 2006,
"Full-frame video stabilization with motion inpainting". A source's weight falls from 1 to
0 over ``feather`` pixels towards its own edges (the seam is a linear cross-fade, not a hard
cut), and each source only gets the weight the earlier ones left. Whatever no source covers
(the first frames of a shot) is filled by push-pull interpolation (a weighted image
pyramid, then upsampled back into the holes): smooth and never black.

Only the strips along the output's edges where the current frame's weight is below 1 are
composited; the interior is the plain warp of :func:`pipeline.stabilizer.warp.warp_planes`.

Planes are the video I/O's (:class:`pipeline.core.video_io.PlaneLayout`): I420
``(H * 3/2, W)`` or 4:4:4 ``(3, H, W)``, 8 or 16 bit; matrices are luma-pixel 2x3 maps
(source pixel -> output pixel).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import cv2
import numpy as np

from pipeline.stabilizer import warp

#: Time offsets of the neighbours tried, nearest first, each on both sides (past first):
#: near ones cover fast shake, far ones the slow departures of the smooth path.
NEIGHBOUR_OFFSETS = (1, 2, 3, 4, 6, 8, 12, 16, 24)
#: Mean luma difference (8-bit grey levels) in the seam band above which a neighbour is
#: not used: its content is not where the global motion puts it.
REJECT_GREY = 10.0
#: Seam width as a fraction of the shorter side (7 px at 360p, 22 px at 1080p).
FEATHER_FRACTION = 0.02
#: Weight left below which a pixel counts as covered.
_COVERED = 1e-3
#: Total weight from which a pixel's sources are trusted alone (a frame's own edge pixel has
#: 0.5 / feather); below it push-pull interpolation takes over, smoothly.
_TRUSTED = 0.05
#: A neighbour is used when it covers at least this fraction of the still open pixels of
#: a box, and this fraction of the frame (each costs a warp of the box; 46 px at 640x360).
#: Measured on the fill benchmark (clean): 40.3 dB with no area bound, 40.1 with this one
#: (a fifth less fill CPU on real clip 05), 39.1 with 0.001.
_MIN_GAIN = 0.01
_MIN_GAIN_AREA = 0.0002
FILL_MODES = ("none", "neighbours")


@dataclass
class Source:
    """A frame's planes and its 2x3 luma map into the output being filled."""

    planes: np.ndarray
    matrix: np.ndarray


@dataclass
class FillStats:
    """What one output frame is made of, as fractions of its pixels."""

    filled: float       # not from the current frame (neighbours + interpolated)
    interpolated: float  # from no frame at all (push-pull)
    sources: int         # frames that contributed (the current one included)
    mask: np.ndarray | None = None  # a small uint8 picture of the filled weight (255: filled)


#: Width of :attr:`FillStats.mask` (for recordings and previews).
MASK_WIDTH = 160


def small_mask(filled: np.ndarray, width: int = MASK_WIDTH) -> np.ndarray:
    """The (H, W) filled weight as a uint8 picture at most ``width`` wide."""
    h, w = filled.shape
    if w > width:
        filled = cv2.resize(filled, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)
    return np.clip(np.rint(filled * 255), 0, 255).astype(np.uint8)


def default_feather(width: int, height: int) -> float:
    return max(2.0, FEATHER_FRACTION * min(width, height))


def _plane_views(arr: np.ndarray) -> list[tuple[np.ndarray, int]]:
    """(2-D view, subsampling) of each plane: I420 -> Y, U, V (chroma at 2); 4:4:4 -> 3 at 1."""
    if arr.ndim == 3 and arr.shape[0] == 3:
        return [(arr[k], 1) for k in range(3)]
    if arr.ndim != 2 or (arr.shape[0] * 2) % 3:
        raise ValueError(f"expected I420 (H * 3/2, W) or 4:4:4 (3, H, W) planes, got shape {arr.shape}")
    rows, w = arr.shape
    h = rows * 2 // 3
    flat = arr.reshape(-1)
    hc, wc = h // 2, w // 2
    y = flat[:h * w].reshape(h, w)
    u = flat[h * w:h * w + hc * wc].reshape(hc, wc)
    v = flat[h * w + hc * wc:h * w + 2 * hc * wc].reshape(hc, wc)
    return [(y, 1), (u, 2), (v, 2)]


def _frame_size(arr: np.ndarray) -> tuple[int, int]:
    y = _plane_views(arr)[0][0]
    return y.shape[1], y.shape[0]


def edge_weight(matrix: np.ndarray, width: int, height: int, box: tuple[int, int, int, int],
                feather: float) -> np.ndarray:
    """Weight in [0, 1] of a source at each output pixel of ``box`` = (x0, y0, x1, y1).

    The output pixel is mapped back into the source (the inverse of ``matrix``); its
    distance inside the source's pixel rectangle, over ``feather``, clipped. Exact for an
    affine map (the distance to each edge is affine in the output coordinates).
    """
    return _weight_map(_inverse(matrix), box, width, height, feather, step=1)


def border_strips(matrix: np.ndarray, width: int, height: int, feather: float) -> list[tuple[int, int, int, int]]:
    """Boxes (x0, y0, x1, y1) covering every output pixel where the current frame's weight is
    below 1: the output minus the largest axis-aligned rectangle inside its warped, shrunk
    frame; top and bottom span the width, left and right the rows between. Even-aligned (so
    that 4:2:0 chroma boxes are whole)."""
    inset = feather + 1.0
    corners = np.array([[inset, inset], [width - 1 - inset, inset], [width - 1 - inset, height - 1 - inset],
                        [inset, height - 1 - inset]])
    m = np.asarray(matrix, dtype=np.float64).reshape(2, 3)
    q = corners @ m[:, :2].T + m[:, 2]
    left = max(q[0, 0], q[3, 0])
    right = min(q[1, 0], q[2, 0])
    top = max(q[0, 1], q[1, 1])
    bottom = min(q[2, 1], q[3, 1])

    def down(v: float, hi: int) -> int:
        return int(np.clip(np.floor(v / 2) * 2, 0, hi))

    def up(v: float, hi: int) -> int:
        return int(np.clip(np.ceil(v / 2) * 2, 0, hi))

    x0, x1 = up(left, width), down(right + 1, width)
    y0, y1 = up(top, height), down(bottom + 1, height)
    if x0 >= x1 or y0 >= y1:  # nothing inside is certain: composite everything
        return [(0, 0, width, height)]
    boxes = [(0, 0, width, y0), (0, y1, width, height), (0, y0, x0, y1), (x1, y0, width, y1)]
    return [b for b in boxes if b[2] > b[0] and b[3] > b[1]]


def push_pull(values: np.ndarray, weight: np.ndarray, *, min_size: int = 4) -> np.ndarray:
    """Fill where ``weight`` < 1 from a weighted pyramid of ``values`` (both (h, w) float32).

    Each level halves the size (weighted means); the coarsest is filled with the weighted
    mean; each level then keeps its own values where it has weight and takes the upsampled
    coarser level elsewhere. Smooth, and defined everywhere that any weight exists.
    """
    h, w = values.shape
    if min(h, w) <= min_size:
        total = float(weight.sum())
        mean = float((values * weight).sum() / total) if total > 0 else float(values.mean()) if values.size else 0.0
        return values * weight + np.float32(mean) * (1 - weight)
    size = (max(1, (w + 1) // 2), max(1, (h + 1) // 2))
    small_w = cv2.resize(weight, size, interpolation=cv2.INTER_AREA)
    small_v = cv2.resize(values * weight, size, interpolation=cv2.INTER_AREA)
    with np.errstate(divide="ignore", invalid="ignore"):
        small = np.where(small_w > 0, small_v / np.maximum(small_w, 1e-12), 0).astype(np.float32)
    coarse = push_pull(small, np.minimum(small_w * 4, 1.0).astype(np.float32), min_size=min_size)
    upsampled = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_LINEAR)
    return values * weight + upsampled * (1 - weight)


def fill_frame(planes: np.ndarray, matrix: np.ndarray, sources: list[Source] = (), *,
               feather: float | None = None) -> tuple[np.ndarray, np.ndarray, FillStats]:
    """Warp ``planes`` by ``matrix`` into a full output frame, its uncovered border filled.

    Parameters
    ----------
    planes : the current frame, I420 (H * 3/2, W) or 4:4:4 (3, H, W), uint8 or uint16.
    matrix : (2, 3) luma map of the current frame into the output (its correction, no crop).
    sources : neighbours in the order they are preferred, each with its map into this output.
    feather : seam width in pixels (default :func:`default_feather`).

    Returns
    -------
    out : planes of the output, same shape and dtype as ``planes``.
    filled : (H, W) float32 weight of content not from the current frame (0 inside, 1 where
        only neighbours or interpolation show).
    stats : :class:`FillStats`.
    """
    arr = np.asarray(planes)
    width, height = _frame_size(arr)
    feather = default_feather(width, height) if feather is None else float(feather)
    out = warp.warp_planes(arr, matrix)
    filled = np.zeros((height, width), dtype=np.float32)
    chain = [Source(arr, matrix), *sources]
    inverses = [_inverse(src.matrix) for src in chain]
    step = _weight_step(feather)
    used: set[int] = set()
    interpolated = 0.0
    for box in border_strips(matrix, width, height, feather):
        box_used, box_interpolated = _fill_box(out, chain, inverses, box, width, height, feather, step, filled)
        used |= box_used
        interpolated += box_interpolated
    stats = FillStats(filled=float(filled.mean()), interpolated=interpolated / (width * height),
                      sources=max(len(used), 1))
    return out, filled, stats


def _weight_step(feather: float) -> int:
    """Grid step (px) of the weight maps: they are piecewise linear over ``feather`` px, so a
    grid of a quarter of it, upsampled bilinearly, is exact but at the two kinks."""
    return int(np.clip(feather // 4, 1, 8))


def _fill_box(out: np.ndarray, chain: list[Source], inverses: list[np.ndarray], box: tuple[int, int, int, int],
              width: int, height: int, feather: float, step: int, filled: np.ndarray) -> tuple[set[int], float]:
    """Composite one border box of ``out`` in place from ``chain`` (the current frame first;
    ``inverses``: their output -> source maps)."""
    x0, y0, x1, y1 = box
    bw, bh = x1 - x0, y1 - y0
    views = _plane_views(out)
    remaining = np.ones((bh, bw), dtype=np.float32)
    acc = [np.zeros((bh // sub, bw // sub), dtype=np.float32) for _, sub in views]
    used: set[int] = set()
    for k in _picks(inverses, remaining, box, width, height, feather, step):
        open_box = _open_box(remaining)
        if open_box is None:
            break
        ox0, oy0, ox1, oy1 = open_box
        part = (x0 + ox0, y0 + oy0, x0 + ox1, y0 + oy1)
        left = remaining[oy0:oy1, ox0:ox1]
        own = _weight_map(inverses[k], part, width, height, feather, step)
        w = own * left
        if k == 0:
            filled[y0:y1, x0:x1] = 1.0
            filled[part[1]:part[3], part[0]:part[2]] = 1.0 - w
            current = np.ones((bh, bw), dtype=np.float32)
            current[oy0:oy1, ox0:ox1] = own
        if not w.any():
            continue
        planes_k = _plane_views(np.asarray(chain[k].planes))
        warps = []
        for (view, sub), src_view in zip(views, planes_k):
            ph, pw = (oy1 - oy0) // sub, (ox1 - ox0) // sub
            if k == 0:  # the current frame is warped already: the output holds it
                warped = view[part[1] // sub:part[1] // sub + ph, part[0] // sub:part[0] // sub + pw]
            else:
                m = _plane_matrix(chain[k].matrix, part[0], part[1], sub)
                warped = cv2.warpAffine(np.ascontiguousarray(src_view[0]), m, (pw, ph), flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_REPLICATE)
            warps.append(warped)
            if k and len(warps) == 1:  # the luma plane decides
                luma = views[0][0][part[1]:part[3], part[0]:part[2]]
                if _disagrees(warped, luma, own, current[oy0:oy1, ox0:ox1], out.dtype):
                    warps = None  # parallax or a moving object the global motion does not explain
                    break
        if warps is None:
            continue
        used.add(k)
        w_chroma = None
        for a, (view, sub), warped in zip(acc, views, warps):
            ph, pw = warped.shape
            warped = warped.astype(np.float32)
            if sub == 1:
                weight = w
            else:
                if w_chroma is None:
                    w_chroma = cv2.resize(w, (pw, ph), interpolation=cv2.INTER_AREA)
                weight = w_chroma
            a_part = a[oy0 // sub:oy0 // sub + ph, ox0 // sub:ox0 // sub + pw]
            cv2.accumulateProduct(warped, weight, a_part)
        left -= w
    cover = 1.0 - remaining
    holes = _open_box(_TRUSTED - cover + _COVERED)  # where cover < _TRUSTED: interpolated
    interpolated = 0.0
    if holes is not None:
        interpolated = float(np.clip(1.0 - cover / _TRUSTED, 0.0, 1.0).sum())
    depth = {np.dtype(np.uint8): cv2.CV_8U, np.dtype(np.uint16): cv2.CV_16U}.get(out.dtype, cv2.CV_32F)
    for a, (view, sub) in zip(acc, views):
        c = cover if sub == 1 else cv2.resize(cover, (a.shape[1], a.shape[0]), interpolation=cv2.INTER_AREA)
        c = np.maximum(c, 1e-6)
        target = view[y0 // sub:y1 // sub, x0 // sub:x1 // sub]
        if holes is None:  # rounded and saturated to the plane's type in one step
            target[...] = cv2.divide(a, c, dtype=depth)
            continue
        values = a / c
        hx0, hy0, hx1, hy1 = (v // sub for v in holes)
        pad = 16 // sub  # push-pull over the holes and a margin of known pixels around them
        ry0, ry1 = max(hy0 - pad, 0), min(hy1 + pad, values.shape[0])
        rx0, rx1 = max(hx0 - pad, 0), min(hx1 + pad, values.shape[1])
        trust = np.clip(c[ry0:ry1, rx0:rx1] / _TRUSTED, 0.0, 1.0).astype(np.float32)
        values[ry0:ry1, rx0:rx1] = push_pull(values[ry0:ry1, rx0:rx1], trust)
        target[...] = cv2.convertScaleAbs(values) if depth == cv2.CV_8U else \
            np.clip(np.rint(values), 0, np.iinfo(view.dtype).max if depth == cv2.CV_16U else np.inf).astype(view.dtype)
    return used, interpolated


def _picks(inverses: list[np.ndarray], remaining: np.ndarray, box: tuple[int, int, int, int], width: int,
           height: int, feather: float, step: int) -> Iterator[int]:
    """The sources to use, one at a time: the current frame, then, among the neighbours left,
    the nearest in time whose cover of the still open pixels (judged on a coarse grid) is at
    least half the best one's. A neighbour that barely moved against this frame covers
    nothing new and is never warped; fewer sources mean fewer seams."""
    yield 0
    x0, y0, x1, y1 = box
    grid = max(step, 4)
    gy, gx = np.mgrid[0:y1 - y0:grid, 0:x1 - x0:grid]
    px, py = (gx + x0).astype(np.float32), (gy + y0).astype(np.float32)
    left = list(range(1, len(inverses)))
    while left:
        rem = remaining[gy, gx]
        open_ = rem > _COVERED
        if not open_.any():
            return
        sx, sy, sr = px[open_], py[open_], rem[open_]
        inv = np.stack([inverses[k] for k in left])  # (K, 2, 3): every candidate at once
        qx = inv[:, 0, 0, None] * sx + inv[:, 0, 1, None] * sy + inv[:, 0, 2, None]
        qy = inv[:, 1, 0, None] * sx + inv[:, 1, 1, None] * sy + inv[:, 1, 2, None]
        gains = (_inside(qx, qy, width, height, feather) * sr).mean(axis=1).tolist()
        best = max(gains)
        if best < _MIN_GAIN or best * open_.sum() * grid * grid < _MIN_GAIN_AREA * width * height:
            return  # what is left is a few pixels: push-pull does them
        pick = next(k for k, g in zip(left, gains) if g >= 0.5 * best)
        left.remove(pick)
        yield pick


def _disagrees(warped: np.ndarray, luma: np.ndarray, own: np.ndarray, current: np.ndarray, dtype) -> bool:
    """Whether a neighbour, warped into the output, differs from the current frame where both
    show content (the current frame's seam band) by more than :data:`REJECT_GREY` on average:
    the global motion does not explain it there (parallax, a moving object), so its fill
    would be misplaced."""
    band = (current > 0.2) & (current < 0.99) & (own > 0.5)
    if band.sum() < 50:
        return False
    scale = 1.0 if np.dtype(dtype) == np.uint8 else 1023 / 255  # 16-bit planes carry 10-bit video
    diff = np.abs(warped[band].astype(np.float32) - luma[band].astype(np.float32))
    return float(diff.mean()) > REJECT_GREY * scale


def _open_box(remaining: np.ndarray) -> tuple[int, int, int, int] | None:
    """Even-aligned bounding box (x0, y0, x1, y1) of the pixels still open, or None."""
    open_ = remaining > _COVERED
    rows, cols = np.flatnonzero(open_.any(axis=1)), np.flatnonzero(open_.any(axis=0))
    if not len(rows):
        return None
    h, w = remaining.shape
    return (cols[0] // 2 * 2, rows[0] // 2 * 2, min(w, (cols[-1] + 2) // 2 * 2), min(h, (rows[-1] + 2) // 2 * 2))


def _weight_map(inv: np.ndarray, box: tuple[int, int, int, int], width: int, height: int, feather: float,
                step: int) -> np.ndarray:
    """A source's :func:`edge_weight` over ``box``, computed on a grid of ``step`` px and
    upsampled bilinearly (exactly aligned: grid node j sits on pixel j * step)."""
    x0, y0, x1, y1 = box
    bw, bh = x1 - x0, y1 - y0
    if step == 1:
        xs = np.arange(x0, x1, dtype=np.float32)
        ys = np.arange(y0, y1, dtype=np.float32)[:, None]
    else:
        xs = (x0 + step * np.arange(-(-bw // step) + 1)).astype(np.float32)
        ys = (y0 + step * np.arange(-(-bh // step) + 1)).astype(np.float32)[:, None]
    qx = inv[0, 0] * xs + inv[0, 1] * ys + inv[0, 2]
    qy = inv[1, 0] * xs + inv[1, 1] * ys + inv[1, 2]
    w = _inside(qx, qy, width, height, feather).astype(np.float32)
    if step == 1:
        return w
    up = np.array([[step, 0.0, 0.0], [0.0, step, 0.0]])
    return cv2.warpAffine(w, up, (bw, bh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _plane_matrix(matrix: np.ndarray, dx: float, dy: float, sub: int) -> np.ndarray:
    """A luma map on one plane (4:2:0 chroma: :func:`warp.chroma_matrix`), into a box whose
    top-left is (dx, dy) in luma pixels."""
    m = warp.chroma_matrix(matrix) if sub == 2 else np.asarray(matrix, dtype=np.float64).reshape(2, 3).copy()
    m[0, 2] -= dx / sub
    m[1, 2] -= dy / sub
    return m


def _inverse(matrix: np.ndarray) -> np.ndarray:
    m = np.vstack([np.asarray(matrix, dtype=np.float64).reshape(2, 3), [0.0, 0.0, 1.0]])
    return np.linalg.inv(m)[:2].astype(np.float32)


def _inside(qx: np.ndarray, qy: np.ndarray, width: int, height: int, feather: float) -> np.ndarray:
    """A source's weight at source positions (qx, qy): its distance inside, over ``feather``."""
    d = np.minimum(np.minimum(qx, (width - 1) - qx), np.minimum(qy, (height - 1) - qy)) + 0.5
    return np.clip(d / np.float32(feather), 0.0, 1.0)


def neighbour_order(offsets: tuple[int, ...] = NEIGHBOUR_OFFSETS) -> list[int]:
    """Signed offsets in the order sources are tried: -1, +1, -2, +2, ..."""
    return [s * k for k in offsets for s in (-1, 1)]


def chain_matrix(pair_matrices: dict[int, np.ndarray] | list[np.ndarray], i: int, j: int) -> np.ndarray:
    """The 3x3 map of frame ``j``'s pixels to frame ``i``'s, from pair maps ``k -> k + 1``
    (``pair_matrices[k]``, 3x3)."""
    m = np.eye(3)
    if j < i:
        for k in range(j, i):
            m = pair_matrices[k] @ m
    else:
        for k in range(i, j):
            m = m @ np.linalg.inv(pair_matrices[k])
    return m
