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
from functools import lru_cache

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
    m = np.vstack([np.asarray(matrix, dtype=np.float64).reshape(2, 3), [0.0, 0.0, 1.0]])
    inv = np.linalg.inv(m)
    x0, y0, x1, y1 = box
    xs = np.arange(x0, x1, dtype=np.float64)
    ys = np.arange(y0, y1, dtype=np.float64)[:, None]
    qx = inv[0, 0] * xs + inv[0, 1] * ys + inv[0, 2]
    qy = inv[1, 0] * xs + inv[1, 1] * ys + inv[1, 2]
    return _inside(qx, qy, width, height, feather).astype(np.float32)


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
    boxes = border_strips(matrix, width, height, feather)
    if not boxes:  # the frame reaches past every output edge by more than a seam: nothing to fill
        return out, filled, FillStats(filled=0.0, interpolated=0.0, sources=1)
    frame = _Frame(out, [Source(arr, matrix), *sources], width, height, feather, filled)
    used: set[int] = set()
    interpolated = filled_sum = 0.0
    for box in boxes:  # disjoint, so each is composited in place independently
        box_used, box_filled, box_interpolated = _composite(frame, box, _select(frame, box))
        used |= box_used
        filled_sum += box_filled
        interpolated += box_interpolated
    stats = FillStats(filled=filled_sum / (width * height), interpolated=interpolated / (width * height),
                      sources=max(len(used), 1))
    return out, filled, stats


class _Frame:
    """What the border boxes of one output frame share: the output (written in place), the
    chain of sources (the current frame first), their inverse maps, and per-source plane maps
    and views, made only for the sources a box uses."""

    def __init__(self, out: np.ndarray, chain: list[Source], width: int, height: int, feather: float,
                 filled: np.ndarray):
        self.out, self.chain, self.filled = out, chain, filled
        self.width, self.height, self.feather = width, height, feather
        self.views = _plane_views(out)
        self.chroma_sub = max(sub for _, sub in self.views)  # 2 for I420, 1 for 4:4:4
        mats = np.zeros((len(chain), 3, 3))
        mats[:, :2] = [np.asarray(src.matrix, dtype=np.float64).reshape(2, 3) for src in chain]
        mats[:, 2, 2] = 1.0
        self.maps = mats[:, :2]                                    # (K, 2, 3) source -> output, luma
        self.inverses = np.linalg.inv(mats)[:, :2].astype(np.float32)  # (K, 2, 3) output -> source
        self.grid = _decision_grid(feather)
        self.weight = _source_weight(width, height, feather)
        self.scale = 1.0 if out.dtype == np.uint8 else 1023 / 255  # 16-bit planes carry 10-bit video
        self._planes: dict[int, list[np.ndarray]] = {}

    def planes(self, k: int) -> list[np.ndarray]:
        """The 2-D planes of ``chain[k]`` (luma first)."""
        if k not in self._planes:
            self._planes[k] = [np.ascontiguousarray(v) for v, _ in _plane_views(np.asarray(self.chain[k].planes))]
        return self._planes[k]

    def plane_map(self, k: int, sub: int, dx: int, dy: int) -> np.ndarray:
        """``chain[k]``'s (2, 3) map on a plane subsampled by ``sub``, into a box whose top-left
        is (dx, dy) in luma pixels. 4:2:0 chroma sample ``c`` sits at luma ``2 c + 0.5``
        (:func:`warp.chroma_matrix`), so its map is ``A c + (A (0.5, 0.5) + t - 0.5) / 2``."""
        m = self.maps[k].copy()
        if sub == 2:
            m[:, 2] = (m[:, 0] * 0.5 + m[:, 1] * 0.5 + m[:, 2] - 0.5) / 2
        m[0, 2] -= dx / sub
        m[1, 2] -= dy / sub
        return m

    def own_weight(self, k: int, x0: int, y0: int, w: int, h: int) -> np.ndarray:
        """(h, w) float32 :func:`edge_weight` of ``chain[k]`` over the box at (x0, y0): the
        cached weight image of a source warped like its pixels (bilinear: exact for this
        piecewise linear function but within a pixel of its kinks)."""
        return cv2.warpAffine(self.weight, self.plane_map(k, 1, x0, y0), (w, h), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)


