"""Planning as the motions arrive: a rolling window with bounded lookahead.

:class:`RollingPlanner` takes the pair motions one by one (with the appearance similarity
that finds shot cuts) and decides each frame's correction once the next ``lookahead``
frames are known, so a frame can be warped and written while later ones are still being
decoded: the stabilizer's single pass, and its live mode.

Each time ``step`` more frames are known it plans a window, with the same pieces as the
whole-clip plan (:func:`pipeline.stabilizer.plan.plan_stabilization`):

- shot cuts from the similarity, each decided once enough pairs around it are known and
  never changed after; failed pairs bridged inside their shot, from both sides;
- the smoother's target path over the last ``history`` frames and the lookahead (a shot
  that started later starts there), the Savitzky-Golay window widened past the lookahead
  where frames would otherwise be decided at its half (:func:`rolling_options`);
- the planner (:func:`pipeline.stabilizer.planner.plan_path`) from the last frames already
  decided (held: the path continues with its value, velocity and acceleration) to the
  newest, inside the crop window;
- frames at least ``lookahead`` behind the newest are decided: their path, correction and
  output matrix are final.

Whether the zoom is smoothed is decided on the first window. So is the crop (``"auto"``:
the knee of the shake-vs-crop curve of the frames seen so far), but the first seconds of a
clip may be calmer than what follows: when a later window's planned path leaks clearly
more shake than its target (the window binds), the knee is looked for again on the recent
frames, and a tighter crop is reached by a slow zoom-in (:data:`CROP_RAMP_PER_S`), never
a jump; the crop never widens again.
With ``lookahead=None`` nothing is decided before the end and the plan is exactly the
whole-clip plan. Memory is that of the window: the per-frame numbers (a few floats each)
are kept for the run's record, frames are not held here at all.
"""

from __future__ import annotations

import numpy as np

from pipeline.core import geometry, motion
from pipeline.estimation.protocol import MotionTrack, PairMotion
from pipeline.stabilizer import planner, warp
from pipeline.stabilizer.cuts import NEIGHBOURHOOD, find_cuts
from pipeline.stabilizer.plan import (
    DEFAULT_MIN_CROP,
    DEFAULT_SMOOTHING,
    STABILIZE_ZOOM,
    StabilizationPlan,
    _shot_params,
    _target_layers,
    check_crop_ratio,
    check_zoom_option,
    parse_crop,
    plan_stabilization,
    zoom_is_shake,
)
from pipeline.stabilizer.smoothing import SAVGOL_WINDOW, SMOOTHERS

#: Frames of smoothing context kept before the first undecided frame: twice the paper's
#: Savitzky-Golay window (51), so the target there is the whole-clip target's.
DEFAULT_HISTORY = 100
#: Frames the planner holds fixed at the start of each window (continuity).
HEAD = 3
#: A pair whose frames look less alike than this, wherever one is put over the other
#: (:func:`pipeline.stabilizer.cuts.pair_similarity`), has no motion to measure: pure noise
#: scores 0.07-0.16, a hard cut 0.20-0.39, pairs within a shot of the real clips 0.57 and more
#: (night, rain, fast pans). Its estimate is dropped and bridged like a failed pair.
INCOHERENT_SIMILARITY = 0.3
#: How fast an adapting crop tightens (ratio per second of video): 0.06 s^-1 is a 6 % zoom-in
#: over a second, still read as a camera move, not a jump. With RECHECK_EVERY_S, measured on
#: the 15 real clips' tracks (the planner replayed, predicted residual shake against the
#: whole-clip plan's): at a 1 s lookahead mean 1.26 -> 1.13x, worst 3.49 -> 2.03x; at 2 s
#: 1.04 -> 1.02x, worst 1.51 -> 1.41x; at 0.5 s 2.39 -> 2.05x (0.03 s^-1 and once a second before).
CROP_RAMP_PER_S = 0.06
#: A window whose planned path's felt shake exceeds its target's by this factor looks for
#: the knee again (:func:`pipeline.stabilizer.planner.choose_crop`), at most every
#: RECHECK_EVERY_S seconds of video.
RECHECK_FACTOR = 1.0 + planner.KNEE_TOLERANCE
RECHECK_EVERY_S = 0.5
#: A new knee tightens the crop only when it is at least this much below the current one.
CROP_HYSTERESIS = 0.005
#: A frame is decided with ``lookahead - step + 1`` to ``lookahead`` frames after it known.
#: Where that span reaches the Savitzky-Golay window's half (``envelope_savgol``), some frames
#: were decided by the polynomial fitted to the window's newest samples and some by the
#: centred kernel, and each switch was a step the output shook with: the paper's 51 frames
#: at a 1 s lookahead (30 frames at 30 fps). There the window is widened so that its half
#: exceeds the lookahead by this many frames, and every frame is decided on the end fit.
#: Measured on the 15 real clips' tracks (``RollingPlanner`` replayed, residual shake of the
#: planned output): at 1 s the median ratio to the whole-clip plan fell from 1.16 to 1.00
#: (mean 1.08 -> 1.04); the gain starts at a half of lookahead + 2 frames and is flat beyond.
#: A longer lookahead decides every frame on the centred kernel, as the whole-clip plan
#: does, and keeps the window (a long file planned with the buffer as its lookahead).
ROLLING_WINDOW_MARGIN = 5
#: Frames on either side of the window's half within which a decided frame counts as at the
#: switch (the measured onset: a half of lookahead + 2).
SWITCH_MARGIN = 2


