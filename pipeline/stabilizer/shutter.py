"""The rolling-shutter side of the streaming pass: detect the readout, then rectify every row.

A phone, action cam or dashcam reads its rows one after another, so under shake each frame
wobbles (:mod:`pipeline.estimation.rolling_shutter`, [rolling-shutter.md]). The pass works
the same on every clip until the clip says otherwise:

1. for the first :data:`WARMUP` pairs, the row-band motions of each pair are fitted to the
   tracks the estimator's refinement made (:meth:`ShutterCorrection.add`);
2. then the clip's readout is estimated once (it is the camera's). Below
   :data:`MIN_READOUT_S` (a global shutter), or when the wobble it would undo is under
   :data:`MIN_WOBBLE_PX` (too little to see), nothing more is measured and the output is
   exactly the one without this module;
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
from pipeline.stabilizer.options import MIN_CROP_RATIO

__all__ = ["ShutterCorrection", "WARMUP", "MIN_READOUT_S", "MIN_WOBBLE_PX", "parse_readout"]

#: Pairs measured before the readout is estimated (2 s at 30 fps).
WARMUP = 60
#: Fewer pairs than this (a very short clip) estimate no readout at all.
MIN_PAIRS = 20
#: A readout below this (seconds) is treated as a global shutter: the output is unchanged.
MIN_READOUT_S = 0.003
#: An estimated readout is corrected only where the wobble it would undo
#: (:func:`pipeline.estimation.rolling_shutter.predicted_wobble_px` over the warm-up, RMS px
#: of the 480-px tracking image) is at least this. Below it a per-row warp risks more than it
#: can show. Measured: 0.16 and 0.49 px on the two real phone clips where a readout was found
#: (01, 05: 15 and 16 ms), and the SIFT metric (which sees each frame's global motion, not
#: the wobble) read 05 shakier corrected (residual shake 0.506 px against 0.503, stability
#: 0.948 against 0.959); 0.64-0.77 px on the yardstick's 15 ms readouts and 1.07-1.46 px at
#: 30 ms, in every weather. The floor sits between the two, about 12 % from each.
MIN_WOBBLE_PX = 0.55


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
        self._given = readout_s is not None  # a known readout is corrected whatever its wobble
        self._wobble: float | None = None
        self._path = None
        self._matrices: np.ndarray | None = None
        self._rows: np.ndarray | None = None

    @property
    def readout_s(self) -> float | None:
        """The clip's readout in seconds (None until it is known)."""
        r = self.state.readout
        return None if r is None else r / self.fps

    @property
    def wobble_px(self) -> float | None:
        """The wobble the estimated readout would undo (RMS tracking px; None until known or
        when the readout was given)."""
        if self._wobble is None and self.state.estimate is not None and self.readout_s is not None:
            self._wobble = rs.predicted_wobble_px(self.state.estimate.path, self.state.bands)
        return self._wobble

    def _worth_correcting(self) -> bool | None:
        """None while the readout is unknown; then whether the rows are to be rectified."""
        r = self.readout_s
        if r is None:
            return None
        if r < MIN_READOUT_S:
            return False
        return self._given or self.wobble_px >= MIN_WOBBLE_PX

    @property
    def measuring(self) -> bool:
        """Whether the next pair's band motions are still wanted."""
        return self._worth_correcting() is not False

    def add(self, estimator, prev_state, curr_state, pair) -> None:
        """Record pair ``(prev, curr)``'s band motions (or nothing once they no longer matter),
        from the tracks the estimator's refinement made (no second tracking pass)."""
        if not self.measuring:
            return
        tracks = getattr(estimator, "band_tracks", None)
        if tracks is None:  # an estimator without tracks: no rolling-shutter model
            self.state = rs.RollingShutterState(readout=0.0)
            return
        made = tracks(prev_state, curr_state)
        if made is None:
            self.state.bands.append(None)
            return
        self.state.add_tracks(*made, pair.params, ok=bool(pair.ok))

    @property
    def active(self) -> bool:
        """Whether the clip has a readout worth correcting; a clip shorter than the warm-up
        but of at least MIN_PAIRS pairs is decided on what it has."""
        if self.state.readout is None and len(self.state.bands) >= MIN_PAIRS:
            self.state.warmup = len(self.state.bands)
        return self._worth_correcting() is True

    def plan_track(self, track: MotionTrack) -> MotionTrack:
        """The motions the whole-clip plan follows: between mid-exposure instants when active."""
        if not self.active or len(self.state.bands) != len(track.params):
            return track
        self._path = self.state.path()
        return rs.mid_exposure_track(self._path, track, self.state.bands)

    def plan_corrections(self, plan) -> float | None:
        """Per-row corrections of every frame of a whole-clip ``plan`` (after :meth:`plan_track`).

        Returns None, or a smaller crop ratio to plan the clip again with (then call this
        again with that plan): the plan keeps the window inside each frame's corrected
        input, and the rows' rectification moves rows by up to a few pixels more, so some
        frame would show a border (measured: 1 % of the frames at a 15 ms readout on the
        yardstick). The window then shrinks by the largest such movement on each side
        (:func:`pipeline.stabilizer.rs_warp.rectification_margin`), as offline.
        """
        if self._path is None:
            return None
        crops = plan.crops if plan.crops is not None else plan.crop
        self._matrices, self._rows = rs_warp.plan_corrections(self._path, plan.delta, crops, self.width, self.height)
        if not any(rs_warp.border_rows(m, self._rows, self.width, self.height) for m in self._matrices):
            return None
        margin = rs_warp.rectification_margin(self._path, len(self._matrices), self.width, self.height)
        tighter = max(MIN_CROP_RATIO, float(plan.crop) - 2.0 * margin / min(self.width, self.height))
        return tighter if tighter < float(plan.crop) else None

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
