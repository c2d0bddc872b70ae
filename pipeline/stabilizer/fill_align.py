"""Dense residual alignment of a neighbour for the full-frame fill: the parallax the global
motion leaves, measured where the current frame and the neighbour overlap and carried on
into the border the neighbour fills.

A neighbour is placed in the output by the chained pair motions, one similarity. On a 3-D
scene (a walk down a street) near and far things move differently, so beside the current
frame's edge the neighbour's content sits a few pixels off and the seam shows (on held-out
Silver a perfect copy of the previous frame placed that way scores only 26 dB). Each part
of the border a neighbour fills is therefore first extended inwards by :data:`MARGIN_FEATHERS`
seam widths into the current frame; there both images show the scene, and the dense flow
between them (DIS) says where the neighbour's pixels really go. Beyond the overlap the
flow is continued from its nearest measured pixel and smoothed (the scene's depth varies
slowly away from the edge, and a smooth field cannot tear the picture), then the neighbour's
planes are sampled once through the global map and the flow together.

Only the border boxes a neighbour fills are measured, on a grid reduced to about
:data:`WORK_SIDE` pixels on the shorter side, so the cost is a few small flows a frame
(about 5 on a street walk) whatever the frame size, not one per neighbour over the whole
picture. The flow is in output pixels.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.core.flow import from_hwc

#: How far (in seam widths) each filled part is extended into the current frame, where the
#: flow is measured.
MARGIN_FEATHERS = 12.0
#: Fewest overlapping pixels for a measured flow; with fewer the global motion is kept.
MIN_OVERLAP_PX = 256
#: Smallest side of the region the flow is computed on (DIS's coarsest patches need it).
MIN_SIDE = 16
#: Longest residual (px, as a fraction of the shorter frame side) believed; a longer one is
#: a mismatch, not parallax.
MAX_RESIDUAL = 0.04
#: Smoothing of the continued field (Gaussian sigma in seam widths).
SMOOTH_FEATHERS = 1.0
#: The first neighbours of each border box that are aligned (nearest in time first); later
#: ones, which fill what is left, only when the seam check had to align them.
ALIGNED_PICKS = 2
#: ... unless their seam band already agrees with the current frame to this mean difference
#: (8-bit grey levels): a far or flat scene, where the flow would gain nothing.
ALIGN_GREY = 3.0
#: DIS preset of the residual flow (on held-out Silver, fill PSNR: fast 0.3 dB and
#: ultrafast 1 dB below medium; medium with fewer descent and refinement steps 0.1-0.3 dB).
PRESET = cv2.DISOPTICAL_FLOW_PRESET_MEDIUM
#: The flow is measured on the images reduced to about this shorter side (the residual of
#: parallax is smooth), then scaled back up: the same cost at any frame size.
WORK_SIDE = 128


def reduction(width: int, height: int) -> int:
    """The whole factor the flow's images are reduced by (1 for small frames)."""
    return max(1, round(min(width, height) / WORK_SIDE))


_local = threading.local()


def _dis() -> cv2.DISOpticalFlow:
    dis = getattr(_local, "dis", None)
    if dis is None:
        dis = _local.dis = cv2.DISOpticalFlow_create(PRESET)
    return dis


def continue_field(field: np.ndarray, valid: np.ndarray, sigma: float) -> np.ndarray:
    """``field`` (2, h, w) carried from its ``valid`` (h, w) pixels to every pixel by the
    nearest valid one, then Gaussian-smoothed (``sigma`` px)."""
    if not valid.all():
        _, labels = cv2.distanceTransformWithLabels((~valid).astype(np.uint8), cv2.DIST_L2, 5,
                                                    labelType=cv2.DIST_LABEL_PIXEL)
        index = np.zeros(labels.max() + 1, dtype=np.int64)
        ys, xs = np.nonzero(valid)
        index[labels[ys, xs]] = ys * valid.shape[1] + xs
        field = field.reshape(2, -1)[:, index[labels]]
    out = np.empty(field.shape, dtype=np.float32)
    for c in range(2):
        out[c] = cv2.GaussianBlur(np.ascontiguousarray(field[c], dtype=np.float32), (0, 0), sigma)
    return out


