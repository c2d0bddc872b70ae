"""The rolling-shutter side of the streaming pass: detect the readout, then rectify every row.

A phone, action cam or dashcam reads its rows one after another, so under shake each frame
wobbles (:mod:`pipeline.estimation.rolling_shutter`, [rolling-shutter.md]). The pass works
the same on every clip until the clip says otherwise:

1. for the first :data:`WARMUP` pairs, the row-band motions of each pair are measured from
   the estimator's own tracking images (:meth:`ShutterCorrection.add`; ~2 ms a pair);
2. then the clip's readout is estimated once (it is the camera's). Below
   :data:`MIN_READOUT_S` (a global shutter, or too little to see) nothing more is measured
   and the output is exactly the one without this module;
3. otherwise the band motions of every pair are kept, the planner follows the motions
   between the frames' mid-exposure instants (a global similarity of a rolling pair is
   biased), and each frame is warped row by row: each row rectified to its frame's
   mid-exposure, then the plan's correction and crop (:mod:`pipeline.stabilizer.rs_warp`).

The per-row warp needs the camera path around each frame at sub-frame times, fitted over
the whole clip: it applies where the plan is the whole clip's (a file whose frames fit the
buffer, ``--lookahead auto`` or ``clip``). With a bounded lookahead (live, long files) the
readout is still reported, and the frames are warped by their similarity as before.
"""

from __future__ import annotations

import numpy as np

from pipeline.estimation import rolling_shutter as rs
from pipeline.estimation.protocol import MotionTrack
from pipeline.stabilizer import rs_warp

__all__ = ["ShutterCorrection", "WARMUP", "MIN_READOUT_S", "parse_readout"]

#: Pairs measured before the readout is estimated (2 s at 30 fps).
WARMUP = 60
#: Fewer pairs than this (a very short clip) estimate no readout at all.
MIN_PAIRS = 20
#: A readout below this (seconds) is treated as a global shutter: the output is unchanged.
MIN_READOUT_S = 0.003


def parse_readout(value) -> float | None:
    """``--rolling-shutter``: ``"auto"`` (None: estimate it), ``"off"`` (0) or a readout in ms."""
    text = str(value).strip().lower()
    if text == "auto":
        return None
    if text in ("off", "none", "0"):
        return 0.0
    try:
        ms = float(text)
    except ValueError:
        ms = -1.0
    if not (0.0 <= ms <= 100.0):
        raise ValueError(f"rolling shutter must be 'auto', 'off' or a readout in ms (0-100), got {value!r}")
    return ms / 1000.0


class ShutterCorrection:
    """Band motions as the pairs arrive, the readout, and the per-row corrections.

    Parameters
    ----------
    width, height : the video's frame size (px).
    fps : its frame rate (the readout is in seconds; the path in frame intervals).
    readout_s : a known readout in seconds (0: off), or None to estimate it.
    """

    def __init__(self, width: int, height: int, fps: float, *, readout_s: float | None = None):
        self.width, self.height, self.fps = int(width), int(height), float(fps) or 30.0
        # the state holds the readout (a fraction of the frame interval): given, or estimated
        # once WARMUP pairs are in
        self.state = rs.RollingShutterState(warmup=WARMUP,
                                            readout=None if readout_s is None else float(readout_s) * self.fps)
        self._path = None
        self._matrices: np.ndarray | None = None
        self._rows: np.ndarray | None = None

    @property
    def readout_s(self) -> float | None:
        """The clip's readout in seconds (None until it is known)."""
        r = self.state.readout
        return None if r is None else r / self.fps

    @property
    def measuring(self) -> bool:
        """Whether the next pair's band motions are still wanted."""
        r = self.readout_s
        return r is None or r >= MIN_READOUT_S

    def add(self, estimator, prev_state, curr_state, pair) -> None:
        """Record pair ``(prev, curr)``'s band motions (or nothing once they no longer matter)."""
        if not self.measuring:
            return
        inputs = getattr(estimator, "band_inputs", None)
        if inputs is None:  # an estimator without tracking images: no rolling-shutter model
            self.state = rs.RollingShutterState(readout=0.0)
            return
        images = inputs(prev_state, curr_state)
        self.state.add_pair(*images[:3], pair.params, ok=bool(pair.ok), decluttered=images[3])

    @property
    def active(self) -> bool:
        """Whether the clip has a readout worth correcting; a clip shorter than the warm-up
        but of at least MIN_PAIRS pairs is decided on what it has."""
        if self.state.readout is None and len(self.state.bands) >= MIN_PAIRS:
            self.state.warmup = len(self.state.bands)
        r = self.readout_s
        return r is not None and r >= MIN_READOUT_S

    def plan_track(self, track: MotionTrack) -> MotionTrack:
        """The motions the whole-clip plan follows: between mid-exposure instants when active."""
        if not self.active or len(self.state.bands) != len(track.params):
            return track
        self._path = self.state.path()
        return rs.mid_exposure_track(self._path, track, self.state.bands)

    def plan_corrections(self, plan) -> None:
        """Per-row corrections of every frame of a whole-clip ``plan`` (after :meth:`plan_track`)."""
        if self._path is None:
            return
        crops = plan.crops if plan.crops is not None else plan.crop
        self._matrices, self._rows = rs_warp.plan_corrections(self._path, plan.delta, crops, self.width, self.height)

    @property
    def corrected(self) -> bool:
        """Whether frames are warped row by row (a readout found and a whole-clip plan)."""
        return self._matrices is not None

    @property
    def row_corrections(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``((N, K, 2, 3) input -> output maps, (K,) their input rows)`` once corrected, else None."""
        return None if self._matrices is None else (self._matrices, self._rows)

    def warp(self, frame: int, planes: np.ndarray) -> np.ndarray | None:
        """Frame ``frame``'s planes warped row by row, or None when its similarity warp applies."""
        if self._matrices is None or frame >= len(self._matrices):
            return None
        return rs_warp.warp_planes_rolling(planes, self._matrices[frame], self._rows)
