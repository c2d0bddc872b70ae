"""The estimator protocol, and running an estimator over a whole video.

Every estimator (:mod:`~pipeline.estimation.classical`, :mod:`~pipeline.estimation.learned`)
has two methods, so the stabilizer, the benchmarks and the evaluation treat them alike:

- ``prepare(frame) -> state``: per-frame work done once (grayscale, downscale, features,
  network image). Each frame's state serves the pair before and the pair after it.
- ``estimate(prev_state, curr_state) -> PairMotion``: the motion from the previous frame to
  the current one in :mod:`pipeline.core.motion`'s convention, or a failure (``ok=False``).

Optionally ``prepare_pair(prev_state, curr_state)``: the part of a pair's work that needs no
sequence state (a dense flow, a network's forward pass), run right after ``prepare`` as each
frame arrives, its result kept on ``curr_state`` for ``estimate``; the results are the same
with or without it (:func:`prepare_pair`).

An estimator with ``accepts_gray = True`` takes small grayscale frames (``max_side``) from
the decoder's fast path; the others take BGR frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from pipeline.core import motion
from pipeline.core.prefetch import prefetch


@dataclass(frozen=True)
class PairMotion:
    """Result for one pair (i, i+1): ``params`` (4,) in motion convention, or a failure."""

    params: np.ndarray
    ok: bool
    n_matches: int = 0
    n_inliers: int = 0
    reason: str = ""


def failed_pair(reason: str, n_matches: int = 0) -> PairMotion:
    return PairMotion(params=motion.IDENTITY.copy(), ok=False, n_matches=n_matches, reason=reason)


@dataclass
class MotionTrack:
    """Pair motions of a whole video.

    Attributes
    ----------
    params : (N-1, 4) motions; failed pairs are bridged (see :func:`bridge_failures`).
    ok : (N-1,) bool, which pairs were estimated.
    n_inliers : (N-1,) int.
    width, height : frame size of the video (pixels).
    """

    params: np.ndarray
    ok: np.ndarray
    n_inliers: np.ndarray
    width: int
    height: int

    @property
    def n_frames(self) -> int:
        return len(self.params) + 1

    @property
    def n_failed(self) -> int:
        return int((~self.ok).sum())


def bridge_failures(params: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Replace failed pair motions by linear interpolation of their valid neighbours.

    Camera motion is continuous, so a gap is best filled from both sides; with no valid
    pair at all the motion is the identity. Works in additive coordinates.
    """
    params = np.asarray(params, dtype=np.float64).reshape(-1, 4)
    ok = np.asarray(ok, dtype=bool)
    if ok.all() or len(params) == 0:
        return params.copy()
    if not ok.any():
        return np.tile(motion.IDENTITY, (len(params), 1))
    add = motion.to_additive(np.where(ok[:, None], params, motion.IDENTITY))
    idx = np.arange(len(params))
    for col in range(4):
        add[~ok, col] = np.interp(idx[~ok], idx[ok], add[ok, col])
    return motion.from_additive(add)


def prepare_pair(estimator, prev_state, curr_state) -> None:
    """The estimator's optional per-pair work ahead of ``estimate`` (nothing if it has none)."""
    work = getattr(estimator, "prepare_pair", None)
    if work is not None and prev_state is not None:
        work(prev_state, curr_state)


def take_revisions(estimator) -> list[tuple[int, PairMotion]]:
    """The estimator's revised pair motions since it was last asked, ``(back, motion)``
    (``back`` pairs before the one it estimated last); none if it makes none."""
    take = getattr(estimator, "take_revisions", None)
    return take() if take is not None else []


def estimate_motion(frames: Iterable[np.ndarray], estimator, *,
                    on_frame: Callable[[int], None] | None = None,
                    frame_size: tuple[int, int] | None = None) -> MotionTrack:
    """Run an estimator over a stream of BGR frames (each frame prepared once).

    Parameters
    ----------
    frames : iterable of (H, W, 3) uint8 BGR frames; consumed once, streaming.
    estimator : object with ``prepare`` / ``estimate`` (see module docstring).
    on_frame : called with the frame index after each frame (progress bars).
    frame_size : (width, height) of the video when ``frames`` are downscaled copies
        (motion parameters are resolution-independent; the track records the video's size).

    Returns
    -------
    MotionTrack with N-1 pairs (N = number of frames; an empty track for N < 2).
    """
    def prepared():
        previous = None
        for frame in frames:
            state = estimator.prepare(frame)
            prepare_pair(estimator, previous, state)
            previous = state
            yield frame.shape[:2], state

    results: list[PairMotion] = []
    prev_state = None
    width = height = 0
    # prepare() (decode, grayscale, features) and prepare_pair() run ahead in a thread; estimate() here.
    for i, ((height, width), state) in enumerate(prefetch(prepared(), depth=4)):
        if prev_state is not None:
            results.append(estimator.estimate(prev_state, state))
            for back, revised in take_revisions(estimator):
                if back < len(results):
                    results[-1 - back] = revised
        prev_state = state
        if on_frame is not None:
            on_frame(i)
    raw = np.array([r.params for r in results]).reshape(-1, 4)
    ok = np.array([r.ok for r in results], dtype=bool)
    if frame_size is not None:
        width, height = frame_size
    return MotionTrack(params=bridge_failures(raw, ok), ok=ok,
                       n_inliers=np.array([r.n_inliers for r in results], dtype=int),
                       width=width, height=height)


