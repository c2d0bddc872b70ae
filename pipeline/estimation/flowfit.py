"""The default learned estimator: FlowFitNet at low resolution, refined by guided tracks.

Per frame (``prepare``, run in the motion stage's thread as each frame arrives):

- two tracking images of the small grayscale frame the decoder yields (longer side
  ``max_side``): the frame itself, and the frame decluttered (every bright structure
  narrower than ~4 % of the frame opened away: rain and snow,
  :func:`pipeline.estimation.network_input.declutter`); Shi-Tomasi corners of the frame;
- the network image: the same frame at FlowFitNet's input size (shorter side 96), and its
  decluttered version, on which the flow is computed.

A clip whose first frame shows a block codec's grid (:mod:`pipeline.estimation.blocking`)
is tracked on its frames deblocked: the grid's steps are corners that do not move; and its
tracks are weighted by how little of their window the codec froze (copied unchanged from
the frame before).

Per pair (``estimate``):

1. DIS flow between the derained network images, FlowFitNet's learned confidences and its
   closed-form weighted fit -> a coarse, robust motion and a confidence map;
2. :func:`pipeline.estimation.refine.refine_with_tracks`: the corners, started where the
   coarse motion puts them, tracked at the tracking resolution; those that land near the
   prediction give a Huber similarity fit (uniform weights: measured, weighting tracks by
   the learned cells' confidence only added variance). The frame itself is tracked first
   (the most precise in clean, hazy and dark frames); when too few of its tracks agree or
   their fit is loose (particles dragging them, or just noise), the decluttered frame is
   tracked too (its own corners: scene, not flakes); if both fits agree the tighter one
   wins, if they disagree the decluttered one does — in falling snow the only usable one —
   unless it is clearly the worse fit (dark frames). Once a quarter of the recent
   comparisons disagreed, the decluttered frame is tracked first (particles mode). A
   refinement both images agree on is confirmed and final;
3. layer continuity: where the scene has two depth layers moving apart (parallax past a
   car park), the motion of an unconfirmed pair (the wide search's, or one image's) may
   land on either from one pair to the next, and each switch is a jump the stabilizer
   would cancel as shake. When it strays from the previous pair's motion, the corners are
   also tracked from the previous pair's motion; a distinct, well-supported layer found
   there is kept. Confirmed pairs are exempt: in falling snow the layer "kept" that way
   can be the flakes';
4. longer baselines where one frame's tracks are not enough: in falling snow (the
   decluttered frames tracked, the decluttering removes something) the frame two back is
   tracked straight into this one and the pair motion it implies is averaged in
   (:data:`MULTI_FRAME_BASELINES`): over one frame the coherent flakes pull the tracks, and
   the motions read ~3 % short. A noisy pair (the refinement's standard error above
   :data:`NOISY_PAIR_SE_PX`: sensor noise at night, a block codec, rain) averages in the
   frames two and three back the same way (:data:`NOISY_BASELINES`). Only pairs that move
   less than 10 px do;
5. a wide search when the guided tracks are lost (a dark, nearly textureless pair whose
   coarse flow saw nothing): KLT on the tracking images with no prediction, believed when
   the network does not trust its own estimate or when it lands near it;
6. a per-pair confidence: when too little of the frame is trusted (the network's mean
   confidence collapses) and neither the guided tracks nor the wide search hold, the pair
   is reported as failed, so the stabilizer bridges it instead of following a wrong
   motion.

The network runs in numpy (:mod:`pipeline.estimation.flowfit_numpy`) on the exported
weights: no torch import (~1.7 s) and no torch thread pool competing with the decoder (its
default of one spinning thread per core is what made the previous estimator collapse under
contention). A :class:`~pipeline.estimation.model.FlowFitNet` in memory (training, tests)
runs in torch, one thread.
"""

from __future__ import annotations

