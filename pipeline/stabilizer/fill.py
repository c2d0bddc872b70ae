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

import math
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.core import geometry
from pipeline.stabilizer import fill_align, warp

#: Time offsets of the neighbours tried, nearest first, each on both sides (past first):
#: near ones cover fast shake, far ones the slow departures of the smooth path.
NEIGHBOUR_OFFSETS = (1, 2, 3, 4, 6, 8, 12, 16, 24)
#: Whether each part of the border a neighbour fills is first aligned by the dense residual
#: flow the global motion leaves there (parallax; :mod:`pipeline.stabilizer.fill_align`).
ALIGN = True
#: Mean luma difference (8-bit grey levels) in the seam band above which a neighbour is
#: not used: its content is not where the global motion puts it.
REJECT_GREY = 10.0
#: Seam width as a fraction of the shorter side (7 px at 360p, 22 px at 1080p).
FEATHER_FRACTION = 0.02
#: Weight left below which a pixel counts as covered.
_COVERED = 1e-3
#: The distance given to an edge that does not count (in feathers).
_FAR = 1e9
#: Total weight from which a pixel's sources are trusted alone (a frame's own edge pixel has
#: 0.5 / feather); below it push-pull interpolation takes over, smoothly.
_TRUSTED = 0.05
#: A neighbour is used when it covers at least this fraction of the still open pixels of
#: a box, and this fraction of the frame (each costs a warp of the box; 46 px at 640x360).
#: Measured on the fill benchmark (clean): 40.3 dB with no area bound, 40.1 with this one
#: (a fifth less fill CPU on real clip 05), 39.1 with 0.001.
_MIN_GAIN = 0.01
_MIN_GAIN_AREA = 0.0002
#: ``neighbours``: the border filled, each neighbour aligned by its dense residual
#: (:data:`ALIGN`); ``neighbours-fast``: placed by the global motion alone.
FILL_MODES = ("none", "neighbours", "neighbours-fast")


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
    mask: np.ndarray | None = None  # a small uint8 picture of the filled weight (255: filled): small_mask(filled)


#: Width of :attr:`FillStats.mask` (for recordings and previews).
MASK_WIDTH = 160


def small_mask(filled: np.ndarray, width: int = MASK_WIDTH) -> np.ndarray:
    """The (H, W) filled weight as a uint8 picture at most ``width`` wide."""
    h, w = filled.shape
    if w > width:
        filled = cv2.resize(filled, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)
    return np.clip(np.rint(filled * 255), 0, 255).astype(np.uint8)


