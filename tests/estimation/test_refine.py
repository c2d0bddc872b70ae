"""Guided track refinement and the default learned estimator: known warps are recovered,
coherent bright particles are not followed."""

import cv2
import numpy as np
import pytest

from pipeline.core import geometry, motion
from pipeline.estimation import make_estimator
from pipeline.estimation.flowfit import FlowFitEstimator
from pipeline.estimation.model import FlowFitConfig, FlowFitNet
from pipeline.estimation.network_input import declutter
from pipeline.estimation.refine import corner_distance_px, find_corners, refine_with_tracks, weighted_similarity
from pipeline.evaluation.sample import make_shaky_frames, textured_canvas

W, H = 320, 180


def test_weighted_similarity_recovers_a_known_motion_and_ignores_zero_weights():
    rng = np.random.default_rng(0)
    truth = np.array([0.01, -0.02, 0.015, 1.01])
    m = motion.params_to_matrix(truth, W, H)
    src = rng.uniform([0, 0], [W, H], (80, 2))
    dst = src @ m[:, :2].T + m[:, 2]
    dst[:20] += rng.normal(0, 30, (20, 2))           # outliers...
    weights = np.r_[np.zeros(20), np.ones(60)]        # ...that carry no weight
    params, residual = weighted_similarity(src, dst, weights, W, H)
    np.testing.assert_allclose(params, truth, atol=1e-9)
    assert residual[20:].max() < 1e-6


def test_refinement_sharpens_a_rough_start():
    clip = make_shaky_frames(width=W, height=H, n_frames=3, seed=4, shake_px=5.0)
    a, b = (cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in clip.frames[:2])
    truth = clip.pair_params[0]
    rough = truth + np.array([1.0 / H, -0.8 / H, 0.002, 0.001])   # ~1-2 px off at the corners
    ref = refine_with_tracks(a, b, find_corners(a), rough)
    assert ref.ok and ref.n_agreeing >= 20
    assert corner_distance_px(ref.params, truth, W, H) < 0.1 < corner_distance_px(rough, truth, W, H)


def test_refinement_keeps_the_coarse_motion_when_nothing_agrees():
    flat = np.full((H, W), 90, np.uint8)
    ref = refine_with_tracks(flat, flat, find_corners(flat), motion.IDENTITY)
    assert not ref.ok and np.array_equal(ref.params, motion.IDENTITY)


def snowy_pair(seed=0, n=400):
    """Two frames of a textured scene moved by a known similarity, under many bright flakes
    that all fall 6 px between the frames (a coherent motion a tracker locks onto)."""
    rng = np.random.default_rng(seed)
    canvas = textured_canvas(W + 80, H + 80, seed=seed)
    truth = np.array([3.0 / H, 1.5 / H, 0.004, 1.003])
    m = motion.params_to_matrix(truth, W, H)
    base = canvas[40:40 + H, 40:40 + W]
    nxt = cv2.warpAffine(canvas, np.hstack([m[:, :2], (m[:, 2] + m[:, :2] @ [40, 40] - [40, 40])[:, None]]),
                         (W + 80, H + 80), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)[40:40 + H, 40:40 + W]
    frames = []
    xy, r = rng.uniform([0, 0], [W, H], (n, 2)), rng.integers(1, 4, n)  # 3-7 px: narrower than the opening
    for k, img in enumerate((base, nxt)):
        img = img.copy()
        for (x, y), rr in zip(xy + [0, 6 * k], r):
            cv2.circle(img, (int(x), int(y)), int(rr), (255, 255, 255), -1, cv2.LINE_AA)
        frames.append(img)
    return frames, truth


def test_decluttering_removes_flakes_and_keeps_the_scene():
    (a, _), _ = snowy_pair()
    gray = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY)
    clear = declutter(gray)
    assert (gray > 250).mean() > 0.05 and (clear > 250).mean() < 0.01


def test_klt_follows_coherent_flakes_the_default_does_not():
    frames, truth = snowy_pair()
    klt = make_estimator("klt")
    k = klt.estimate(klt.prepare(frames[0]), klt.prepare(frames[1]))
    est = FlowFitEstimator(FlowFitNet(FlowFitConfig(iterations=0)))  # no training needed for this
    ours = est.estimate(est.prepare(frames[0]), est.prepare(frames[1]))
    assert ours.ok and corner_distance_px(ours.params, truth, W, H) < 1.0  # the flakes move 6 px
    assert corner_distance_px(k.params, truth, W, H) > 4 * corner_distance_px(ours.params, truth, W, H)


@pytest.mark.parametrize("haze", [0.0, 0.8])
def test_default_estimator_recovers_known_motion(haze):
    clip = make_shaky_frames(width=W, height=H, n_frames=6, seed=2, haze=haze)
    est = make_estimator("learned")
    states = [est.prepare(f) for f in clip.frames]
    errs = [corner_distance_px(est.estimate(a, b).params, t, W, H)
            for a, b, t in zip(states, states[1:], clip.pair_params)]
    assert max(errs) < 0.15, errs