import os
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.core import geometry, motion
from pipeline.core.errors import SynthstabError
from pipeline.estimation.blocking import BLOCKY, blockiness, deblocked, frozen_fraction, live_weights
from pipeline.estimation.classical import FlowTrackEstimator
from pipeline.estimation.flowfit_numpy import FlowFitWeights, forward, load_inference_weights
from pipeline.estimation.network_input import (
    declutter,
    fit_flow,
    make_input,
    targets_to_params,
    to_network_gray,
)
from pipeline.estimation.protocol import PairMotion, failed_pair
from pipeline.estimation.refine import corner_distance_px, find_corners, refine_with_tracks
from pipeline.estimation.screen_fixed import STILL_PX, ScreenFixedMap, track_past

__all__ = ["FlowFitEstimator", "FlowFitFrame"]

#: A pair whose primary tracks agree less than this with the coarse motion always tries
#: the other tracking image too.
ACCEPT_AGREEMENT = 0.7
#: Two fits closer than this at the frame corners (tracking pixels) are the same motion.
AGREE_PX = 0.5
#: Particles are a property of the clip, not of one pair: both tracking images are compared
#: on the first WARMUP pairs of a sequence and on every CHECK_EVERY-th after, and the image
#: that the recent comparisons trust is tracked first (the other costs a second
#: Lucas-Kanade pass, ~1.2 ms, only when it is compared).
WARMUP, CHECK_EVERY, MEMORY = 6, 8, 8
#: The decluttered frame is tracked first once this fraction of the recent comparisons
#: disagreed: falling snow drags the frame's tracks on some pairs only (measured: 3 of 8
#: comparisons on a coherent-snow clip, 2 px errors on the unchecked pairs in between),
#: and tracking the decluttered frame costs clean frames a few hundredths of a pixel.
PARTICLE_FRACTION = 0.25
#: When the two fits disagree, the decluttered one wins unless it is clearly worse and the
#: frame's fit is not much farther from the coarse motion (at most twice the decluttered
#: fit's distance plus STRAY_PX tracking pixels). Clearly worse: a standard error more than
#: LOOSER times the frame's with fewer than HALF of its tracks agreeing, or more than twice
#: that ratio. Measured on dark or noisy night pairs: 4-11x with 31-41 % agreeing; in
#: coherent snow at most 3.5x with 52-87 % agreeing.
LOOSER, HALF, STRAY_PX = 3.0, 0.5, 1.0
#: A wide-search motion within this distance (tracking pixels, at the frame corners) of a
#: trusted coarse motion is accepted.
WIDE_REACH_PX = 3.0
#: Layer continuity: a refined motion farther than LAYER_PX (tracking pixels, at the frame
#: corners) from the previous pair's is checked by tracking from the previous pair's motion;
#: a layer found there that is LAYER_PX away from the refined one and has at least
#: LAYER_SUPPORT of its agreeing tracks is the one the clip was on, and is kept. Hand shake
#: moves far from the previous pair's motion too, but then tracks started there land
#: elsewhere and support nothing.
LAYER_PX, LAYER_SUPPORT = 3.0, 0.5
#: A refinement that fewer than this fraction of the tracks agree with, of a coarse motion
#: the network does not trust, is checked against the wide search too.
FEW_AGREE = 0.4
#: Pairs of a sequence remembered while the screen-fixed map holds nothing: when it first
#: finds structure fixed to the screen (after its warm-up), they are estimated again past it
#: and handed out as revisions (:meth:`FlowFitEstimator.take_revisions`).
REVISE_PAIRS = 12
#: While the screen-fixed map holds, the fit of the corners off its structure replaces the
#: usual one when its RMS residual is under this fraction of the usual fit's. Measured:
#: always taking it cut the yardstick's lens-drops pair error 0.39 / 0.43 / 0.25 -> 0.06 /
#: 0.12 / 0.15 px but moved real clips whose calm start or misty horizon the map took for
#: fixed (one 150-frame trim 0.33 -> 0.55 px); at 0.6 lens-drops reads 0.07 / 0.13 / 0.16
#: and those clips are as before (0.75: 0.37).
SCENE_TIGHTER = 0.6
#: In falling snow (the decluttered frames tracked), each pair's motion is the mean of its own
#: and of the one that the baseline two frames long implies (the frame before tracked
#: straight into this one, less the previous pair's motion); the loop takes more (3: two
#: and three frames). Coherent flakes and the codec's blocks around them pull one-frame
#: tracks towards the flakes' motion: on the yardstick's snow the pair motions read ~3 %
#: short (slope 0.96-0.97), over two or three frames the flakes have moved farther and the
#: pull nearly goes (slope 0.99-1.00). Three baselines gained 0.01 px more (snow 0.45
#: against 0.46) for twice the extra tracking (~0.9 CPU ms a pair each).
MULTI_FRAME_BASELINES = 2
#: ... and only where the decluttering removes something: at least this fraction of the
#: tracking image's pixels more than CLUTTER_GREY grey levels above their decluttered value
#: (snow and rain on the yardstick 0.26-0.28, real rain 0.18-0.40; a night dashcam whose
#: dark noise sends the estimator into particles mode 0.01, and no flakes pull there).
MULTI_FRAME_MIN_CLUTTER = 0.05
CLUTTER_GREY = 16
#: A longer baseline's implied pair motion farther than this (corner px) from the pair's own
#: is not averaged in: it lost the scene, or the frames changed too much between (1 px let
#: a fast pan in heavy rain through, and its real clip came out shakier).
MULTI_FRAME_AGREE_PX = 0.5
#: Only pairs moving less than this (corner px of the tracking image) take the longer
#: baselines: a scene that moves faster outruns the flakes anyway, and over two or three
#: frames of fast motion (a fast pan in heavy rain: 15 px a frame) blur and parallax cost
#: more than the flakes' pull.
MULTI_FRAME_MAX_PX = 10.0
#: A pair whose refinement leaves a standard error (RMS residual over the square root of
#: the tracks kept) above this is noisy, and takes :data:`NOISY_BASELINES`. Median over the
#: pairs, on the yardstick: clean 0.007-0.012 px, fog 0.02-0.035, rain 0.04-0.10, night
#: 0.04-0.08, night under a block codec 0.10-0.13; on the real clips 0.009-0.03, and
#: 0.05-0.18 on the night, rain and dense-fog drives. Each baseline's error is mostly its
#: own (noise), so averaging them cuts the pair's error; a clean pair gains nothing and
#: pays the tracking (~0.9 CPU ms a baseline).
NOISY_PAIR_SE_PX = 0.04
#: A noisy pair's baselines: its own and those from the frames two and three back. On the
#: yardstick's night under a block codec, residual shake mean (worst) 0.57 (0.75) px with
#: one, 0.49 (0.60) with two, 0.47 (0.54) with three, 0.46 (0.53) with four.
NOISY_BASELINES = 3
#: ... whose implied motions count within this of the pair's own (corner px): noise moves a
#: dark or blocky pair's estimate by up to a pixel (0.5 px kept 0.72 px worst on the block
#: codec's night, 2 px 0.54).
NOISY_AGREE_PX = 2.0