def _decision_grid(feather: float) -> int:
    """Node spacing (px) of the coarse grid on which sources are chosen and checked: about a
    quarter of the seam width, at least 4 px (4 at 360p, 5 at 1080p)."""
    return int(np.clip(feather // 4, 4, 8))


@lru_cache(maxsize=4)
def _source_weight(width: int, height: int, feather: float) -> np.ndarray:
    """(H, W) float32 weight of a source at each of its own pixels (its distance inside, over
    ``feather``, clipped), computed once per geometry and warped for every use. Read-only."""
    xs = np.arange(width, dtype=np.float32)
    ys = np.arange(height, dtype=np.float32)[:, None]
    weight = _inside(xs + 0 * ys, ys + 0 * xs, width, height, feather).astype(np.float32)
    weight.setflags(write=False)
    return weight


def _select(frame: _Frame, box: tuple[int, int, int, int]) -> list[tuple[int, tuple[int, int, int, int]]]:
    """The neighbours that fill ``box``, in compositing order, each with the part of the box
    (x0, y0, x1, y1, box-relative, even) where it gets weight.

    Judged on a coarse grid of nodes, every candidate at once: after the current frame, the
    nearest in time among those left whose cover of the still open nodes is at least half the
    best one's (a neighbour that barely moved against this frame covers nothing new and is
    never warped; fewer sources mean fewer seams), unless it disagrees with the current frame
    in its seam band (:func:`_disagrees`). Stops when what is left is a few pixels: push-pull
    does them.
    """
    x0, y0, x1, y1 = box
    g, width, height = frame.grid, frame.width, frame.height
    xs = np.arange(x0, x1, g, dtype=np.float32)
    ys = np.arange(y0, y1, g, dtype=np.float32)[:, None]
    inv = frame.inverses[:, :, :, None, None]
    qx = inv[:, 0, 0] * xs + inv[:, 0, 1] * ys + inv[:, 0, 2]  # (K, gh, gw) source positions of the nodes
    qy = inv[:, 1, 0] * xs + inv[:, 1, 1] * ys + inv[:, 1, 2]
    own = _inside(qx, qy, width, height, frame.feather)
    flat = own.reshape(len(own), -1)
    rem = 1.0 - own[0]
    seam = (own[0] > 0.2) & (own[0] < 0.99)  # where the current frame shows content, fading out
    luma = frame.views[0][0][y0:y1:g, x0:x1:g]
    least = _MIN_GAIN_AREA * width * height / (g * g)
    left = list(range(1, len(own)))
    picks = []
    while left:
        open_ = rem > _COVERED
        n_open = np.count_nonzero(open_)
        if not n_open:
            break
        gains = (flat @ np.where(open_, rem, 0).reshape(-1))[left] / n_open
        best = float(gains.max())
        if best < _MIN_GAIN or best * n_open < least:
            break
        k = left.pop(int(np.argmax(gains >= 0.5 * best)))
        hit = (own[k] > 0) & open_
        if not hit.any():
            continue
        band = seam & (own[k] > 0.5)
        rows, cols = np.flatnonzero(open_.any(axis=1)), np.flatnonzero(open_.any(axis=0))
        band[:rows[0]], band[rows[-1] + 1:], band[:, :cols[0]], band[:, cols[-1] + 1:] = False, False, False, False
        if _disagrees(frame, k, qx[k][band], qy[k][band], luma[band]):
            continue  # parallax or a moving object the global motion does not explain
        picks.append((k, _node_box(hit, g, x1 - x0, y1 - y0)))
        rem -= own[k] * rem
    return picks


def _node_box(hit: np.ndarray, g: int, w: int, h: int) -> tuple[int, int, int, int]:
    """Even-aligned box (x0, y0, x1, y1) of the pixels around the nodes ``hit`` ((gh, gw) bool,
    node j at pixel j * g): one node spacing beyond the outermost, so that it holds every pixel
    between a hit node and a missed one."""
    rows, cols = np.flatnonzero(hit.any(axis=1)), np.flatnonzero(hit.any(axis=0))
    bx0, by0 = max(0, (cols[0] - 1) * g) // 2 * 2, max(0, (rows[0] - 1) * g) // 2 * 2
    bx1 = min(w, -(-((cols[-1] + 1) * g + 1) // 2) * 2)
    by1 = min(h, -(-((rows[-1] + 1) * g + 1) // 2) * 2)
    return bx0, by0, bx1, by1


def _disagrees(frame: _Frame, k: int, qx: np.ndarray, qy: np.ndarray, luma: np.ndarray) -> bool:
    """Whether neighbour ``k`` differs from the current frame where both show content (the
    current frame's seam band; nodes at source positions ``qx, qy`` with output luma ``luma``)
    by more than :data:`REJECT_GREY` on average: the global motion does not explain it there,
    so its fill would be misplaced. Sampled bilinearly at the nodes, as its warp would be."""
    if len(luma) * frame.grid ** 2 < 50:
        return False
    sampled = cv2.remap(frame.planes(k)[0], qx.reshape(1, -1), qy.reshape(1, -1), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
    diff = np.abs(sampled.reshape(-1).astype(np.float32) - luma.astype(np.float32))
    return float(diff.mean()) > REJECT_GREY * frame.scale


def _composite(frame: _Frame, box: tuple[int, int, int, int],
               picks: list[tuple[int, tuple[int, int, int, int]]]) -> tuple[set[int], float, float]:
    """Composite one border box of the output in place: the current frame (already there)
    weighted by its own weight, then each pick over its part, each getting the weight the
    earlier ones left, as a running normalised blend (``cv2.blendLinear``: the output stays
    in its own type, no float planes for 8-bit video); push-pull where the total is low.

    Returns
    -------
    used : chain indices that contributed.
    filled : sum of the box's filled weight.
    interpolated : sum of the box's interpolated weight.
    """
    x0, y0, x1, y1 = box
    cover = frame.own_weight(0, x0, y0, x1 - x0, y1 - y0)  # (bh, bw) total weight so far
    part = frame.filled[y0:y1, x0:x1]
    np.subtract(1.0, cover, out=part)
    used = {0} if cover.any() else set()
    targets = [view[y0 // sub:y1 // sub, x0 // sub:x1 // sub] for view, sub in frame.views]
    eight_bit = frame.out.dtype == np.uint8
    work = targets if eight_bit else [t.astype(np.float32) for t in targets]
    subs = [sub for _, sub in frame.views]
    cover_c = _halve(cover) if frame.chroma_sub == 2 else cover
    for k, (bx0, by0, bx1, by1) in picks:
        w = frame.own_weight(k, x0 + bx0, y0 + by0, bx1 - bx0, by1 - by0)
        c = cover[by0:by1, bx0:bx1]
        w *= 1.0 - c
        wc, cc = (_halve(w), cover_c[by0 // 2:by1 // 2, bx0 // 2:bx1 // 2]) if frame.chroma_sub == 2 else (w, c)
        for src, sub, tgt in zip(frame.planes(k), subs, work):
            region = tgt[by0 // sub:by1 // sub, bx0 // sub:bx1 // sub]
            m = frame.plane_map(k, sub, x0 + bx0, y0 + by0)
            warped = cv2.warpAffine(src, m, (region.shape[1], region.shape[0]), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_REPLICATE)
            cv2.blendLinear(region, warped, c if sub == 1 else cc, w if sub == 1 else wc, dst=region)
        c += w
        if frame.chroma_sub == 2:
            cc += wc
        used.add(k)
    interpolated = _interpolate(cover, cover_c, work, subs)
    if not eight_bit:
        top = np.iinfo(frame.out.dtype).max if frame.out.dtype.kind == "u" else np.inf
        for tgt, w_ in zip(targets, work):
            tgt[...] = np.clip(np.rint(w_), 0, top)
    return used, float(part.sum(dtype=np.float64)), interpolated


def _halve(weight: np.ndarray) -> np.ndarray:
    """A luma-resolution weight at 4:2:0 chroma resolution (the mean of each 2x2)."""
    h, w = weight.shape
    return cv2.resize(weight, (w // 2, h // 2), interpolation=cv2.INTER_AREA)


def _interpolate(cover: np.ndarray, cover_c: np.ndarray, work: list[np.ndarray], subs: list[int]) -> float:
    """Push-pull over the box's pixels whose total weight is below :data:`_TRUSTED` (and a
    margin of known pixels around them), in place; returns the sum of their interpolated
    weight (0 where nothing is)."""
    if cover.min() >= _TRUSTED:
        return 0.0
    holes = _open_box(_TRUSTED - cover + _COVERED)
    hx0, hy0, hx1, hy1 = holes
    interpolated = float(np.clip(1.0 - cover[hy0:hy1, hx0:hx1] / _TRUSTED, 0.0, 1.0).sum())
    for tgt, sub in zip(work, subs):
        c = cover if sub == 1 else cover_c
        pad = 16 // sub
        ry0, ry1 = max(hy0 // sub - pad, 0), min(hy1 // sub + pad, tgt.shape[0])
        rx0, rx1 = max(hx0 // sub - pad, 0), min(hx1 // sub + pad, tgt.shape[1])
        trust = np.clip(c[ry0:ry1, rx0:rx1] / _TRUSTED, 0.0, 1.0).astype(np.float32)
        values = push_pull(tgt[ry0:ry1, rx0:rx1].astype(np.float32), trust)
        tgt[ry0:ry1, rx0:rx1] = cv2.convertScaleAbs(values) if tgt.dtype == np.uint8 else values
    return interpolated


def _open_box(remaining: np.ndarray) -> tuple[int, int, int, int] | None:
    """Even-aligned bounding box (x0, y0, x1, y1) of the pixels still open, or None."""
    open_ = remaining > _COVERED
    rows, cols = np.flatnonzero(open_.any(axis=1)), np.flatnonzero(open_.any(axis=0))
    if not len(rows):
        return None
    h, w = remaining.shape
    return (cols[0] // 2 * 2, rows[0] // 2 * 2, min(w, (cols[-1] + 2) // 2 * 2), min(h, (rows[-1] + 2) // 2 * 2))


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