def residual_flow(current: np.ndarray, neighbour: np.ndarray, overlap: np.ndarray, *, feather: float,
                  limit: float) -> np.ndarray | None:
    """The (2, h, w) flow that takes the neighbour's globally placed pixels onto the current
    frame's, measured on ``overlap`` and continued beyond it (:func:`continue_field`).

    Parameters
    ----------
    current, neighbour : (h, w) uint8 luma of the current frame and of the neighbour, both
        warped into the same output region by their global maps.
    overlap : (h, w) bool, where both show content.
    feather : the seam width (px); limit : the longest residual believed (px).

    Returns
    -------
    ``flow`` with ``current(x) ~ neighbour(x + flow(x))``, or None when the overlap is too
    small or the images too thin to measure, or the flow not believable (its median longer
    than ``limit``).
    """
    h, w = current.shape
    if min(h, w) < MIN_SIDE or np.count_nonzero(overlap) < MIN_OVERLAP_PX:
        return None
    flow = from_hwc(_dis().calc(np.ascontiguousarray(current), np.ascontiguousarray(neighbour), None))
    length = np.hypot(flow[0][overlap], flow[1][overlap])
    if not np.isfinite(length).all() or float(np.median(length)) > limit:
        return None
    flow = continue_field(flow, overlap, max(1.0, SMOOTH_FEATHERS * feather))
    np.clip(flow, -limit, limit, out=flow)
    return flow


@dataclass
class ResidualFlow:
    """A residual flow (in output pixels) measured on a grid reduced ``r`` times whose pixel
    ``(c, l)`` is the output's ``(x0 + r c + (r - 1) / 2, y0 + r l + (r - 1) / 2)``; read at
    output pixels by bilinear interpolation, edges replicated."""

    field: np.ndarray  # (2, h, w) float32
    x0: int
    y0: int
    r: int

    def sample(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """(2, n) the flow at output points ``(xs, ys)`` (n,)."""
        cx = ((np.asarray(xs, dtype=np.float32) - self.x0 - (self.r - 1) / 2) / self.r).reshape(1, -1)
        cy = ((np.asarray(ys, dtype=np.float32) - self.y0 - (self.r - 1) / 2) / self.r).reshape(1, -1)
        return np.stack([cv2.remap(f, cx, cy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
                         for f in self.field])

    def over(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """(2, y1 - y0, x1 - x0) the flow at every output pixel of that region."""
        cx = ((np.arange(x0, x1, dtype=np.float32) - self.x0 - (self.r - 1) / 2) / self.r)[None, :]
        cy = ((np.arange(y0, y1, dtype=np.float32) - self.y0 - (self.r - 1) / 2) / self.r)[:, None]
        cx, cy = np.broadcast_to(cx, (y1 - y0, x1 - x0)), np.broadcast_to(cy, (y1 - y0, x1 - x0))
        cx, cy = np.ascontiguousarray(cx), np.ascontiguousarray(cy)
        return np.stack([cv2.remap(f, cx, cy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) for f in self.field])


def sample_through(plane: np.ndarray, matrix: np.ndarray, flow: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``plane`` warped into a region of ``shape`` (rows, cols) by ``matrix`` (2, 3: plane
    pixel -> region pixel) and then moved by ``flow`` (2, rows, cols, region pixels): region
    pixel ``x`` shows the plane at ``matrix^-1 (x + flow(x))``, edges replicated."""
    rows, cols = shape
    inv = cv2.invertAffineTransform(np.asarray(matrix, dtype=np.float64))
    gx = np.arange(cols, dtype=np.float32)[None, :] + flow[0]
    gy = np.arange(rows, dtype=np.float32)[:, None] + flow[1]
    (a, b, c), (d, e, f) = inv.tolist()
    map_x = (np.float32(a) * gx + np.float32(b) * gy + np.float32(c)).astype(np.float32)
    map_y = (np.float32(d) * gx + np.float32(e) * gy + np.float32(f)).astype(np.float32)
    return cv2.remap(plane, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