@dataclass
class FlowFitFrame:
    """What ``prepare`` computes once per frame."""

    track: np.ndarray              # (h, w) uint8 tracking image (the frame)
    corners: np.ndarray | None     # (K, 1, 2) float32 corners of ``track``
    net: np.ndarray                # (S, W') uint8 network image
    net_flow: np.ndarray           # (S, W') uint8 decluttered network image (the flow's input)
    raw: np.ndarray | None = None  # a blocky clip's tracking image before deblocking (its frozen blocks)
    _clear: np.ndarray | None = None
    _clear_corners: np.ndarray | None = None
    _has_clear_corners: bool = False
    _clutter: float | None = None
    # the coarse motion of the pair ending here, computed ahead by ``prepare_pair``: the
    # previous frame's state it was computed from, and ``coarse``'s (params, confidence)
    _coarse_from: "FlowFitFrame | None" = None
    _coarse: tuple | None = None

    @property
    def clear(self) -> np.ndarray:
        """The (h, w) uint8 decluttered tracking image, made when first needed (a clean clip
        tracks it on about one pair in eight)."""
        if self._clear is None:
            self._clear = declutter(self.track)
        return self._clear

    def clutter(self) -> float:
        """Fraction of the tracking image's pixels that decluttering lowers by more than
        :data:`CLUTTER_GREY` grey levels (flakes, streaks), computed once."""
        if self._clutter is None:
            lowered = cv2.subtract(self.track, self.clear) > CLUTTER_GREY
            self._clutter = float(np.count_nonzero(lowered)) / self.track.size
        return self._clutter

    def clear_corners(self) -> np.ndarray | None:
        """Corners of the decluttered frame (scene, not flakes), found when first needed."""
        if not self._has_clear_corners:
            self._clear_corners, self._has_clear_corners = find_corners(self.clear), True
        return self._clear_corners


