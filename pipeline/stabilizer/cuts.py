"""Shot cuts from appearance: where consecutive frames stop looking alike.

A cut is not a large motion (strong shake moves the frame by tens of pixels and turns it
by degrees between two frames, and it is still one shot); it is a pair of frames whose
content no longer matches *wherever* one is placed over the other. Each frame is reduced
to a small band-passed grayscale thumbnail (:func:`thumbnail`: :data:`THUMB_SIDE` pixels on
its longer side, a difference of Gaussians that keeps edges and texture and drops the sky-above-
ground gradient that any two outdoor frames share); the similarity of a pair (:func:`pair_similarity`) is the best
normalised cross-correlation of the previous thumbnail's centre over the next thumbnail,
searched over shifts up to :data:`MAX_SHIFT` of the frame (``cv2.matchTemplate``), so
shake, gain changes (exposure, headlights) and noise barely lower it while a hard cut drops
it to the correlation of two unrelated images.

:class:`AppearanceMeter` computes it as the frames are read (it wraps the frame iterator and
keeps one thumbnail: memory is flat in the video's length, and the cost is one resize and one
small template match per frame, ~0.1 ms); :func:`find_cuts` then marks the pairs whose
similarity collapses, both absolutely and against the clip's own neighbourhood (a foggy or
noisy clip whose similarity is low everywhere has no cut for that).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import cv2
import numpy as np

from pipeline.core.geometry import median

#: Longer side of the thumbnails, pixels.
THUMB_SIDE = 96
#: Gaussian sigmas (thumbnail pixels) of the band-pass: fine noise and rain off, shading off.
BAND = (0.7, 4.0)
#: Largest shift searched, as a fraction of the thumbnail's sides (shake up to 15 % of the frame).
MAX_SHIFT = 0.15
#: A pair is a cut when its similarity is below this ... (real clips: pairs within a shot, strong
#: shake, night, rain and a 100 px-per-frame pan included, stay above 0.57; hard cuts 0.20-0.39)
CUT_SIMILARITY = 0.5
#: ... and below this fraction of the median similarity of the pairs around it.
CUT_RELATIVE = 0.6
#: Half-width (pairs) of the neighbourhood whose median is the reference.
NEIGHBOURHOOD = 15


def thumbnail(frame: np.ndarray) -> np.ndarray:
    """A (h, w) float32 grayscale thumbnail, longer side :data:`THUMB_SIDE`, band-passed (:data:`BAND`).

    ``frame``: (H, W, 3) BGR or (H, W) grayscale uint8 (the decoder's small gray frames).
    """
    f = np.asarray(frame)
    h, w = f.shape[:2]
    k = THUMB_SIDE / max(h, w)
    size = (max(8, round(w * k)), max(8, round(h * k)))
    step = max(1, int(max(h, w) // (4 * THUMB_SIDE)))
    if step > 1:  # a 1080p frame: every step-th pixel first (the thumbnail averages 4x4 of those)
        f = np.ascontiguousarray(f[::step, ::step])
    small = cv2.resize(f, size, interpolation=cv2.INTER_AREA)  # resize first: cheap at any size
    if small.ndim == 3:
        small = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    small = small.astype(np.float32)
    return cv2.GaussianBlur(small, (0, 0), BAND[0]) - cv2.GaussianBlur(small, (0, 0), BAND[1])


def pair_similarity(prev: np.ndarray, curr: np.ndarray) -> float:
    """Best normalised cross-correlation of ``prev``'s centre over ``curr`` (thumbnails), in [-1, 1].

    The centre is ``prev`` less a border of :data:`MAX_SHIFT` of each side; it is slid over
    every position of ``curr`` (shifts up to that border either way). A flat thumbnail (no
    texture: a black or white frame) matches a flat one (1.0) and nothing else (0.0).
    """
    h, w = prev.shape
    by, bx = max(1, round(h * MAX_SHIFT)), max(1, round(w * MAX_SHIFT))
    centre = prev[by:h - by, bx:w - bx]
    flat_a, flat_b = float(centre.std()) < 0.05, float(curr.std()) < 0.05
    if flat_a or flat_b:
        return 1.0 if flat_a and flat_b else 0.0
    # the band-passed thumbnails are zero-mean, so plain normalised correlation is their NCC
    score = cv2.matchTemplate(curr, centre, cv2.TM_CCORR_NORMED)
    return float(np.clip(np.nanmax(score), -1.0, 1.0))


class AppearanceMeter:
    """Similarity of consecutive frames, measured as the frames are read.

    ``frames = meter.wrap(frames)`` yields the same frames; afterwards ``meter.similarity``
    is the (N-1,) similarity of pairs (0, 1), (1, 2), ... Only the last thumbnail is kept.
    """

    def __init__(self) -> None:
        self._values: list[float] = []
        self._prev: np.ndarray | None = None

    def add(self, frame: np.ndarray) -> None:
        thumb = thumbnail(frame)
        if self._prev is not None:
            if thumb.shape != self._prev.shape:  # a size change is a cut
                self._values.append(0.0)
            else:
                self._values.append(pair_similarity(self._prev, thumb))
        self._prev = thumb

    def wrap(self, frames: Iterable[np.ndarray]) -> Iterator[np.ndarray]:
        for frame in frames:
            self.add(frame)
            yield frame

    @property
    def similarity(self) -> np.ndarray:
        return np.array(self._values, dtype=np.float64)


def appearance_similarity(frames: Iterable[np.ndarray]) -> np.ndarray:
    """(N-1,) similarity of consecutive frames (:func:`pair_similarity` of their thumbnails)."""
    meter = AppearanceMeter()
    for frame in frames:
        meter.add(frame)
    return meter.similarity


def find_cuts(similarity: np.ndarray, *, threshold: float = CUT_SIMILARITY, relative: float = CUT_RELATIVE,
              neighbourhood: int = NEIGHBOURHOOD) -> np.ndarray:
    """(N-1,) bool: pairs whose appearance similarity collapses (a cut between shots).

    A pair is a cut when its similarity is below ``threshold`` and below ``relative`` times
    the median similarity of the ``neighbourhood`` pairs on each side (itself left out).
    """
    sim = np.asarray(similarity, dtype=np.float64).reshape(-1)
    n = len(sim)
    if n == 0:
        return np.zeros(0, dtype=bool)
    low = sim < threshold
    if not low.any():
        return low
    cuts = np.zeros(n, dtype=bool)
    for i in np.flatnonzero(low):
        around = np.r_[sim[max(0, i - neighbourhood):i], sim[i + 1:i + 1 + neighbourhood]]
        ref = median(around) if len(around) else 1.0
        cuts[i] = sim[i] < relative * ref
    return cuts
