"""The rolling planner: bounded lookahead, the whole-clip plan when it covers the clip."""

import numpy as np
import pytest

from pipeline.core import motion
from pipeline.estimation.protocol import MotionTrack, PairMotion
from pipeline.stabilizer import planner, rolling, warp
from pipeline.stabilizer.plan import plan_stabilization
from pipeline.stabilizer.rolling import CROP_RAMP_PER_S, RollingPlanner, rolling_options

W, H = 320, 180


def shaky_track(n: int, seed: int = 0, calm_until: int = 0) -> MotionTrack:
    """Hand-like shake (a few px, a degree), calmer before ``calm_until``."""
    rng = np.random.default_rng(seed)
    t = np.arange(n - 1)
    amp = np.where(t < calm_until, 0.25, 1.0)
    tx = amp * (0.012 * np.sin(t / 3.1) + 0.004 * rng.standard_normal(n - 1))
    ty = amp * (0.010 * np.sin(t / 2.3 + 1) + 0.004 * rng.standard_normal(n - 1))
    th = amp * (0.004 * np.sin(t / 4.0) + 0.001 * rng.standard_normal(n - 1))
    params = np.column_stack([tx + 0.002, ty, th, np.exp(0.001 * rng.standard_normal(n - 1))])
    return MotionTrack(params=params, ok=np.ones(n - 1, bool), n_inliers=np.full(n - 1, 50), width=W, height=H)


def feed(track: MotionTrack, **options) -> tuple[RollingPlanner, list[tuple[int, int]]]:
    rp = RollingPlanner(W, H, **options)
    known_when_decided = []  # (frame, frames known when it was decided)
    for i, p in enumerate(track.params):
        for f in rp.add(PairMotion(p, True), 0.95):
            known_when_decided.append((f, rp.n_frames))
    for f in rp.finish():
        known_when_decided.append((f, rp.n_frames))
    return rp, known_when_decided


@pytest.mark.parametrize("lookahead", [None, 500])
def test_a_lookahead_that_covers_the_clip_is_the_whole_clip_plan(lookahead):
    track = shaky_track(150)
    rp, _ = feed(track, lookahead=lookahead)
    whole = plan_stabilization(track, similarity=np.full(149, 0.95))
    assert rp.decided == 150
    np.testing.assert_array_equal(rp.plan().matrices, whole.matrices)
    assert rp.plan().crop == whole.crop


def test_every_frame_is_decided_within_its_lookahead_and_shows_no_border():
    track = shaky_track(240, seed=1)
    rp, decided = feed(track, lookahead=30)
    assert [f for f, _ in decided] == list(range(240))
    for frame, known in decided[:-30]:  # the last frames are decided when the stream ends
        assert frame + 30 - rp.step < known <= frame + 31  # frames after it known: lookahead - step + 1 .. lookahead
    plan = rp.plan()
    crops = plan.crops if plan.crops is not None else np.full(240, plan.crop)
    corrections = motion.additive_to_matrix(plan.delta, W, H)
    assert np.all(warp.max_crop_ratio(corrections, W, H) >= crops - 1e-6)
    # steadier than the input, and its path continuous where windows meet
    assert planner.path_shake_px(plan.smooth_path, plan.crop, W, H) < 0.5 * planner.path_shake_px(plan.raw_path, 1.0, W, H)
    assert np.abs(np.diff(plan.smooth_path[:, :2], 3, axis=0)).max() < 0.01


def test_rolling_windows_widen_the_savitzky_golay_window_past_the_lookahead():
    assert rolling_options("envelope_savgol", {}, 30, 7)["window"] == 2 * (30 + rolling.ROLLING_WINDOW_MARGIN) + 1
    wide = {"window": 151, "polyorder": 2}
    assert rolling_options("envelope_savgol", wide, 30, 7) == wide
    assert rolling_options("gaussian", {"sigma": 9.0}, 30, 7) == {"sigma": 9.0}
    # past the window's half every frame is decided on the centred kernel: the paper's window
    assert rolling_options("envelope_savgol", {}, 60, 15) == {}  # 2 s at 30 fps
    assert rolling_options("envelope_savgol", {}, 172, 16) == {}  # a long 1080p file: the buffer's lookahead
    assert rolling_options("envelope_savgol", {}, 15, 3) == {"window": 51}  # 0.5 s: already all on the end fit
    rp, _ = feed(shaky_track(120), lookahead=30)
    assert rp.plan().smoothing_options == {"window": 71}  # the record says what the windows used
    whole, _ = feed(shaky_track(120), lookahead=None)
    assert whole.plan().smoothing_options == {}  # the whole clip keeps the paper's window


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_one_second_lookahead_is_as_steady_as_the_whole_clip(seed, monkeypatch):
    # The paper's 51-frame window with a 30-frame lookahead decided frames partly on the
    # window's end fit and partly on its centred kernel: measurably shakier.
    track = shaky_track(300, seed=seed)
    whole = plan_stabilization(track, similarity=np.full(299, 0.95))

    def felt(plan):
        return planner.path_shake_px(plan.smooth_path, plan.crop, W, H)

    widened = felt(feed(track, lookahead=30)[0].plan())
    monkeypatch.setattr(rolling, "ROLLING_WINDOW_MARGIN", -30)  # no widening: the window stays 51
    paper = felt(feed(track, lookahead=30)[0].plan())
    assert widened < 0.8 * paper
    assert widened < 1.2 * felt(whole)