def test_a_pair_the_guided_tracks_lose_is_recovered_by_the_wide_search(monkeypatch):
    """Lost guided tracks (as on a dark, nearly textureless pair) fall back to KLT on the
    tracking images instead of returning the coarse motion or failing."""
    import pipeline.estimation.flowfit as flowfit
    from pipeline.estimation.refine import Refinement

    clip = make_shaky_frames(width=W, height=H, n_frames=3, seed=4, shake_px=6.0)
    est = make_estimator("learned")
    states = [est.prepare(f) for f in clip.frames]
    lost = lambda prev, curr, corners, coarse, **kw: Refinement(np.asarray(coarse, float), False, 40, 3, float("nan"))  # noqa: E731
    monkeypatch.setattr(flowfit, "refine_with_tracks", lost)
    got = est.estimate(states[0], states[1])
    assert got.ok and corner_distance_px(got.params, clip.pair_params[0], W, H) < 0.3


def two_layer_frames(n=12, near_px=9.0, far_px=2.0, seed=3):
    """Gray frames of two depth layers panning at different speeds (parallax): the top half
    (far) moves ``far_px`` a frame, the bottom half (near) ``near_px``."""
    far = cv2.cvtColor(textured_canvas(W + 200, H, seed=seed), cv2.COLOR_BGR2GRAY)
    near = cv2.cvtColor(textured_canvas(W + 200, H, seed=seed + 1), cv2.COLOR_BGR2GRAY)
    frames = []
    for i in range(n):
        top = cv2.warpAffine(far, np.float32([[1, 0, -far_px * i], [0, 1, 0]]), (W, H))
        bottom = cv2.warpAffine(near, np.float32([[1, 0, -near_px * i], [0, 1, 0]]), (W, H))
        frames.append(np.vstack([top[: H // 2], bottom[H // 2:]]))
    return frames


def shift(px):
    return np.array([-px / min(W, H), 0.0, 0.0, 1.0])


def test_a_layer_switch_is_undone_and_the_layer_kept():
    from pipeline.estimation.protocol import PairMotion

    est = make_estimator("learned")
    a, b = (est.prepare(f) for f in two_layer_frames(n=2))
    images = (a.track, b.track, a.corners)
    switched = PairMotion(params=shift(9.0), ok=True, n_matches=len(a.corners), n_inliers=len(a.corners) // 2)
    kept = est._same_layer(switched, images, previous=shift(2.0))
    assert corner_distance_px(kept.params, shift(2.0), W, H) < 0.3  # the far layer, where the clip was
    # a motion near the previous pair's is left alone
    assert est._same_layer(switched, images, previous=shift(8.0)) is switched


def test_a_jerk_of_one_layer_is_not_taken_for_a_layer_switch():
    from pipeline.estimation.protocol import PairMotion

    est = make_estimator("learned")
    clip = make_shaky_frames(width=W, height=H, n_frames=2, seed=5, shake_px=0.0)
    a, b = (est.prepare(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY)) for f in clip.frames)
    truth = clip.pair_params[0]
    result = PairMotion(params=truth, ok=True, n_matches=len(a.corners), n_inliers=len(a.corners))
    previous = truth + np.array([12.0 / min(W, H), 0, 0, 0])  # the camera jerked 12 px since
    assert est._same_layer(result, (a.track, b.track, a.corners), previous) is result


def test_the_default_estimator_stays_on_one_layer_when_the_wide_search_flips(monkeypatch):
    """Past a car park in heavy rain the network trusted nothing, the guided tracks were lost
    and the wide search picked the near or the far layer from one pair to the next; the
    estimate stays on the layer it started on."""
    from pipeline.estimation.protocol import PairMotion
    from pipeline.estimation.refine import Refinement

    est = make_estimator("learned")
    frames = two_layer_frames(n=14)
    states = [est.prepare(f) for f in frames]
    flips = iter([shift(2.0), shift(9.0)] * 7)
    lost = lambda prev, curr, coarse: (Refinement(coarse, False, 40, 3, float("nan")),  # noqa: E731
                                       (prev.track, curr.track, prev.corners))
    monkeypatch.setattr(est, "_refine", lost)
    monkeypatch.setattr(est, "_wide_search", lambda prev, curr: PairMotion(next(flips), ok=True, n_matches=300,
                                                                           n_inliers=150))
    tx_px = np.array([est.estimate(p, c).params[0] for p, c in zip(states, states[1:])]) * -min(W, H)
    assert np.all(np.abs(tx_px - 2.0) < 0.5), tx_px


def test_snow_mode_averages_in_the_longer_baselines():
    """In particles mode, with flakes on the frames, a pair motion read short (as coherent
    flakes and the codec make it) is pulled back towards the truth by the longer baseline;
    a pair that tracked the frame itself, or frames with nothing to declutter, are left alone."""
    from pipeline.estimation.flowfit import MULTI_FRAME_BASELINES
    from pipeline.estimation.protocol import PairMotion

    clip = make_shaky_frames(width=W, height=H, n_frames=4, seed=2, shake_px=3.0)
    rng = np.random.default_rng(1)
    xy, r = rng.uniform([0, 0], [W, H], (500, 2)), rng.integers(1, 4, 500)
    snowy = []
    for k, frame in enumerate(clip.frames):  # flakes falling 6 px a frame
        frame = frame.copy()
        for (x, y), rr in zip(xy + [0, 6 * k], r):
            cv2.circle(frame, (int(x), int(y) % H), int(rr), (255, 255, 255), -1, cv2.LINE_AA)
        snowy.append(frame)
    est = make_estimator("learned")
    truth = clip.pair_params
    short = truth[2].copy()
    short[:2] *= 0.9  # translation 10 % short
    assert 0.1 < corner_distance_px(short, truth[2], W, H) < 0.5

    def snow_pair(frames, images_of):
        states = [est.prepare(f) for f in frames]
        est._baseline_history.clear()
        for k in range(2 - (MULTI_FRAME_BASELINES - 1), 2):  # the pairs before, tracked on the decluttered frames
            est._baseline_history.append((states[k], geometry.homogeneous(motion.params_to_matrix(truth[k], W, H))))
        est._images = (images_of(states[2]), images_of(states[3]), None)
        return est._multi_frame(PairMotion(params=short, ok=True), states[2], states[3]), states

    got, states = snow_pair(snowy, lambda s: s.clear)
    assert states[3].clutter() > 0.05
    assert got.ok and corner_distance_px(got.params, truth[2], W, H) < 0.7 * corner_distance_px(short, truth[2], W, H)
    assert est._baseline_history[-1][0] is states[2]
    framed, _ = snow_pair(snowy, lambda s: s.track)
    assert np.array_equal(framed.params, short) and not est._baseline_history
    clean, states = snow_pair(clip.frames, lambda s: s.clear)
    assert states[3].clutter() < 0.05 and np.array_equal(clean.params, short)


def test_a_noisy_pair_averages_in_the_frames_two_and_three_back():
    """A pair whose refinement is noisy (standard error above NOISY_PAIR_SE_PX) is averaged
    with the pair motions that the frames two and three back imply, tracked straight into
    its second frame: an estimate 0.6 px off comes back near the truth. A precise pair, and
    a pair whose longer baselines disagree by more than NOISY_AGREE_PX, are left alone."""
    from pipeline.estimation.flowfit import NOISY_AGREE_PX, NOISY_BASELINES, NOISY_PAIR_SE_PX
    from pipeline.estimation.protocol import PairMotion
    from pipeline.estimation.refine import Refinement

    assert NOISY_BASELINES == 3
    clip = make_shaky_frames(width=W, height=H, n_frames=5, seed=4, shake_px=3.0)
    rng = np.random.default_rng(3)
    noisy = [np.clip(f + rng.normal(0, 12, f.shape), 0, 255).astype(np.uint8) for f in clip.frames]
    est = make_estimator("learned")
    truth = clip.pair_params
    off = truth[3].copy()
    off[:2] += 0.6 / min(W, H)  # the pair read 0.6 px off in x and y
    assert 0.6 < corner_distance_px(off, truth[3], W, H) < 1.0

    def noisy_pair(params, se_px: float):
        states = [est.prepare(f) for f in noisy]
        est._baseline_history.clear()
        for k in (1, 2):  # the pairs before it, oldest first
            est._baseline_history.append((states[k], geometry.homogeneous(motion.params_to_matrix(truth[k], W, H))))
        est._images = (states[3].track, states[4].track, states[3].corners)
        est.last_refinement = Refinement(params, True, 100, 100, se_px * 10.0)  # standard error se_px
        return est._multi_frame(PairMotion(params=params, ok=True), states[3], states[4]), states

    got, states = noisy_pair(off, 2 * NOISY_PAIR_SE_PX)
    assert corner_distance_px(got.params, truth[3], W, H) < 0.5 * corner_distance_px(off, truth[3], W, H)
    assert est._baseline_history[-1][0] is states[3]
    precise, _ = noisy_pair(off, 0.5 * NOISY_PAIR_SE_PX)
    assert np.array_equal(precise.params, off) and not est._baseline_history
    far = truth[3].copy()
    far[:2] += 1.5 * NOISY_AGREE_PX / min(W, H)  # farther from the longer baselines than they count
    kept, _ = noisy_pair(far, 2 * NOISY_PAIR_SE_PX)
    assert np.array_equal(kept.params, far)