def _box_mask(filled: np.ndarray, boxes: list[tuple[int, int, int, int]], width: int = MASK_WIDTH) -> np.ndarray:
    """:func:`small_mask` of ``filled``, which is 0 outside ``boxes``: where the picture's
    scale is a whole number, only the cells over the boxes are computed (the same block means)."""
    h, w = filled.shape
    s = w // width
    if w <= width or w % width or h % s or h // s != max(1, round(h * width / w)):
        return small_mask(filled, width)
    mask = np.zeros((h // s, w // s), dtype=np.uint8)
    for x0, y0, x1, y1 in boxes:
        cx0, cy0, cx1, cy1 = x0 // s, y0 // s, -(-x1 // s), -(-y1 // s)
        part = cv2.resize(filled[cy0 * s:cy1 * s, cx0 * s:cx1 * s], (cx1 - cx0, cy1 - cy0), interpolation=cv2.INTER_AREA)
        mask[cy0:cy1, cx0:cx1] = np.clip(np.rint(part * 255), 0, 255)
    return mask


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


def _edges(inverses: np.ndarray, width: int, height: int, feather: float) -> np.ndarray:
    """(K, 4, 3) rows (a, b, c) per source: its distance inside its left, right, top and
    bottom edge (from ``inverses``, (K, 2, 3) output -> source maps), over ``feather``, is
    ``a x + b y + c`` at output pixel (x, y): affine, since the map is."""
    qx, qy = inverses[:, 0], inverses[:, 1]
    rows = np.stack([qx, -qx, qy, -qy], axis=1)
    rows[:, :, 2] += np.array([0.5, width - 0.5, 0.5, height - 0.5])
    return rows / feather


def _inverses(matrices: np.ndarray) -> np.ndarray:
    """(K, 2, 3) output -> source maps of (K, 2, 3) source -> output maps (affine: the 2x2
    inverse by its adjugate, no LAPACK call per frame)."""
    a, b, c = matrices[:, 0, 0], matrices[:, 0, 1], matrices[:, 0, 2]
    d, e, f = matrices[:, 1, 0], matrices[:, 1, 1], matrices[:, 1, 2]
    det = a * e - b * d
    inv = np.empty_like(matrices, dtype=np.float64)
    inv[:, 0, 0], inv[:, 0, 1], inv[:, 1, 0], inv[:, 1, 1] = e / det, -b / det, -d / det, a / det
    inv[:, 0, 2] = -(inv[:, 0, 0] * c + inv[:, 0, 1] * f)
    inv[:, 1, 2] = -(inv[:, 1, 0] * c + inv[:, 1, 1] * f)
    return inv


def _current_edges(matrix: np.ndarray, width: int, height: int, feather: float) -> np.ndarray:
    """(4, 3) :func:`_edges` of the current frame, those it has beyond every output pixel
    dropped (distance made far): no output pixel lies past such an edge, so there is no seam
    to hide along it and the frame keeps its full weight there."""
    edges = _edges(_inverses(np.asarray(matrix, dtype=np.float64).reshape(1, 2, 3)), width, height, feather)[0]
    corners = np.array([[0.0, width - 1.0, 0.0, width - 1.0], [0.0, 0.0, height - 1.0, height - 1.0], [1.0] * 4])
    beyond = (edges @ corners).min(axis=1) >= 0
    edges[beyond] = (0.0, 0.0, _FAR)
    return edges


def edge_weight(matrix: np.ndarray, width: int, height: int, box: tuple[int, int, int, int],
                feather: float) -> np.ndarray:
    """Weight in [0, 1] of a source at each output pixel of ``box`` = (x0, y0, x1, y1).

    The output pixel is mapped back into the source (the inverse of ``matrix``); its
    distance inside the source's pixel rectangle, over ``feather``, clipped. Exact for an
    affine map (the distance to each edge is affine in the output coordinates).
    """
    edges = _edges(_inverses(np.asarray(matrix, dtype=np.float64).reshape(1, 2, 3)), width, height, feather)[0]
    x0, y0, x1, y1 = box
    return _ramp(edges, x0, y0, x1 - x0, y1 - y0, 0.25 / feather)


#: Pixel coordinates 0, 1, 2, ... (float32, read-only), sliced by :func:`_ramp`.
_AXIS = np.arange(8192, dtype=np.float32)
_AXIS.setflags(write=False)


def _ramp(edges: np.ndarray | list, x0: int, y0: int, w: int, h: int, toe: float) -> np.ndarray:
    """(h, w) float32 weight :func:`_soften` ``(min_e (a x + b y + c), toe)`` over the box at
    (x0, y0), ``edges`` (n, 3) rows (a, b, c). Only the edges whose ramp reaches into the box
    are evaluated (an affine function's minimum over a box is at a corner), one array op each."""
    x1, y1 = x0 + w - 1, y0 + h - 1
    rows = edges.tolist() if isinstance(edges, np.ndarray) else edges
    binding = [(a, b, c) for a, b, c in rows if c + min(a * x0, a * x1) + min(b * y0, b * y1) < 1.0]
    if not binding:
        return np.ones((h, w), dtype=np.float32)
    xs = _AXIS[x0:x0 + w] if x0 + w <= len(_AXIS) else np.arange(x0, x0 + w, dtype=np.float32)
    ys = _AXIS[y0:y0 + h] if y0 + h <= len(_AXIS) else np.arange(y0, y0 + h, dtype=np.float32)
    return _weights_at(binding, xs, ys, toe)


def _weights_at(edges: np.ndarray | list, xs: np.ndarray, ys: np.ndarray, toe: float) -> np.ndarray:
    """(len(ys), len(xs)) float32 weight of a source with edge rows ``edges`` (n, 3) at the
    output pixels of the grid ``xs`` x ``ys``: :func:`_soften` of the nearest edge's distance."""
    x = np.asarray(xs, dtype=np.float32)
    y = np.asarray(ys, dtype=np.float32)[:, None]
    rows = edges.tolist() if isinstance(edges, np.ndarray) else edges
    out = None
    for a, b, c in rows:
        d = np.add(a * x + c, b * y)
        out = d if out is None else np.minimum(out, d, out=out)
    return _soften(out, toe)


def _soften(dist: np.ndarray, toe: float) -> np.ndarray:
    """A source's weight from its distance inside (over the feather; ``toe``: a quarter pixel
    over the feather), in place: ``clip(max(d, d / 2 + toe), 0, 1)``. Linear over the feather,
    but over the last pixel it falls at half the slope, to 0 a whole pixel beyond the last
    pixel centre: what bilinear sampling of per-pixel weights (and of the edge-replicated
    warp) gives. On the fill benchmark the exact ramp (0 half a pixel beyond) interpolated a
    tenth more of the border, 0.5 dB worse in rain and snow."""
    np.maximum(dist, dist * np.float32(0.5) + np.float32(toe), out=dist)
    np.maximum(dist, 0.0, out=dist)
    return np.minimum(dist, 1.0, out=dist)


def border_strips(matrix: np.ndarray, width: int, height: int, feather: float) -> list[tuple[int, int, int, int]]:
    """Boxes (x0, y0, x1, y1) covering every output pixel where the current frame's weight is
    below 1 (within ``feather`` of one of its edges that some output pixel lies beyond, see
    :func:`_current_edges`): top and bottom span the width, left and right the rows between;
    none where the frame covers everything. Even-aligned (so that 4:2:0 chroma boxes are whole)."""
    return _strips(_current_edges(matrix, width, height, feather), width, height)


def _strips(edges: np.ndarray, width: int, height: int) -> list[tuple[int, int, int, int]]:
    """:func:`border_strips` from the current frame's (4, 3) :func:`_current_edges`."""
    (la, lb, lc), (ra, rb, rc), (ta, tb, tc), (ba, bb, bc) = edges.tolist()
    steep = [(lc, la, lb), (rc, -ra, rb), (tc, tb, ta), (bc, -bb, ba)]
    if any(c < _FAR and along <= abs(across) for c, along, across in steep):
        return [(0, 0, width, height)]  # turned by 45 degrees or more: no side is a strip

    def up(v: float, hi: int) -> int:  # even end (exclusive) past the last pixel below v
        return min(max(-(-(math.floor(v) + 1) // 2) * 2, 0), hi)

    def down(v: float, hi: int) -> int:  # even start at or before the first pixel above v
        return min(max(math.floor(v) // 2 * 2, 0), hi)

    # each side's band: where that edge's distance is below one feather, at its widest
    x0 = 0 if lc >= _FAR else up(max((1 - lc) / la, (1 - lc - lb * (height - 1)) / la), width)
    x1 = width if rc >= _FAR else down(min((1 - rc) / ra, (1 - rc - rb * (height - 1)) / ra), width)
    y0 = 0 if tc >= _FAR else up(max((1 - tc) / tb, (1 - tc - ta * (width - 1)) / tb), height)
    y1 = height if bc >= _FAR else down(min((1 - bc) / bb, (1 - bc - ba * (width - 1)) / bb), height)
    if x0 >= x1 or y0 >= y1:  # nothing inside is certain: composite everything
        return [(0, 0, width, height)]
    boxes = [(0, 0, width, y0), (0, y1, width, height), (0, y0, x0, y1), (x1, y0, width, y1)]
    return [b for b in boxes if b[2] > b[0] and b[3] > b[1]]


def push_pull(values: np.ndarray, weight: np.ndarray, *, min_size: int = 4) -> np.ndarray:
    """Fill where ``weight`` < 1 from a weighted pyramid of ``values`` ((h, w) or (h, w, c)
    float32; ``weight`` (h, w) float32 in [0, 1]).

    Each level halves the size (weighted means); the coarsest is filled with the weighted
    mean; each level then keeps its own values where it has weight and takes the upsampled
    coarser level elsewhere. Smooth, and defined everywhere that any weight exists.
    """
    h, w = values.shape[:2]
    wv = weight if values.ndim == 2 else weight[..., None]
    if min(h, w) <= min_size:
        total = float(weight.sum())
        flat = values.reshape(h * w, -1)
        mean = (flat * weight.reshape(-1, 1)).sum(axis=0) / total if total > 0 else \
            flat.mean(axis=0) if values.size else np.zeros(flat.shape[1])
        mean = mean.astype(np.float32).reshape(values.shape[2:])
        return values * wv + mean * (1 - wv)
    size = (max(1, (w + 1) // 2), max(1, (h + 1) // 2))
    small_w = cv2.resize(weight, size, interpolation=cv2.INTER_AREA)
    small_v = cv2.resize(values * wv, size, interpolation=cv2.INTER_AREA).reshape(size[1], size[0], *values.shape[2:])
    # no weight means no weighted sum either: 0 / tiny stays 0
    small = small_v / np.maximum(small_w, 1e-12).reshape(small_w.shape + (1,) * (values.ndim - 2))
    small_w = np.minimum(small_w * 4, 1.0)
    # a level with weight everywhere is its own fill: the coarser ones would not show
    coarse = small if small_w.min() >= 1.0 else push_pull(small, small_w, min_size=min_size)
    upsampled = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_LINEAR).reshape(values.shape)
    return upsampled + wv * (values - upsampled)


def fill_frame(planes: np.ndarray, matrix: np.ndarray, sources: list[Source] = (), *,
               feather: float | None = None, align: bool | None = None) -> tuple[np.ndarray, np.ndarray, FillStats]:
    """Warp ``planes`` by ``matrix`` into a full output frame, its uncovered border filled.

    Parameters
    ----------
    planes : the current frame, I420 (H * 3/2, W) or 4:4:4 (3, H, W), uint8 or uint16.
    matrix : (2, 3) luma map of the current frame into the output (its correction, no crop).
    sources : neighbours in the order they are preferred, each with its map into this output.
    feather : seam width in pixels (default :func:`default_feather`).
    align : align each neighbour's part by its dense residual (default :data:`ALIGN`).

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
    edges = _current_edges(matrix, width, height, feather)
    boxes = _strips(edges, width, height)
    if not boxes:  # the frame covers the output: nothing to fill, no seam to hide
        return out, filled, FillStats(filled=0.0, interpolated=0.0, sources=1, mask=_box_mask(filled, []))
    frame = _Frame(out, [Source(arr, matrix), *sources], edges, width, height, feather, filled, boxes,
                   align=ALIGN if align is None else bool(align))
    used: set[int] = set()
    interpolated = filled_sum = 0.0
    for b, (box, picks) in enumerate(zip(boxes, _select(frame, boxes))):  # disjoint boxes, composited in place
        box_used, box_filled, box_interpolated = _composite(frame, box, picks, b)
        used |= box_used
        filled_sum += box_filled
        interpolated += box_interpolated
    stats = FillStats(filled=filled_sum / (width * height), interpolated=interpolated / (width * height),
                      sources=max(len(used), 1), mask=_box_mask(filled, boxes))
    return out, filled, stats


class _Frame:
    """What the border boxes of one output frame share: the output (written in place), the
    chain of sources (the current frame first), their maps and edge distances, and per-source
    plane maps and views, made only for the sources a box uses."""

    def __init__(self, out: np.ndarray, chain: list[Source], current_edges: np.ndarray, width: int, height: int,
                 feather: float, filled: np.ndarray, boxes: list[tuple[int, int, int, int]], *,
                 align: bool = False):
        self.out, self.chain, self.filled, self.align = out, chain, filled, align
        self.width, self.height, self.feather = width, height, feather
        self.views = _plane_views(out)
        self.chroma_sub = max(sub for _, sub in self.views)  # 2 for I420, 1 for 4:4:4
        self.maps = np.array([np.asarray(src.matrix, dtype=np.float64).reshape(2, 3) for src in chain])
        self.inverses = _inverses(self.maps)                        # (K, 2, 3) output -> source
        self.edges = _edges(self.inverses, width, height, feather)  # (K, 4, 3)
        self.edges[0] = current_edges
        self.edge_rows = self.edges.tolist()
        self.grid = _decision_grid(feather)
        self.toe = 0.25 / feather
        self.scale = 1.0 if out.dtype == np.uint8 else 1023 / 255  # 16-bit planes carry 10-bit video
        self._planes: dict[int, list[np.ndarray]] = {}
        self._plane_maps: dict[int, list[np.ndarray]] = {}
        self.boxes = boxes  # the border boxes to fill (residual flows are measured per box)
        self._flows: dict[tuple[int, int], fill_align.ResidualFlow | None] = {}
        self.seam: _SeamCheck | None = None
        self._current: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}  # the current frame on a box's reduced grid

    def luma(self, k: int) -> np.ndarray:
        """The (H, W) luma plane of ``chain[k]``."""
        arr = np.asarray(self.chain[k].planes)
        if arr.ndim == 3:
            return arr[0]
        return arr.reshape(-1)[:self.width * self.height].reshape(self.height, self.width)

    def planes(self, k: int) -> list[np.ndarray]:
        """The 2-D planes of ``chain[k]`` (luma first)."""
        if k not in self._planes:
            self._planes[k] = [np.ascontiguousarray(v) for v, _ in _plane_views(np.asarray(self.chain[k].planes))]
        return self._planes[k]

    def plane_maps(self, k: int, dx: int, dy: int) -> list[np.ndarray]:
        """``chain[k]``'s (2, 3) map on each plane, into a box whose top-left is (dx, dy) in luma
        pixels. 4:2:0 chroma sample ``c`` sits at luma ``2 c + 0.5`` (:func:`warp.chroma_matrix`),
        so its map is ``A c + (A (0.5, 0.5) + t - 0.5) / 2``."""
        if k not in self._plane_maps:
            (a, b, c), (d, e, f) = self.maps[k].tolist()
            luma = (a, b, c, d, e, f, 1)
            chroma = (a, b, (a * 0.5 + b * 0.5 + c - 0.5) / 2, d, e, (d * 0.5 + e * 0.5 + f - 0.5) / 2, 2)
            self._plane_maps[k] = [luma if sub == 1 else chroma for _, sub in self.views]
        return [np.array([[a, b, c - dx / sub], [d, e, f - dy / sub]]) for a, b, c, d, e, f, sub in self._plane_maps[k]]

    def box_flow(self, k: int, b: int) -> fill_align.ResidualFlow | None:
        """:meth:`residual` of ``chain[k]`` over box ``b``, measured once (None when not
        aligning, or when the global map alone is kept)."""
        if not self.align or k == 0:
            return None
        if (k, b) not in self._flows:
            self._flows[k, b] = self.residual(k, *self.boxes[b])
        return self._flows[k, b]

    def tried(self, k: int, b: int) -> bool:
        """Whether :meth:`box_flow` of ``chain[k]`` over box ``b`` was asked for already."""
        return (k, b) in self._flows

    def residual(self, k: int, x0: int, y0: int, x1: int, y1: int) -> fill_align.ResidualFlow | None:
        """The residual flow of ``chain[k]`` over that output region
        (:func:`pipeline.stabilizer.fill_align.residual_flow`), measured on the region
        extended into the current frame, on a grid reduced to about
        :data:`~pipeline.stabilizer.fill_align.WORK_SIDE`; None: the global map alone."""
        m = int(round(fill_align.MARGIN_FEATHERS * self.feather))
        ex0, ey0 = max(0, x0 - m), max(0, y0 - m)
        ex1, ey1 = min(self.width, x1 + m), min(self.height, y1 + m)
        r = fill_align.reduction(self.width, self.height)
        size = ((ex1 - ex0) // r, (ey1 - ey0) // r)
        if min(size) < fill_align.MIN_SIDE:
            return None
        # both images straight onto the reduced grid: its pixel c is output ex0 + r c + (r - 1) / 2
        offset = (r - 1) / 2
        reduce = np.array([[1.0 / r, 0.0, -(ex0 + offset) / r], [0.0, 1.0 / r, -(ey0 + offset) / r], [0, 0, 1]])
        xs = ex0 + r * np.arange(size[0]) + offset
        ys = ey0 + r * np.arange(size[1]) + offset

        def on_grid(j: int) -> tuple[np.ndarray, np.ndarray]:  # source j's 8-bit luma and where it shows
            to_grid = (reduce @ geometry.homogeneous(self.plane_maps(j, 0, 0)[0]))[:2]
            luma = cv2.warpAffine(self.planes(j)[0], to_grid, size, flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_REPLICATE)
            luma = luma if luma.dtype == np.uint8 else cv2.convertScaleAbs(luma, alpha=1.0 / self.scale)
            return luma, _weights_at(self.edges[j], xs, ys, self.toe) > 0.5

        key = (ex0, ey0, ex1, ey1)
        if key not in self._current:  # the current frame's side, the same for every neighbour of the box
            self._current[key] = on_grid(0)
        (current, shows), (luma, shows_k) = self._current[key], on_grid(k)
        images, overlap = (current, luma), shows & shows_k
        flow = fill_align.residual_flow(*images, overlap, feather=self.feather / r,
                                        limit=fill_align.MAX_RESIDUAL * min(self.width, self.height) / r)
        if flow is None:
            return None
        flow *= np.float32(r)  # in output pixels
        return fill_align.ResidualFlow(flow, ex0, ey0, r)


def _decision_grid(feather: float) -> int:
    """Node spacing (px) of the coarse grid on which sources are chosen and checked: about a
    quarter of the seam width, at least 4 px (4 at 360p, 5 at 1080p)."""
    return int(np.clip(feather // 4, 4, 8))


def _select(frame: _Frame, boxes: list[tuple[int, int, int, int]]) -> list[list[tuple[int, tuple]]]:
    """For each box, the neighbours that fill it in compositing order, each with the part of
    the box (x0, y0, x1, y1, box-relative, even) where it gets weight.

    Judged on a coarse grid of nodes (those the current frame leaves open), every candidate
    at once: after the current frame, the nearest in time among those left whose cover of the
    still open nodes is at least half the best one's (a neighbour that barely moved against
    this frame covers nothing new and is never warped; fewer sources mean fewer seams),
    unless it disagrees with the current frame in the box's seam band (:class:`_SeamCheck`).
    Stops when what is left is a few pixels: push-pull does them.
    """
    g = frame.grid
    xs = [np.arange(x0, x1, g, dtype=np.float32) for x0, _, x1, _ in boxes]
    ys = [np.arange(y0, y1, g, dtype=np.float32) for _, y0, _, y1 in boxes]
    sizes = [len(x) * len(y) for x, y in zip(xs, ys)]
    nodes = np.ones((3, sum(sizes)), dtype=np.float32)
    nodes[0] = np.concatenate([np.tile(x, len(y)) for x, y in zip(xs, ys)])
    nodes[1] = np.concatenate([np.repeat(y, len(x)) for x, y in zip(xs, ys)])
    box_of = np.repeat(np.arange(len(boxes)), sizes)
    current = (frame.edges[0].astype(np.float32) @ nodes).min(axis=0)
    keep = current < 1.0 - _COVERED  # only the nodes the current frame leaves open matter
    nodes, box_of = nodes[:, keep], box_of[keep]
    k_all = len(frame.chain)
    own = (frame.edges.reshape(-1, 3).astype(np.float32) @ nodes).reshape(k_all, 4, -1).min(axis=1)
    _soften(own, frame.toe)  # (K, n) every source's weight at every open node
    seam = frame.seam = _SeamCheck(frame, nodes, own, box_of)
    bounds = np.searchsorted(box_of, np.arange(len(boxes) + 1))
    least = _MIN_GAIN_AREA * frame.width * frame.height / (g * g)
    picks = []
    for b, box in enumerate(boxes):
        s, e = bounds[b], bounds[b + 1]
        picks.append(_greedy(own[:, s:e], nodes[0, s:e], nodes[1, s:e], box, g, least,
                             lambda k, open_box, b=b: seam(k, b, open_box)))
    return picks


def _greedy(own: np.ndarray, nx: np.ndarray, ny: np.ndarray, box: tuple[int, int, int, int], g: int,
            least: float, disagrees) -> list[tuple[int, tuple[int, int, int, int]]]:
    """:func:`_select` for one box: ``own`` (K, n) the sources' weights at its open nodes
    (pixel positions ``nx``, ``ny``); ``least``: the smallest useful cover, in nodes;
    ``disagrees(k, open_box)``: whether the seam check turns neighbour ``k`` away, judged
    within the bounds of the open nodes."""
    rem = 1.0 - own[0]
    avail = [False] + [True] * (len(own) - 1)
    picks = []
    while True:
        open_ = rem > _COVERED
        n_open = int(np.count_nonzero(open_))
        if not n_open:
            break
        gains = (own @ np.where(open_, rem, 0.0)).tolist()  # each candidate's cover of what is open
        open_box = None
        k = _pick(gains, avail, n_open, least)
        while k is not None:
            open_box = open_box or _bounds(nx[open_], ny[open_])
            if not disagrees(k, open_box):
                break
            avail[k] = False  # parallax or a moving object the global motion does not explain
            k = _pick(gains, avail, n_open, least)
        if k is None:
            break
        avail[k] = False
        w = own[k] * rem
        hit = w > 0
        picks.append((k, _node_region(*_bounds(nx[hit], ny[hit]), box, g)))
        rem -= w
    return picks


def _bounds(xs: np.ndarray, ys: np.ndarray) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1), inclusive, of points (xs, ys)."""
    return float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())


def _pick(gains: list[float], avail: list[bool], n_open: int, least: float) -> int | None:
    """The nearest available candidate whose gain is at least half the best, or None when the
    best covers under :data:`_MIN_GAIN` of the open nodes or under ``least`` nodes."""
    best = max((gk for gk, ok in zip(gains, avail) if ok), default=0.0)
    if best < _MIN_GAIN * n_open or best < least or best <= 0:
        return None
    half = 0.5 * best
    return next(k for k, (gk, ok) in enumerate(zip(gains, avail)) if ok and gk >= half)


def _node_region(nx0: float, ny0: float, nx1: float, ny1: float, box: tuple[int, int, int, int],
                 g: int) -> tuple[int, int, int, int]:
    """Even-aligned part (x0, y0, x1, y1) of ``box``, box-relative, holding the pixels around
    the nodes within (nx0, ny0)-(nx1, ny1): one node spacing beyond the outermost, so that it
    holds every pixel between a hit node and a missed one."""
    x0, y0, x1, y1 = box
    bx0 = int(max(nx0 - g - x0, 0)) // 2 * 2
    by0 = int(max(ny0 - g - y0, 0)) // 2 * 2
    bx1 = min(x1 - x0, -(-int(nx1 + g + 1 - x0) // 2) * 2)
    by1 = min(y1 - y0, -(-int(ny1 + g + 1 - y0) // 2) * 2)
    return bx0, by0, bx1, by1


class _SeamCheck:
    """Whether a neighbour differs from the current frame where both show content (the
    current frame's seam band, on the nodes, within the part of the box still open) by more
    than :data:`REJECT_GREY` on average: the global motion does not explain it there
    (parallax, a moving object), so its fill would be misplaced. Sampled bilinearly at the
    nodes, as its warp would be; each neighbour sampled once, on every box's band, when first
    asked."""

    def __init__(self, frame: _Frame, nodes: np.ndarray, own: np.ndarray, box_of: np.ndarray):
        self.frame, self.own = frame, own
        band = np.flatnonzero((own[0] > 0.2) & (own[0] < 0.99))
        self.nodes, self.band, self.box_of = nodes[:, band], band, box_of[band]
        self.luma = frame.views[0][0][self.nodes[1].astype(np.intp), self.nodes[0].astype(np.intp)]
        self.luma = self.luma.astype(np.float32)
        self.diffs: dict[int, np.ndarray] = {}
        self.means: dict[tuple[int, int], float] = {}  # (source, box): mean seam difference, placed by its map

    def __call__(self, k: int, b: int, open_box: tuple[float, float, float, float]) -> bool:
        """Whether neighbour ``k`` disagrees in box ``b`` within ``open_box`` (x0, y0, x1, y1,
        node positions, inclusive)."""
        x0, y0, x1, y1 = open_box
        nx, ny = self.nodes[0], self.nodes[1]
        mine = (self.own[k, self.band] > 0.5) & (self.box_of == b) & (nx >= x0) & (nx <= x1) & (ny >= y0) & (ny <= y1)
        mean = self._placed_mean(k, mine)
        if mean is None:
            return False
        self.means[k, b] = mean
        if mean <= REJECT_GREY:
            return False
        # parallax the global map leaves, or a mismatch: judged again as the fill would
        # place the neighbour, moved by its residual flow
        flow = self.frame.box_flow(k, b)
        if flow is None:
            return True
        if (k, b) not in self.diffs:
            self.diffs[k, b] = self._differences(k, self.nodes, (flow, b))
        return float(self.diffs[k, b][mine].sum()) > REJECT_GREY * self.frame.scale * int(np.count_nonzero(mine))

    def mean_grey(self, k: int, b: int) -> float:
        """Neighbour ``k``'s mean difference from the current frame (8-bit grey levels) over
        box ``b``'s seam band where it shows content, placed by its global map; 0 where too
        little of the band is there to judge (nothing says the map misplaces it)."""
        if (k, b) in self.means:
            return self.means[k, b]
        mean = self._placed_mean(k, (self.own[k, self.band] > 0.5) & (self.box_of == b))
        if mean is None:
            return 0.0
        self.means[k, b] = mean
        return mean

    def _placed_mean(self, k: int, mine: np.ndarray) -> float | None:
        """Neighbour ``k``'s mean difference (8-bit grey levels) at the band nodes ``mine``,
        placed by its global map; None where too few nodes are there to judge."""
        n = int(np.count_nonzero(mine))
        if n * self.frame.grid ** 2 < 50:
            return None
        if k not in self.diffs:
            self.diffs[k] = self._differences(k, self.nodes, None)
        return float(self.diffs[k][mine].sum()) / (self.frame.scale * n)

    def _differences(self, k: int, nodes: np.ndarray, moved) -> np.ndarray:
        """|neighbour ``k`` - current frame| at the band nodes; ``moved``: (flow, box) to
        move the nodes of that box by the box's residual flow first."""
        if moved is not None:
            flow, b = moved
            inside = self.box_of == b
            nodes = nodes.copy()
            nodes[:2, inside] += flow.sample(nodes[0, inside], nodes[1, inside])
        q = self.frame.inverses[k].astype(np.float32) @ nodes
        return np.abs(_sample(self.frame.luma(k), q[0], q[1]) - self.luma)


def _sample(plane: np.ndarray, qx: np.ndarray, qy: np.ndarray) -> np.ndarray:
    """(n,) float32 bilinear samples of ``plane`` at (qx, qy) (edge replicated)."""
    n = len(qx)
    rows = -(-n // 4096)  # remap's maps stay under its 32767 limit on each side
    maps = np.zeros((2, rows * 4096 if rows > 1 else n), dtype=np.float32)
    maps[0, :n], maps[1, :n] = qx, qy
    out = cv2.remap(plane, maps[0].reshape(rows, -1), maps[1].reshape(rows, -1), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(-1)[:n].astype(np.float32)


def _composite(frame: _Frame, box: tuple[int, int, int, int],
               picks: list[tuple[int, tuple[int, int, int, int]]], b: int = 0) -> tuple[set[int], float, float]:
    """Composite one border box of the output in place: the current frame (already there)
    weighted by its own weight, then each pick over its part, each getting the weight the
    earlier ones left, as a running normalised blend (``cv2.blendLinear``: 8-bit planes stay
    8-bit, no float copies); push-pull where the total is low.

    Returns
    -------
    used : chain indices that contributed.
    filled : sum of the box's filled weight.
    interpolated : sum of the box's interpolated weight.
    """
    x0, y0, x1, y1 = box
    cover = _ramp(frame.edge_rows[0], x0, y0, x1 - x0, y1 - y0, frame.toe)  # (bh, bw) total weight so far
    part = frame.filled[y0:y1, x0:x1]
    np.subtract(1.0, cover, out=part)
    used = {0} if cover.max() > 0 else set()
    targets = [view[y0 // sub:y1 // sub, x0 // sub:x1 // sub] for view, sub in frame.views]
    eight_bit = frame.out.dtype == np.uint8
    work = targets if eight_bit else [t.astype(np.float32) for t in targets]
    subs = [sub for _, sub in frame.views]
    halved = frame.chroma_sub == 2
    cover_c = _halve(cover) if halved else cover
    for rank, (k, (bx0, by0, bx1, by1)) in enumerate(picks):
        w = _ramp(frame.edge_rows[k], x0 + bx0, y0 + by0, bx1 - bx0, by1 - by0, frame.toe)
        c = cover[by0:by1, bx0:bx1]
        w *= 1.0 - c
        wc, cc = (_halve(w), cover_c[by0 // 2:by1 // 2, bx0 // 2:bx1 // 2]) if halved else (w, c)
        # aligned: what the seam check aligned, and the first picks unless they already
        # agree with the current frame about as well as noise allows
        wanted = frame.align and (frame.tried(k, b) or (rank < fill_align.ALIGNED_PICKS
                                                         and frame.seam.mean_grey(k, b) > fill_align.ALIGN_GREY))
        flow = frame.box_flow(k, b) if wanted else None
        if flow is not None:
            flow = flow.over(x0 + bx0, y0 + by0, x0 + bx1, y0 + by1)
        flows = {1: flow}
        for src, sub, tgt, m in zip(frame.planes(k), subs, work, frame.plane_maps(k, x0 + bx0, y0 + by0)):
            region = tgt[by0 // sub:by1 // sub, bx0 // sub:bx1 // sub]
            if flow is None:
                warped = cv2.warpAffine(src, m, (region.shape[1], region.shape[0]), flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_REPLICATE)
            else:
                if sub not in flows:
                    flows[sub] = np.stack([_halve(f) for f in flow]) * np.float32(0.5)  # chroma px
                warped = fill_align.sample_through(src, m, flows[sub], region.shape[:2])
            if not eight_bit:  # blended in float: cv2.blendLinear takes 8-bit or float only
                warped = warped.astype(np.float32)
            cv2.blendLinear(region, warped, c if sub == 1 else cc, w if sub == 1 else wc, dst=region)
        c += w
        if halved:
            cc += wc
        used.add(k)
    interpolated = _interpolate(cover, cover_c, work, subs)
    if not eight_bit:
        top = np.iinfo(frame.out.dtype).max if frame.out.dtype.kind == "u" else np.inf
        for tgt, values in zip(targets, work):
            tgt[...] = np.clip(np.rint(values), 0, top)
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
    hole = cover < _TRUSTED
    rows, cols = np.flatnonzero(hole.any(axis=1)), np.flatnonzero(hole.any(axis=0))
    h, w = cover.shape
    hx0, hy0 = cols[0] // 2 * 2, rows[0] // 2 * 2
    hx1, hy1 = min(w, (cols[-1] + 2) // 2 * 2), min(h, (rows[-1] + 2) // 2 * 2)
    interpolated = float(np.clip(1.0 - cover[hy0:hy1, hx0:hx1] / _TRUSTED, 0.0, 1.0).sum())
    for sub in sorted(set(subs)):  # the planes of one size in one pyramid, as channels
        group = [tgt for tgt, s in zip(work, subs) if s == sub]
        c = cover if sub == 1 else cover_c
        pad = 16 // sub
        ry0, ry1 = max(hy0 // sub - pad, 0), min(hy1 // sub + pad, c.shape[0])
        rx0, rx1 = max(hx0 // sub - pad, 0), min(hx1 // sub + pad, c.shape[1])
        trust = np.minimum(c[ry0:ry1, rx0:rx1] * np.float32(1 / _TRUSTED), 1.0)
        parts = [tgt[ry0:ry1, rx0:rx1] for tgt in group]
        values = (parts[0] if len(parts) == 1 else np.dstack(parts)).astype(np.float32)
        values = push_pull(values, trust)
        if group[0].dtype == np.uint8:  # rounded and saturated in one step
            values = cv2.convertScaleAbs(values)
        for i, part in enumerate(parts):
            part[...] = values if values.ndim == 2 else values[..., i]
    return interpolated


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
