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

import cv2
import numpy as np

from pipeline.stabilizer import warp

#: Time offsets of the neighbours tried, nearest first, each on both sides (past first):
#: near ones cover fast shake, far ones the slow departures of the smooth path.
NEIGHBOUR_OFFSETS = (1, 2, 3, 4, 6, 8, 12, 16, 24)
#: Neighbours tried per output frame at most (nearest first).
MAX_SOURCES = 18
#: Seam width as a fraction of the shorter side (7 px at 360p, 22 px at 1080p).
FEATHER_FRACTION = 0.02
#: Weight left below which a pixel counts as covered.
_COVERED = 1e-3
#: Total weight from which a pixel's sources are trusted alone (a frame's own edge pixel has
#: 0.5 / feather); below it push-pull interpolation takes over, smoothly.
_TRUSTED = 0.05
#: Fraction of the still open pixels a neighbour must cover to be used (on a sample).
_MIN_GAIN = 0.01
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
    m = np.vstack([np.asarray(matrix, dtype=np.float64).reshape(2, 3), [0.0, 0.0, 1.0]])
    inv = np.linalg.inv(m)[:2]
    x0, y0, x1, y1 = box
    xs = np.arange(x0, x1, dtype=np.float32)
    ys = np.arange(y0, y1, dtype=np.float32)[:, None]
    qx = inv[0, 0] * xs + inv[0, 1] * ys + inv[0, 2]
    qy = inv[1, 0] * xs + inv[1, 1] * ys + inv[1, 2]
    # +0.5: a pixel centre on the edge pixel still has half a pixel of content
    d = np.minimum(np.minimum(qx, (width - 1) - qx), np.minimum(qy, (height - 1) - qy)) + 0.5
    return np.clip(d / np.float32(feather), 0.0, 1.0).astype(np.float32)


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
    sources : neighbours in the order they are tried, each with its map into this output.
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
    # the ring: pixels where the current frame's weight is below 1, as coordinates per plane
    rings: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {1: [], 2: []}
    for x0, y0, x1, y1 in border_strips(matrix, width, height, feather):
        w = edge_weight(matrix, width, height, (x0, y0, x1, y1), feather)
        filled[y0:y1, x0:x1] = 1 - w
        low = w < 1
        ys, xs = np.nonzero(low)
        rings[1].append((ys + y0, xs + x0))
        if arr.ndim == 2:  # I420: the chroma ring (boxes are even-aligned, I420 sizes even)
            low2 = low[0::2, 0::2] | low[1::2, 0::2] | low[0::2, 1::2] | low[1::2, 1::2]
            ys, xs = np.nonzero(low2)
            rings[2].append((ys + y0 // 2, xs + x0 // 2))
    ring_of = {sub: (np.concatenate([r[0] for r in parts]), np.concatenate([r[1] for r in parts]))
               for sub, parts in rings.items() if parts}
    if not ring_of or not len(ring_of[1][0]):
        return out, filled, FillStats(filled=0.0, interpolated=0.0, sources=1)
    chain = [Source(arr, matrix), *sources[:MAX_SOURCES]]
    inverses = [_inverse(src.matrix) for src in chain]
    used: set[int] = set()
    interpolated = 0.0
    limit = np.iinfo(arr.dtype).max if np.issubdtype(arr.dtype, np.integer) else None
    views = _plane_views(out)
    for p, (view, sub) in enumerate(views):
        ys, xs = ring_of[sub]
        # the pixels' positions in luma units (4:2:0 chroma sample c sits at 2 c + 0.5)
        lx = xs.astype(np.float32) * sub + (0.5 if sub == 2 else 0.0)
        ly = ys.astype(np.float32) * sub + (0.5 if sub == 2 else 0.0)
        remaining = np.ones(len(xs), dtype=np.float32)
        acc = np.zeros(len(xs), dtype=np.float32)
        open_ = np.arange(len(xs))
        for k, (src, inv) in enumerate(zip(chain, inverses)):
            if p and k not in used:
                continue  # the chroma planes take what the luma plane found
            if p == 0 and k and len(open_) > 64 and not _worth_it(inv, lx, ly, open_, width, height, feather):
                continue
            qx = inv[0, 0] * lx[open_] + inv[0, 1] * ly[open_] + inv[0, 2]
            qy = inv[1, 0] * lx[open_] + inv[1, 1] * ly[open_] + inv[1, 2]
            w = _inside(qx, qy, width, height, feather) * remaining[open_]
            hit = w > 0
            if not hit.any():
                continue
            used.add(k)
            idx = open_[hit]
            src_plane = _plane_views(np.asarray(src.planes))[p][0]
            if sub == 2:  # back to the chroma plane's own sample positions
                sx, sy = (qx[hit] - 0.5) / 2, (qy[hit] - 0.5) / 2
            else:
                sx, sy = qx[hit], qy[hit]
            acc[idx] += w[hit] * _sample(src_plane, sx, sy)
            remaining[idx] -= w[hit]
            open_ = open_[remaining[open_] > _COVERED]
            if not len(open_):
                break
        cover = 1.0 - remaining
        values = np.where(cover > 0, acc / np.maximum(cover, 1e-12), 0).astype(np.float32)
        trust = np.clip(cover / _TRUSTED, 0.0, 1.0)
        if p == 0:
            interpolated = float((1.0 - trust).sum()) / (width * height)
        if (trust < 1).any():
            values = _interpolate_holes(view, ys, xs, values, trust)
        if limit is not None:
            values = np.clip(np.rint(values), 0, limit)
        view[ys, xs] = values.astype(view.dtype)
    stats = FillStats(filled=float(filled.mean()), interpolated=interpolated, sources=max(len(used), 1))
    return out, filled, stats


def _worth_it(inv: np.ndarray, lx: np.ndarray, ly: np.ndarray, open_: np.ndarray, width: int, height: int,
              feather: float) -> bool:
    """Whether a source covers at least :data:`_MIN_GAIN` of the open pixels, judged on a
    sample of them (a neighbour that barely moved against this frame covers nothing new)."""
    sample = open_[::max(len(open_) // 256, 1)]
    qx = inv[0, 0] * lx[sample] + inv[0, 1] * ly[sample] + inv[0, 2]
    qy = inv[1, 0] * lx[sample] + inv[1, 1] * ly[sample] + inv[1, 2]
    return float(_inside(qx, qy, width, height, feather).mean()) >= _MIN_GAIN


def _inverse(matrix: np.ndarray) -> np.ndarray:
    m = np.vstack([np.asarray(matrix, dtype=np.float64).reshape(2, 3), [0.0, 0.0, 1.0]])
    return np.linalg.inv(m)[:2].astype(np.float32)


def _inside(qx: np.ndarray, qy: np.ndarray, width: int, height: int, feather: float) -> np.ndarray:
    """A source's weight at source positions (qx, qy): its distance inside, over ``feather``."""
    d = np.minimum(np.minimum(qx, (width - 1) - qx), np.minimum(qy, (height - 1) - qy)) + 0.5
    return np.clip(d / np.float32(feather), 0.0, 1.0)


#: Pixels per row of the remap grids (cv2.remap takes maps under 32767 wide).
_ROW = 1024


def _sample(plane: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a 2-D plane at float positions, as float32 (edges replicated)."""
    n = len(x)
    rows = -(-n // _ROW)
    mx = np.zeros(rows * _ROW, dtype=np.float32)
    my = np.zeros(rows * _ROW, dtype=np.float32)
    mx[:n], my[:n] = x, y
    got = cv2.remap(np.ascontiguousarray(plane), mx.reshape(rows, _ROW), my.reshape(rows, _ROW), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return got.reshape(-1)[:n].astype(np.float32)


def _interpolate_holes(view: np.ndarray, ys: np.ndarray, xs: np.ndarray, values: np.ndarray,
                       trust: np.ndarray) -> np.ndarray:
    """``values`` of the ring pixels (ys, xs), their holes (trust < 1) filled by push-pull
    over the holes' bounding box, with a margin of known pixels around it."""
    holes = trust < 1
    h, w = view.shape
    pad = 16
    y0, y1 = max(int(ys[holes].min()) - pad, 0), min(int(ys[holes].max()) + pad + 1, h)
    x0, x1 = max(int(xs[holes].min()) - pad, 0), min(int(xs[holes].max()) + pad + 1, w)
    region = view[y0:y1, x0:x1].astype(np.float32)
    weight = np.ones(region.shape, dtype=np.float32)
    inside = (ys >= y0) & (ys < y1) & (xs >= x0) & (xs < x1)
    ry, rx = ys[inside] - y0, xs[inside] - x0
    region[ry, rx], weight[ry, rx] = values[inside], trust[inside]
    region = push_pull(region, weight)
    values = values.copy()
    values[inside] = region[ry, rx]
    return values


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