def test_a_crop_that_adapts_only_tightens_and_slowly():
    # calm for the first 60 frames: the first window's knee leaves little room; shake follows
    track = shaky_track(300, seed=2, calm_until=60)
    rp, _ = feed(track, lookahead=30, fps=30.0)
    plan = rp.plan()
    assert rp.crop_changes and plan.crops is not None
    steps = np.diff(plan.crops)
    assert np.all(steps <= 1e-12) and np.all(steps >= -CROP_RAMP_PER_S / 30.0 - 1e-12)
    assert plan.crop == plan.crops.min() < plan.crops[0]


def test_per_frame_inequalities_are_the_single_crop_ones():
    crops = np.array([1.0, 0.93, 0.8])
    G, b = planner.frame_inequalities(crops, W, H)
    for k, r in enumerate(crops):
        g1, b1 = planner.inclusion_inequalities(r, W, H)
        np.testing.assert_allclose(G[k], g1)
        np.testing.assert_allclose(b[k], b1)


def test_a_varying_crop_keeps_each_frame_inside_its_own_window():
    track = shaky_track(120, seed=3)
    raw = motion.camera_path(track.params)
    from pipeline.stabilizer.smoothing import envelope_savgol

    target = envelope_savgol(raw)
    crops = np.linspace(0.97, 0.88, len(raw))
    sol = planner.plan_path(raw, target, crops, W, H)
    ratio = warp.max_crop_ratio(motion.additive_to_matrix(sol.path - raw, W, H), W, H)
    assert np.all(ratio >= crops - 1e-6)
    same = planner.plan_path(raw, target, np.full(len(raw), 0.9), W, H)
    np.testing.assert_array_equal(same.path, planner.plan_path(raw, target, 0.9, W, H).path)


def test_a_clip_longer_than_the_buffer_is_planned_with_the_buffer_as_lookahead():
    # --lookahead auto on a file: the whole clip while it fits, then a rolling plan (a header
    # that under-counts the frames cannot grow the buffer without bound)
    track = shaky_track(150, seed=4)
    short, _ = feed(shaky_track(40, seed=4), lookahead=None, cap=60)
    assert short.lookahead is None  # 40 frames fit: the whole-clip plan
    rp, decided = feed(track, lookahead=None, cap=60)
    assert rp.lookahead == 60 and [f for f, _ in decided] == list(range(150))
    assert max(known - frame - 1 for frame, known in decided[:-60]) <= 60


@pytest.mark.parametrize("lookahead", [None, 20])
def test_fill_neighbours_never_cross_a_cut_or_a_failed_pair(lookahead):
    n = 60
    params = np.tile([0.01, 0.0, 0.0, 1.0], (n - 1, 1))  # +1.8 px per frame in x
    rp = RollingPlanner(W, H, lookahead=lookahead, crop=0.9)
    for k, p in enumerate(params):
        ok = k != 44                        # pair 44 -> 45 failed
        similarity = 0.05 if k == 29 else 0.95  # a shot cut between frames 29 and 30
        rp.add(PairMotion(p, ok), similarity)
    rp.finish()
    reach = dict(rp.neighbour_maps(32, [-1, 1, -2, 2, -3, 3, -4, 4]))
    assert set(reach) == {31, 33, 30, 34, 35, 36}  # 29 and 28 are the other shot
    assert reach[34][0, 2] == pytest.approx(-2 * 0.01 * min(W, H))  # frame 34 -> 32: two steps back
    assert reach[31][0, 2] == pytest.approx(0.01 * min(W, H))
    assert set(dict(rp.neighbour_maps(43, [1, 2, 3]))) == {44}  # not across the failed pair


def test_a_pair_is_revised_until_the_frame_after_it_is_decided():
    track = shaky_track(120, seed=3)
    rp = RollingPlanner(W, H, lookahead=20)
    for p in track.params[:60]:
        list(rp.add(PairMotion(p, True), 0.95))
    assert 0 < rp.decided < 59
    moved = PairMotion(track.params[rp.decided] * np.array([1.0, 1.0, 1.0, 1.001]), True, n_inliers=7)
    assert not rp.revise(rp.decided - 2, moved)  # its later frame is decided: too late
    assert rp.revise(rp.decided, moved)
    assert rp.track().params[rp.decided][3] == moved.params[3]
    assert not rp.revise(len(track.params), moved)  # not a pair yet