class FlowFitEstimator:
    """FlowFitNet coarse motion + guided track refinement + per-pair confidence.

    Parameters
    ----------
    model : :class:`FlowFitWeights` (numpy inference), or a torch
        :class:`~pipeline.estimation.model.FlowFitNet` (trained, or ``iterations=0`` for the
        Huber baseline).
    max_side : longer side of the tracking image (the decoder's fast path scales to it).
    refine : refine with tracks (False: the coarse FlowFitNet motion alone).
    min_confidence : mean learned confidence below which an unrefined pair is a failure.
    """

    accepts_gray = True

    def __init__(self, model, *, max_side: int = 480, refine: bool = True, min_confidence: float = 0.05,
                 device: str = "cpu", threads: int = 1):
        if isinstance(model, FlowFitWeights):
            self.model, self.size = model, model.input_size
        else:  # a torch FlowFitNet
            import torch

            if threads >= 1:
                torch.set_num_threads(threads)
            self.model, self.device, self.size = model.to(device).eval(), torch.device(device), model.config.input_size
        self.max_side, self.refine = int(max_side), bool(refine)
        self.min_confidence = float(min_confidence)
        self.name = "learned"
        self.last_refinement = None
        self._klt = FlowTrackEstimator(max_side=self.max_side)  # the wide search of lost pairs
        self._checks: deque[bool] = deque(maxlen=MEMORY)  # recent comparisons: did the frame's tracks disagree?
        self._pairs, self._last = 0, None
        self._previous: np.ndarray | None = None  # the last pair motion of this sequence
        self._images: tuple | None = None  # what the last refinement tracked
        self._weights = None  # and the weights of its tracks (a block codec's frozen blocks), or None
        self._tracks: tuple | None = None  # and its tracks (p0, p1)
        self._confirmed = False  # whether both tracking images agreed on the last refinement
        self._screen = ScreenFixedMap()  # structure fixed to the screen (drops on the lens)
        self._unmasked: deque = deque(maxlen=REVISE_PAIRS)  # (prev, curr, motion) estimated with no map
        self._revisions: list[tuple[int, PairMotion]] = []
        self.blocky: bool | None = None  # a block codec's grid in the frames: track them deblocked
        # (first frame, its pair's motion as a 3x3 matrix) of the last pairs that took longer
        # baselines, oldest first (falling snow, noisy pairs: the longer baselines' frames)
        longest = max(MULTI_FRAME_BASELINES, NOISY_BASELINES)
        self._baseline_history: deque[tuple[FlowFitFrame, np.ndarray]] = deque(maxlen=longest - 1)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, **options) -> "FlowFitEstimator":
        """From exported weights (``.npz``: numpy, no torch) or a training checkpoint (``.pt``)."""
        path = str(path)
        if path.endswith(".npz"):
            return cls(load_inference_weights(path), **options)
        from pipeline.estimation.checkpoints import load_model

        model, head, _ = load_model(path)
        if head != "fit":
            raise SynthstabError(f"{path} is a {head!r} network, not FlowFitNet (head 'fit')")
        return cls(model, **options)

    def new_clip(self) -> None:
        """The next frame prepared starts another clip: its block-codec check is made again."""
        self.blocky = None

    def prepare(self, frame: np.ndarray) -> FlowFitFrame:
        gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        h, w = gray.shape
        if max(h, w) > self.max_side:  # BGR input (not the decoder's fast path)
            k = self.max_side / max(h, w)
            gray = cv2.resize(gray, (max(2, round(w * k)), max(2, round(h * k))), interpolation=cv2.INTER_AREA)
        if self.blocky is None:  # decided once, on the clip's first frame (its first keyframe)
            self.blocky = blockiness(gray) >= BLOCKY
        raw = gray if self.blocky else None
        if self.blocky:
            gray = deblocked(gray)
        net = to_network_gray(gray, self.size, full_frame=True)
        return FlowFitFrame(gray, find_corners(gray) if self.refine else None, net, declutter(net), raw)

    def prepare_pair(self, prev: FlowFitFrame, curr: FlowFitFrame) -> None:
        """The pair's work that needs no sequence state (DIS flow, FlowFitNet), done ahead.

        The streaming pass calls it as each frame arrives, before the pair's
        :meth:`estimate`, which uses the result.
        """
        curr._coarse_from, curr._coarse = prev, self.coarse(prev, curr)

    def band_tracks(self, prev: FlowFitFrame, curr: FlowFitFrame) -> tuple | None:
        """The tracks the refinement of the pair just estimated made, for the rolling-shutter
        model (:func:`pipeline.estimation.rolling_shutter.tracked_band_motions`):
        ``(p0, p1, width, height)``, (M, 2) corners and where they landed in the tracking
        image that the refinement trusted (the frame, or the decluttered frame in falling
        snow); None when the pair was not refined."""
        if self._last is not curr or self._tracks is None:
            return None
        h, w = prev.track.shape
        return (*self._tracks, w, h)

    def coarse(self, prev: FlowFitFrame, curr: FlowFitFrame) -> tuple[np.ndarray, np.ndarray]:
        """FlowFitNet's motion (4,) and confidence map (h, w) of one pair."""
        flow = fit_flow(prev.net_flow, curr.net_flow, decluttered=True)
        x = make_input(prev.net, curr.net, flow)
        if isinstance(self.model, FlowFitWeights):
            out, weights = forward(self.model, x)
        else:
            import torch

            with torch.inference_mode():
                t, wt = self.model(torch.from_numpy(x)[None].to(self.device), return_weights=True)
            out, weights = t[0].double().cpu().numpy(), wt[0].double().cpu().numpy()
        return targets_to_params(out[:2], out[2:]), weights

    def estimate(self, prev: FlowFitFrame, curr: FlowFitFrame) -> PairMotion:
        if prev is not self._last:  # not the continuation of the last pair: a new sequence
            self._checks.clear()
            self._pairs, self._previous, self._images = 0, None, None
            self._baseline_history.clear()
            self._screen.reset()
            self._screen.update(prev.track)
            self._unmasked.clear()
        # this pair's refinement (and the images it tracked) are set by ``_estimate`` when it refines
        self._last, self._tracks, self._images, self.last_refinement = curr, None, None, None
        self._screen.update(curr.track)
        result = self._estimate(prev, curr)
        # a refinement both tracking images agree on is not second-guessed: in falling snow the
        # layer "kept" from the previous motion can be the flakes'
        if result.ok and not self._confirmed and self._previous is not None and self._images is not None:
            result = self._same_layer(result, self._images, self._previous, self._weights)
        result = self._past_the_screen(result, prev, curr)
        result = self._multi_frame(result, prev, curr)
        self._previous = result.params if result.ok else None
        if self._screen.mask is None:
            self._unmasked.append((prev, curr, result))
        elif self._unmasked:  # the map has just found structure fixed to the screen
            self._revise_unmasked()
        return result

    def _multi_frame(self, result: PairMotion, prev: FlowFitFrame, curr: FlowFitFrame) -> PairMotion:
        """``result`` averaged with the pair motions the longer baselines imply: while this
        pair and the ones before it tracked the decluttered frames (falling snow;
        :data:`MULTI_FRAME_BASELINES`), or when its refinement was noisy
        (:data:`NOISY_PAIR_SE_PX`, :data:`NOISY_BASELINES`). Each earlier frame kept is
        tracked straight into ``curr``, in the image kind this pair tracked, from the chained
        motions as prediction; the pair motion it implies (that motion less the chain) counts
        when it lies within the agreement distance of ``result``."""
        # (``_clear``, not ``clear``: a pair that tracked the frame makes no decluttered image here)
        images, ref = self._images, self.last_refinement
        on_clear = result.ok and images is not None and images[0] is prev._clear
        h, w = prev.track.shape
        if (not result.ok or images is None or self._screen.mask is not None
                or corner_distance_px(result.params, motion.IDENTITY, w, h) > MULTI_FRAME_MAX_PX):
            self._baseline_history.clear()
            return result
        if on_clear and MULTI_FRAME_BASELINES >= 2 and curr.clutter() >= MULTI_FRAME_MIN_CLUTTER:
            baselines, agree = MULTI_FRAME_BASELINES, MULTI_FRAME_AGREE_PX
        elif ref is not None and ref.ok and ref.standard_error > NOISY_PAIR_SE_PX and NOISY_BASELINES >= 2:
            # the frames themselves: with nothing decluttering removes, the opened image of a
            # noisy frame only keeps less structure to track
            baselines, agree, on_clear = NOISY_BASELINES, NOISY_AGREE_PX, False
        else:
            self._baseline_history.clear()
            return result
        pair = geometry.homogeneous(motion.params_to_matrix(result.params, w, h))
        estimates, chain = [result.params], np.eye(3)
        target = curr.clear if on_clear else curr.track
        for before, step in list(reversed(self._baseline_history))[:baselines - 1]:  # two back, then three back
            chain = chain @ step
            source, corners = (before.clear, before.clear_corners()) if on_clear else (before.track, before.corners)
            longer = refine_with_tracks(source, target, corners, motion.matrix_to_params((pair @ chain)[:2], w, h),
                                        confidence=_frozen_weights(before, curr))
            if not longer.ok:
                break
            long = geometry.homogeneous(motion.params_to_matrix(longer.params, w, h))
            implied = motion.matrix_to_params((long @ np.linalg.inv(chain))[:2], w, h)
            if corner_distance_px(implied, result.params, w, h) <= agree:
                estimates.append(implied)
        if len(estimates) > 1:
            result = PairMotion(params=np.mean(estimates, axis=0), ok=True, n_matches=result.n_matches,
                                n_inliers=result.n_inliers)
        self._baseline_history.append((prev, geometry.homogeneous(motion.params_to_matrix(result.params, w, h))))
        return result

    def take_revisions(self) -> list[tuple[int, PairMotion]]:
        """Pair motions estimated again since the last call, as ``(back, motion)``: ``back``
        pairs before the one :meth:`estimate` returned last (1: the pair before it). They
        are the pairs of the screen-fixed map's warm-up, tracked past the structure it
        found: before it, drops on the lens held the tracks still (measured on the yardstick
        under fog plus drops: 2.0-2.5 px error on the first ten pairs, ~0.25 px after)."""
        out, self._revisions = self._revisions, []
        return out

    def _revise_unmasked(self) -> None:
        """Track the remembered pairs again past the map's structure: from the scene's own
        motion (:func:`track_past`), with corners off the structure. A pair is revised only
        where that scene motion was found and its first motion sat nearer standing still
        than the revision (as :meth:`_past_the_screen` decides): a map that a calm start
        mistook for fixed structure then changes nothing (a dashcam's pairs are nearly
        still, so the second test alone let poor revisions in)."""
        n = len(self._unmasked)
        for back, (prev, curr, old) in zip(range(n, 0, -1), self._unmasked):
            past = track_past(prev.track, curr.track, self._screen.mask)
            if not past.ok:  # the scene past the structure was not found: nothing to revise with
                continue
            ref = refine_with_tracks(prev.track, curr.track, self._screen.scene_corners(prev.track), past.params,
                                     confidence=_frozen_weights(prev, curr))
            revised = _motion_of(ref) if ref.ok else past
            if not old.ok or self._held_still(old, revised, prev.track.shape):
                self._revisions.append((back, revised))
        self._unmasked.clear()

    @staticmethod
    def _held_still(estimate: PairMotion, scene: PairMotion, shape: tuple[int, int]) -> bool:
        """Whether ``estimate`` differs from the ``scene``'s motion by more than STILL_PX and
        sits nearer standing still than it (the structure fixed to the screen held it)."""
        h, w = shape
        base = estimate.params if estimate.ok else motion.IDENTITY
        to_scene = corner_distance_px(base, scene.params, w, h)
        return to_scene > STILL_PX and corner_distance_px(base, motion.IDENTITY, w, h) < to_scene

    def _past_the_screen(self, result: PairMotion, prev: FlowFitFrame, curr: FlowFitFrame) -> PairMotion:
        """``result``, or the scene's motion tracked past the structure fixed to the screen
        (:mod:`pipeline.estimation.screen_fixed`) when the clip has some and ``result`` sits
        nearer standing still than the scene does: the fixed structure held the tracks.
        Measured on the exact yardstick under fog plus lens drops: pair error 3.8-4.1 px
        (the motions' slope 0.01-0.14) before, 0.35-0.64 px after; no pair changed under the
        conditions without drops, nor on the real clips."""
        mask = self._screen.mask
        if mask is None:
            return result
        past = track_past(prev.track, curr.track, mask)
        if not past.ok:
            return result
        return past if self._held_still(result, past, prev.track.shape) else result

    def _estimate(self, prev: FlowFitFrame, curr: FlowFitFrame) -> PairMotion:
        ahead = curr._coarse if curr._coarse_from is prev else None
        curr._coarse_from = curr._coarse = None  # no chain of states kept alive
        coarse, conf = ahead if ahead is not None else self.coarse(prev, curr)
        if not np.all(np.isfinite(coarse)) or coarse[3] <= 0:
            return failed_pair("network output not finite")
        trust = float(np.mean(conf))
        if not self.refine:
            if trust < self.min_confidence:
                return failed_pair(f"confidence {trust:.3f}")
            return PairMotion(params=coarse, ok=True)
        ref, self._images = self._refine(prev, curr, coarse)
        self.last_refinement, self._tracks = ref, ref.tracks
        # A refinement the other tracking image agrees with is confirmed: few agreeing tracks
        # then mean clutter (snow on the frame), not a lost pair, and the wide search
        # (which would follow coherent snow) is not consulted.
        if ref.ok and (self._confirmed or not (trust < self.min_confidence
                                               and ref.n_agreeing < FEW_AGREE * ref.n_tracks)):
            return _motion_of(ref)
        # Too few tracks agreed with the coarse motion (a dark, nearly textureless frame: a
        # dozen corners, and a coarse flow that saw nothing). A wide search with no
        # prediction (pyramidal KLT + RANSAC) is tried; it is believed when the network
        # does not trust its own estimate, or when it lands near it.
        wide = self._wide_search(prev, curr)
        if ref.ok:  # a few tracks agreed with an estimate the network does not trust
            if wide.ok and wide.n_inliers / max(wide.n_matches, 1) > ref.n_agreeing / max(ref.n_tracks, 1):
                return wide  # the more self-consistent of the two
            return _motion_of(ref)
        if wide.ok:
            h, w = prev.track.shape
            if trust < self.min_confidence or corner_distance_px(wide.params, coarse, w, h) <= WIDE_REACH_PX:
                return wide
        if trust < self.min_confidence:
            return failed_pair(f"confidence {trust:.3f}, {ref.n_agreeing} agreeing tracks", ref.n_tracks)
        return PairMotion(params=coarse, ok=True, n_matches=ref.n_tracks, n_inliers=ref.n_agreeing)

    def _wide_search(self, prev: FlowFitFrame, curr: FlowFitFrame) -> PairMotion:
        """KLT on the tracking images (its own corners; only for pairs the refinement lost)."""
        return self._klt.estimate(self._klt.prepare(prev.track), self._klt.prepare(curr.track))

    @staticmethod
    def _same_layer(result: PairMotion, images: tuple, previous: np.ndarray, live=None) -> PairMotion:
        """``result``, or the layer the previous pair was on when ``result`` switched layers.

        ``images``: the ``(prev, curr, corners)`` the refinement tracked; ``live``: its tracks'
        weights (a block codec's frozen blocks would otherwise be a "layer" standing still).
        """
        prev_img, curr_img, corners = images
        h, w = prev_img.shape
        if corner_distance_px(result.params, previous, w, h) <= LAYER_PX:
            return result
        kept = refine_with_tracks(prev_img, curr_img, corners, previous, confidence=live)
        if (kept.ok and kept.n_agreeing >= LAYER_SUPPORT * result.n_inliers
                and corner_distance_px(kept.params, result.params, w, h) > LAYER_PX):
            return _motion_of(kept)
        return result

    def _tracked(self, track, prev_image: np.ndarray, curr_image: np.ndarray, own):
        """``track`` of the image pair with ``own()`` (its usual corners); while the
        screen-fixed map holds, also with corners found off its structure, and that fit kept
        when it leaves clearly less residual (:data:`SCENE_TIGHTER`): rims the map found that
        held some tracks still. A calm start the map mistook for fixed structure leaves both
        fits alike, and the usual one stands."""
        mine = track((prev_image, curr_image, own()))
        if self._screen.mask is None:
            return mine
        scene = track((prev_image, curr_image, self._screen.scene_corners(prev_image)))
        if scene[0].ok and (not mine[0].ok or scene[0].rms_px < SCENE_TIGHTER * mine[0].rms_px):
            return scene
        return mine

    def _refine(self, prev: FlowFitFrame, curr: FlowFitFrame, coarse: np.ndarray):
        """Track the image the recent comparisons trust; compare with the other when due.

        Returns the refinement and the ``(prev image, curr image, corners)`` it tracked.
        """
        particles = sum(self._checks) > 0 and sum(self._checks) >= PARTICLE_FRACTION * len(self._checks)
        live = self._weights = _frozen_weights(prev, curr)

        def track(images):
            return refine_with_tracks(*images, coarse, confidence=live), images

        frame = lambda: self._tracked(track, prev.track, curr.track, lambda: prev.corners)  # noqa: E731
        clear = lambda: self._tracked(track, prev.clear, curr.clear, prev.clear_corners)  # noqa: E731
        ref, images = clear() if particles else frame()
        self._confirmed = False
        due = self._pairs < WARMUP or self._pairs % CHECK_EVERY == 0
        self._pairs += 1
        if not (due or not ref.ok or ref.n_agreeing < ACCEPT_AGREEMENT * ref.n_tracks):
            return ref, images
        other = frame() if particles else clear()
        (framed, on_frame), (cleared, on_clear) = (other, (ref, images)) if particles else ((ref, images), other)
        if not (framed.ok and cleared.ok):
            return (framed, on_frame) if framed.ok else (cleared, on_clear)
        h, w = prev.track.shape
        disagree = corner_distance_px(framed.params, cleared.params, w, h) > AGREE_PX
        self._checks.append(disagree)
        # They agree (noise, e.g. at night): keep the tighter fit. They disagree (coherent
        # snow drags the frame's tracks, which still agree among themselves): trust the
        # decluttered frame, unless its fit is clearly worse while the frame's is no farther
        # from the coarse motion (a dark frame: the opening leaves too little structure to
        # track; in snow the dragged frame fit also strays from the coarse motion).
        if disagree:
            ratio = cleared.standard_error / max(framed.standard_error, 1e-9)
            few = cleared.n_agreeing < HALF * cleared.n_tracks
            looser = ratio > LOOSER and (few or ratio > 2 * LOOSER)
            strays = (corner_distance_px(framed.params, coarse, w, h)
                      > 2.0 * corner_distance_px(cleared.params, coarse, w, h) + STRAY_PX)
            return (framed, on_frame) if looser and not strays else (cleared, on_clear)
        self._confirmed = True
        return (cleared, on_clear) if cleared.standard_error < framed.standard_error else (framed, on_frame)


def _frozen_weights(prev: FlowFitFrame, curr: FlowFitFrame):
    """The weights of tracks from ``prev`` into ``curr`` of a blocky clip, against the blocks
    its codec froze (:func:`~pipeline.estimation.blocking.live_weights`), as the
    ``confidence`` of :func:`refine_with_tracks`; None for any other clip."""
    if prev.raw is None or curr.raw is None:
        return None
    frozen = frozen_fraction(prev.raw, curr.raw)
    return lambda points: live_weights(frozen, points)


def _motion_of(ref) -> PairMotion:
    """A refinement that held (``ref.ok``) as the pair's motion, with its track counts."""
    return PairMotion(params=ref.params, ok=True, n_matches=ref.n_tracks, n_inliers=ref.n_agreeing)