def rolling_options(smoothing: str, options: dict, lookahead: int, step: int) -> dict:
    """The smoother's options for rolling windows of ``lookahead`` frames decided ``step`` at a
    time: ``envelope_savgol``'s window widened to ``2 * (lookahead + ROLLING_WINDOW_MARGIN) + 1``
    when the frames would be decided at its half (:data:`ROLLING_WINDOW_MARGIN`); otherwise,
    and for any other smoother, the options unchanged."""
    if smoothing != "envelope_savgol":
        return dict(options)
    window, lookahead = int(options.get("window", SAVGOL_WINDOW)), int(lookahead)
    if lookahead - int(step) + 1 > window // 2 + SWITCH_MARGIN:
        return dict(options)  # every frame decided on the centred kernel, as the whole clip's
    return {**options, "window": max(window, 2 * (lookahead + ROLLING_WINDOW_MARGIN) + 1)}


def default_step(lookahead: int) -> int:
    """Frames decided per window: a quarter of the lookahead (at least 1, at most 16)."""
    return int(np.clip(lookahead // 4, 1, 16))


class RollingPlanner:
    """Per-frame corrections of a stream of pair motions, decided ``lookahead`` frames late.

    Parameters
    ----------
    width, height : frame size in pixels.
    lookahead : frames that may follow a frame before it is decided (None: the whole clip,
        exactly :func:`~pipeline.stabilizer.plan.plan_stabilization`): no frame waits for
        more, and each is decided with at least ``lookahead - step + 1`` frames after it known.
    smoothing, smoothing_options, crop, min_crop, stabilize_zoom : as
        :func:`~pipeline.stabilizer.plan.plan_stabilization`.
    history : frames of smoothing context before the first undecided frame.
    step : frames decided per window (default :func:`default_step`).
    warmup : frames known before the first decision (at least ``lookahead``): the crop and
        the zoom choice are made on them, so a longer warm-up sees more of the clip's shake.
    fps : frames per second (the pace of an adapting crop's zoom-in, and of its checks).
    cap : with ``lookahead=None``, the most frames to wait for: a clip longer than that is
        planned from then on with ``lookahead=cap`` (the caller's buffer stays bounded when
        a header under-counts the frames).
    """

    def __init__(self, width: int, height: int, *, lookahead: int | None, smoothing: str = DEFAULT_SMOOTHING,
                 smoothing_options: dict | None = None, crop: str | float = "auto",
                 min_crop: float = DEFAULT_MIN_CROP, stabilize_zoom: bool | str = STABILIZE_ZOOM,
                 history: int = DEFAULT_HISTORY, step: int | None = None, warmup: int = 0, fps: float = 30.0,
                 cap: int | None = None, shutter=None):
        if smoothing not in SMOOTHERS:
            raise ValueError(f"unknown smoothing {smoothing!r}")
        if lookahead is not None and int(lookahead) < 1:
            raise ValueError(f"lookahead must be at least 1 frame, got {lookahead}")
        self.width, self.height = int(width), int(height)
        self.lookahead = None if lookahead is None else int(lookahead)
        self.smoothing, self.options = smoothing, dict(smoothing_options or {})
        self.crop_option, self.min_crop = parse_crop(crop), check_crop_ratio(min_crop, "min_crop")
        self.zoom_option = check_zoom_option(stabilize_zoom)
        self.history = int(history)
        self.step = default_step(self.lookahead) if step is None and self.lookahead else int(step or 1)
        self.warmup = max(int(warmup), self.lookahead or 0)
        self.cap = None if cap is None else max(2, int(cap))
        self.fps = float(fps) if fps and fps > 0 else 30.0
        # a stabilizer.shutter.ShutterCorrection: a whole-clip plan follows its mid-exposure motions
        self.shutter = shutter
        self._crops = np.zeros(0)      # decided crop ratio of frames [0, decided)
        self._last_check = 0
        self._params: list[np.ndarray] = []
        self._ok: list[bool] = []
        self._inliers: list[int] = []
        self._similarity: list[float] = []
        self._cuts = np.zeros(0, dtype=bool)  # decided cut flags of pairs [0, len)
        self._raw = np.zeros((1, 4))          # decided raw path of frames [0, decided)
        self._path = np.zeros((0, 4))
        self._alpha = np.zeros(0)
        self._layers: dict[str, np.ndarray] = {}
        self._matrices = np.zeros((0, 2, 3))
        self.crop: float | None = None
        self.zoom: bool | None = None
        self.crop_curve: list[tuple[float, float]] = []
        self.crop_changes: list[tuple[int, float]] = []  # (frame, new crop) when an adapting crop tightened
        self.repaired = 0
        self._plan: StabilizationPlan | None = None
        self._pair_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._cut_cache: tuple = (None, None)

    @property
    def window_options(self) -> dict:
        """The smoother's options in the rolling windows (:func:`rolling_options`); the whole
        clip's plan uses ``smoothing_options`` as given."""
        if self.lookahead is None:
            return dict(self.options)
        return rolling_options(self.smoothing, self.options, self.lookahead, self.step)

    # -- input ---------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        """Frames known so far (one more than the pairs)."""
        return len(self._params) + 1

    @property
    def decided(self) -> int:
        """Frames whose correction is final (``[0, decided)``)."""
        return len(self._matrices)

    def add(self, pair: PairMotion, similarity: float = 1.0) -> range:
        """The next pair motion (frame ``n_frames - 1`` -> ``n_frames``); returns the frames
        decided by it (often none)."""
        self._params.append(np.zeros(4))
        self._ok.append(False)
        self._inliers.append(0)
        self._similarity.append(float(similarity))
        self._store(len(self._params) - 1, pair)
        if self.lookahead is None:
            if self.cap is None or self.n_frames <= self.cap:
                return range(0)
            # longer than the buffer may hold: from here on a rolling plan with that lookahead
            self.lookahead, self.step = self.cap, default_step(self.cap)
        last = self.n_frames - 1
        if last - self.decided < self.lookahead or (self.decided == 0 and last < self.warmup):
            return range(0)
        # the first undecided frame has its lookahead: it and the next step - 1 are decided
        # now (they wait no longer than the lookahead, and see at least lookahead - step + 1)
        return self._decide(min(self.decided + self.step, last + 1) if self.decided else last - self.lookahead + 1)

    def revise(self, k: int, pair: PairMotion) -> bool:
        """Replace pair ``k``'s motion (an estimator's revision), unless frame ``k + 1`` is
        already decided; returns whether it was replaced."""
        if not 0 <= k < len(self._params) or k + 1 < self.decided:
            return False
        self._store(k, pair)
        self._pair_cache.pop(k, None)
        return True

    def _store(self, k: int, pair: PairMotion) -> None:
        """Pair ``k``'s motion; it counts as valid only across a coherent pair of frames."""
        self._params[k] = np.asarray(pair.params, dtype=np.float64).reshape(4)
        self._ok[k] = bool(pair.ok) and self._similarity[k] >= INCOHERENT_SIMILARITY
        self._inliers[k] = int(pair.n_inliers)

    def finish(self) -> range:
        """Decide every frame left (the stream ended); returns them."""
        start = self.decided
        if self.lookahead is None or self.decided == 0:
            self._whole_clip()
        elif self.decided < self.n_frames:
            self._decide(self.n_frames)
        return range(start, self.n_frames)

    def matrix(self, frame: int) -> np.ndarray:
        """The (2, 3) input -> output pixel map of a decided frame."""
        return self._matrices[frame]

    def correction(self, frame: int) -> np.ndarray:
        """The (2, 3) map of a decided frame without the crop's zoom (full-frame output)."""
        if self._plan is not None:
            crops = self._plan.crops
            ratio = float(crops[frame]) if crops is not None else float(self._plan.crop)
        else:
            ratio = float(self._crops[frame])
        full = geometry.homogeneous(self._matrices[frame])
        return (np.linalg.inv(warp.crop_matrix(ratio, self.width, self.height)) @ full)[:2]

    def neighbour_maps(self, frame: int, offsets: list[int]) -> list[tuple[int, np.ndarray]]:
        """``(j, 3x3 map of frame j's pixels to frame's)`` for each ``frame + offset`` known,
        in ``offsets``' order, leaving out any reached only across a shot cut or a failed pair."""
        n = self.n_frames
        if self._plan is not None and self._plan.cuts is not None and len(self._plan.cuts) == n - 1:
            cuts = np.asarray(self._plan.cuts, dtype=bool)
        else:
            key = (n, len(self._cuts))
            if self._cut_cache[0] != key:
                self._cut_cache = (key, self._window_cuts())
            cuts = self._cut_cache[1]
        reach = {frame: np.eye(3)}  # j -> map of frame j to frame, grown outward on each side
        for side in (-1, 1):
            m, j = np.eye(3), frame
            for _ in range(max((off * side for off in offsets), default=0)):
                k = j - 1 if side < 0 else j  # the pair between j and its next frame outward
                if not 0 <= k < n - 1 or not self._ok[k] or cuts[k]:
                    break  # the end of the clip, a failed pair or a shot cut: no further
                forward, inverse = self._pair_matrix(k)
                m = m @ forward if side < 0 else m @ inverse
                j += side
                reach[j] = m
        return [(frame + off, reach[frame + off]) for off in offsets if off and frame + off in reach]

    def _pair_matrix(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Pair ``k``'s 3x3 map (frame k -> k + 1) and its inverse, cached."""
        cached = self._pair_cache.get(k)
        if cached is None:
            m = geometry.homogeneous(motion.params_to_matrix(self._params[k], self.width, self.height))
            cached = (m, np.linalg.inv(m))
            self._pair_cache[k] = cached
            self._pair_cache.pop(k - 64, None)  # neighbours reach at most a few dozen frames back
        return cached

    # -- the whole clip at once ----------------------------------------------------------------
    def track(self) -> MotionTrack:
        """The motions so far, failed pairs bridged over the whole clip (the run's record)."""
        from pipeline.estimation.protocol import bridge_failures

        raw = np.array(self._params).reshape(-1, 4)
        ok = np.array(self._ok, dtype=bool)
        return MotionTrack(params=bridge_failures(raw, ok), ok=ok, n_inliers=np.array(self._inliers, dtype=int),
                           width=self.width, height=self.height)

    def _whole_clip(self) -> None:
        sim = np.array(self._similarity)
        track = self.track() if self.shutter is None else self.shutter.plan_track(self.track())
        def planned(crop):
            return plan_stabilization(track, smoothing=self.smoothing, crop=crop, min_crop=self.min_crop,
                                      smoothing_options=self.options, similarity=sim, stabilize_zoom=self.zoom_option)

        plan = planned(self.crop_option)
        tighter = self.shutter.plan_corrections(plan) if self.shutter is not None else None
        if tighter is not None:  # the rows' rectification would show a border: a smaller window
            plan = planned(tighter)
            self.shutter.plan_corrections(plan)
        self._plan = plan
        self._matrices = plan.matrices
        self.crop, self.zoom, self.crop_curve = plan.crop, plan.zoom_stabilized, plan.crop_curve

    def plan(self) -> StabilizationPlan:
        """The record of what was decided (after :meth:`finish`): paths, corrections, crop, layers."""
        if self._plan is not None:
            return self._plan
        raw, path = self._raw[:self.decided], self._path
        delta = path - raw
        varies = len(self._crops) and not np.all(self._crops == self._crops[0])
        return StabilizationPlan(raw_path=raw, smooth_path=path, delta=delta, alpha=self._alpha,
                                 crop=float(self._crops.min()) if len(self._crops) else float(self.crop),
                                 crops=self._crops.copy() if varies else None,
                                 matrices=self._matrices, cuts=self._cuts[:max(self.decided - 1, 0)],
                                 smoothing=self.smoothing, smoothing_options=self.window_options,
                                 layers={k: v[:self.decided] for k, v in self._layers.items()},
                                 crop_curve=self.crop_curve, similarity=np.array(self._similarity),
                                 repaired_frames=self.repaired, zoom_stabilized=bool(self.zoom))

    # -- one window ----------------------------------------------------------------------------
    def _decide(self, until: int) -> range:
        """Plan the window ending at the newest frame and decide frames ``[decided, until)``."""
        c, n = self.decided, self.n_frames
        self._settle_cuts(final=until >= n)
        cuts = self._window_cuts()  # (n - 1,) decided + provisional
        shot_start = int(np.flatnonzero(cuts[:c])[-1]) + 1 if c and cuts[:c].any() else 0
        s = max(shot_start, c - self.history, 0)
        sub_cuts = cuts[s:n - 1]
        pairs = MotionTrack(params=np.array(self._params[s:n - 1]).reshape(-1, 4),
                            ok=np.array(self._ok[s:n - 1], dtype=bool), n_inliers=np.zeros(n - 1 - s, dtype=int),
                            width=self.width, height=self.height)
        params = _shot_params(pairs, sub_cuts)
        raw = self._window_raw(s, c, params)
        first = self.crop is None
        if first:  # the first window decides the crop and the zoom for the whole stream
            self._first_decisions(raw, sub_cuts)
            self._last_check = n
        layers, target = self._targets(raw, sub_cuts)
        crops = self._window_crops(s, c, len(raw))
        path, alpha = self._plan_window(raw, target, crops, sub_cuts, s, c)
        if not first and self._should_recheck(raw, target, path, crops, s, c, n):
            self._recheck(raw, target, sub_cuts, n)
        self._commit(s, c, until, raw, path, alpha, layers, crops)
        return range(c, until)

    def _plan_window(self, raw, target, crops, cuts, s: int, c: int) -> tuple[np.ndarray, np.ndarray]:
        path = np.empty_like(raw)
        alpha = np.ones(len(raw))
        for a, b in _shots(cuts, len(raw)):
            lo = max(a, c - s - HEAD) if a < c - s else a  # decided frames before c: only the last few
            head = self._path[s + lo:c] if lo < c - s else None
            sol = planner.plan_path(raw[lo:b], None if target is None else target[lo:b], crops[lo:b], self.width,
                                    self.height, weights=self._weights, head=head)
            path[lo:b], alpha[lo:b] = sol.path, sol.alpha
            self.repaired += sol.repaired
        return path, alpha

    def _window_crops(self, s: int, c: int, n_window: int) -> np.ndarray:
        """Crop ratio of each window frame: the decided ones as they were, then a ramp from the
        last decided ratio down to the current :attr:`crop` at :data:`CROP_RAMP_PER_S`."""
        crops = np.empty(n_window)
        known = c - s
        crops[:known] = self._crops[s:c]
        start = self._crops[c - 1] if c else self.crop
        ramp = start - CROP_RAMP_PER_S / self.fps * np.arange(1, n_window - known + 1)
        crops[known:] = np.maximum(ramp, self.crop)
        return crops

    def _should_recheck(self, raw, target, path, crops, s: int, c: int, n: int) -> bool:
        """Whether this window's planned path leaks clearly more shake than its target (the
        crop binds), and RECHECK_EVERY_S has passed since the last look for the knee."""
        if self.crop_option != "auto" or target is None or n - self._last_check < RECHECK_EVERY_S * self.fps:
            return False
        if self.crop <= self.min_crop + 1e-9:
            return False
        new = slice(c - s, None)
        r = float(crops[new].mean())
        floor = planner.SHAKE_FLOOR_PX * motion.reference_length(self.width, self.height) / 360.0
        felt = np.hypot(planner.path_shake_px(path[new], r, self.width, self.height), floor)
        goal = np.hypot(planner.path_shake_px(target[new], r, self.width, self.height), floor)
        return bool(felt > RECHECK_FACTOR * goal)

    def _recheck(self, raw, target, cuts, n: int) -> None:
        """The knee on this window's frames; a tighter one becomes the crop to ramp to."""
        self._last_check = n
        chosen, curve = planner.choose_crop(raw, target, _shots(cuts, len(raw)), self.width, self.height,
                                            min_crop=self.min_crop)
        if chosen < self.crop - CROP_HYSTERESIS:
            self.crop = float(chosen)
            self.crop_changes.append((n - 1, self.crop))

    def _settle_cuts(self, final: bool) -> None:
        """Decide the cut flag of every pair with :data:`NEIGHBOURHOOD` pairs known after it."""
        n_pairs = len(self._similarity)
        settle = n_pairs if final else max(n_pairs - NEIGHBOURHOOD, 0)
        if settle <= len(self._cuts):
            return
        lo = max(len(self._cuts) - NEIGHBOURHOOD, 0)
        flags = find_cuts(np.array(self._similarity[lo:n_pairs]))
        self._cuts = np.r_[self._cuts, flags[len(self._cuts) - lo:settle - lo]]

    def _window_cuts(self) -> np.ndarray:
        n_pairs = len(self._similarity)
        if len(self._cuts) >= n_pairs:
            return self._cuts[:n_pairs]
        lo = max(len(self._cuts) - NEIGHBOURHOOD, 0)
        flags = find_cuts(np.array(self._similarity[lo:n_pairs]))
        return np.r_[self._cuts, flags[len(self._cuts) - lo:]]

    def _window_raw(self, s: int, c: int, params: np.ndarray) -> np.ndarray:
        """Raw path of frames ``[s, n)``: the decided part as it was, the rest continued from it."""
        raw = np.empty((len(params) + 1, 4))
        known = c - s  # frames of the window already decided (their raw path is fixed)
        raw[:max(known, 1)] = self._raw[s:s + max(known, 1)]
        start = max(known - 1, 0)
        raw[start + 1:] = raw[start] + np.cumsum(motion.to_additive(params[start:]), axis=0)
        return raw

    def _first_decisions(self, raw: np.ndarray, cuts: np.ndarray) -> None:
        zoom = self.zoom_option
        if self.smoothing == "l1":
            zoom = True
        elif zoom == "auto":
            zoom = zoom_is_shake(raw, self.width, self.height)
        self.zoom = bool(zoom)
        self._weights = None
        if self.smoothing == "l1":
            l1 = self.options.get("weights", (10.0, 1.0, 100.0))
            self._weights = (planner.L1_WEIGHTS[0], *l1)
        if self.crop_option == "auto":
            layers, target = self._targets(raw, cuts)
            self.crop, self.crop_curve = planner.choose_crop(raw, target, _shots(cuts, len(raw)), self.width,
                                                             self.height, min_crop=self.min_crop)
        else:
            self.crop = float(self.crop_option)

    def _targets(self, raw: np.ndarray, cuts: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
        if self.smoothing == "l1":
            return {}, None
        layers = _target_layers(raw, cuts, self.smoothing, self.window_options)
        target = layers.pop("smooth")
        if not self.zoom:
            target[:, 3] = raw[:, 3]
        return {"target": target, **layers}, target

    def _commit(self, s: int, c: int, until: int, raw: np.ndarray, path: np.ndarray, alpha: np.ndarray,
                layers: dict[str, np.ndarray], crops: np.ndarray) -> None:
        new = slice(c - s, until - s)
        self._crops = np.r_[self._crops, crops[new]]
        # Decided raw path: one row beyond the decided frames is carried (the next window starts there).
        self._raw = np.vstack([self._raw[:c], raw[new], raw[until - s:until - s + 1]])
        self._path = np.vstack([self._path, path[new]])
        self._alpha = np.r_[self._alpha, alpha[new]]
        for key, value in layers.items():
            self._layers[key] = np.vstack([self._layers.get(key, np.zeros((0, 4))), value[new]])
        corrections = motion.additive_to_matrix(path[new] - raw[new], self.width, self.height)
        self._matrices = np.concatenate([self._matrices,
                                         warp.output_matrices(corrections, crops[new], self.width, self.height)])


def _shots(cuts: np.ndarray, n_frames: int) -> list[tuple[int, int]]:
    from pipeline.stabilizer.plan import shots

    return shots(cuts, n_frames)
