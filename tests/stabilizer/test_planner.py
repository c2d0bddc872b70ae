"""The camera-path planner: the window inside by construction, the target followed where
there is room, windowed solves equal to the full one away from the seams, no zoom drift,
and ``--crop auto`` at the knee of the shake-vs-crop curve."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.core import motion
from pipeline.estimation.protocol import MotionTrack
from pipeline.stabilizer import planner, warp
from pipeline.stabilizer.plan import plan_stabilization
from pipeline.stabilizer.smoothing import envelope_savgol

W, H = 320, 180


def shaky_path(n: int, *, shake_px: float, seed: int, pan_px: float = 0.5, zoom_per_frame: float = 0.0,
               width: int = W, height: int = H) -> np.ndarray:
    """An additive camera path: a pan (and a steady zoom) plus band-limited shake."""
    rng = np.random.default_rng(seed)
    ref = motion.reference_length(width, height)
    kernel = np.hanning(7) / np.hanning(7).sum()

    def shake(amp):
        return np.convolve(rng.normal(0, 1, n + 8), kernel, mode="same")[4:4 + n] * amp * 2.5

    t = np.arange(n)
    return np.column_stack([(pan_px * t + shake(shake_px)) / ref, shake(shake_px) / ref,
                            np.deg2rad(shake(shake_px / 8)), zoom_per_frame * t + shake(0.002)])


def window_ratio(path, raw, width=W, height=H) -> np.ndarray:
    return warp.max_crop_ratio(motion.additive_to_matrix(path - raw, width, height), width, height)


def track_of(path: np.ndarray, width: int = W, height: int = H) -> MotionTrack:
    params = motion.from_additive(np.diff(path, axis=0))
    n = len(params)
    return MotionTrack(params=params, ok=np.ones(n, bool), n_inliers=np.full(n, 100), width=width, height=height)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(2, 160), shake=st.floats(0.0, 25.0), crop=st.floats(0.6, 0.99), seed=st.integers(0, 2**16),
       size=st.sampled_from([(320, 180), (180, 320), (640, 360), (97, 61)]))
def test_the_window_is_inside_every_frame_by_construction(n, shake, crop, seed, size):
    w, h = size
    raw = shaky_path(n, shake_px=shake, seed=seed, width=w, height=h)
    sol = planner.plan_path(raw, envelope_savgol(raw), crop, w, h)
    assert sol.path.shape == raw.shape and np.all(np.isfinite(sol.path))
    assert np.all(window_ratio(sol.path, raw, w, h) >= crop - 1e-9)
    # By construction: the planned path fits (after tighten-and-resolve rounds where the
    # linearisation let a frame slip); the per-frame safety net never scales a correction by
    # more than a fraction of a percent.
    assert sol.limited <= 2 and sol.alpha.min() > 0.99


@settings(max_examples=10, deadline=None)
@given(n=st.integers(2, 120), shake=st.floats(0.0, 25.0), crop=st.floats(0.6, 0.95), seed=st.integers(0, 2**16))
def test_grundmann_l1_path_is_inside_and_smoother_than_the_raw_path(n, shake, crop, seed):
    raw = shaky_path(n, shake_px=shake, seed=seed)
    sol = planner.plan_path(raw, None, crop, W, H)
    assert np.all(window_ratio(sol.path, raw) >= crop - 1e-9)
    scale = planner.column_scale(W, H)
    cost = lambda p: sum(wk * np.abs(np.diff(p * scale, k, axis=0)).sum()  # noqa: E731
                         for k, wk in zip((1, 2, 3), planner.L1_WEIGHTS[1:]))
    assert cost(sol.path) <= cost(raw) * (1 + 1e-6) + 1e-6


def test_the_target_is_followed_exactly_where_there_is_room():
    raw = shaky_path(200, shake_px=3.0, seed=1)
    target = envelope_savgol(raw)
    fits = planner.needed_crop(raw, target, W, H)
    assert 0.8 < fits < 1.0
    sol = planner.plan_path(raw, target, fits - 0.01, W, H)
    np.testing.assert_array_equal(sol.path, target)  # e = 0: the smoother's path itself


def test_where_the_window_binds_the_path_bends_locally_and_rejoins_the_target():
    raw = shaky_path(300, shake_px=2.0, seed=2)
    raw[150:156, 0] += np.array([4, 12, 20, 20, 12, 4]) / motion.reference_length(W, H)  # one strong jolt
    target = envelope_savgol(raw)
    crop = 0.93
    sol = planner.plan_path(raw, target, crop, W, H)
    assert np.all(window_ratio(sol.path, raw) >= crop - 1e-9)
    scale = planner.column_scale(W, H)
    dev = np.abs((sol.path - target) * scale).max(axis=1)
    binds = window_ratio(target, raw) < crop
    assert dev[binds].max() > 0.1          # it had to move there ...
    far = np.ones(len(raw), bool)
    for i in np.flatnonzero(binds):
        far[max(0, i - 40):i + 41] = False
    assert far.sum() > 50
    # ... and far from it the deviation is a slow drift, not shake: the path shows the
    # target's smoothing (its frame-to-frame residual), not a new one.
    res = lambda p: planner.high_frequency_residual(p * scale)  # noqa: E731
    assert np.abs(res(sol.path)[far] - res(target)[far]).max() < 0.1
    assert planner.path_shake_px(sol.path, crop, W, H) < 0.5 * planner.path_shake_px(raw, crop, W, H)


def test_windowed_solves_equal_the_full_solve_away_from_the_seams():
    # Linear cost and flat memory: a long video is solved in windows of bounded size, each
    # starting from the previous one's solution; away from the seams nothing changes.
    raw = shaky_path(900, shake_px=8.0, seed=3)
    target = envelope_savgol(raw)
    full = planner.plan_path(raw, target, 0.85, W, H, window=2000)
    windows = planner.window_starts(900, 400, 150)
    assert len(windows) == 4 and all(stop - start <= 400 for start, stop, _ in windows)
    assert windows[0][0] == 0 and windows[-1][1] == 900
    assert all(b[0] == a[2] - 3 for a, b in zip(windows, windows[1:]))  # 3 frames carried over
    parts = planner.plan_path(raw, target, 0.85, W, H, window=400, overlap=150)
    assert parts.solves >= len(windows)
    assert np.all(window_ratio(parts.path, raw) >= 0.85 - 1e-9)
    diff = np.abs((parts.path - full.path) * planner.column_scale(W, H)).max(axis=1)
    seams = np.zeros(900, bool)
    for _, _, keep in windows[:-1]:
        seams[max(0, keep - 60):keep + 40] = True
    assert diff[~seams].max() < 0.1  # pixels
    assert diff.max() < 0.5


@pytest.mark.parametrize("n", [300, 1200])
def test_window_count_grows_linearly_and_windows_stay_bounded(n):
    starts = planner.window_starts(n, planner.DEFAULT_WINDOW, planner.DEFAULT_OVERLAP)
    covered = np.zeros(n, bool)
    for start, stop, keep in starts:
        assert stop - start <= planner.DEFAULT_WINDOW
        covered[start:keep] = True
    assert covered.all()
    step = planner.DEFAULT_WINDOW - planner.DEFAULT_OVERLAP
    assert len(starts) <= 1 + max(0, n - planner.DEFAULT_WINDOW) // step + 1


def test_zoom_kept_when_asked_and_the_bounce_still_goes():
    n = 300
    raw = shaky_path(n, shake_px=6.0, seed=4, zoom_per_frame=0.01)
    raw[:, 3] += 0.004 * np.sin(np.arange(n) / 2.0)
    plan = plan_stabilization(track_of(raw), crop="auto", stabilize_zoom="off")
    assert not plan.zoom_stabilized
    # no zoom jitter is added and none piles up: at most the planner's own bounded zoom-in
    assert np.abs(plan.delta[:, 3]).max() <= planner.MAX_LOG_ZOOM + 1e-9
    assert np.std(planner.high_frequency_residual(plan.delta[:, 3:4])) < 1e-4
    res = lambda p: np.std(planner.high_frequency_residual(p[:, :2]))  # noqa: E731
    assert res(plan.smooth_path) < 0.5 * res(plan.raw_path)
    assert np.all(window_ratio(plan.smooth_path, plan.raw_path) >= plan.crop - 1e-9)


def test_auto_zoom_corrects_hand_zoom_jitter_and_keeps_parallax_like_zoom_noise():
    from pipeline.stabilizer.plan import zoom_is_shake

    n = 200
    hand = shaky_path(n, shake_px=6.0, seed=4, zoom_per_frame=0.01)
    hand[:, 3] += 0.0005 * np.sin(np.arange(n) / 2.0)  # the hand bobs a little along the axis
    assert zoom_is_shake(hand, W, H)
    assert plan_stabilization(track_of(hand), crop="auto").zoom_stabilized
    walk = shaky_path(n, shake_px=0.5, seed=4, zoom_per_frame=0.01)
    walk[:, 3] += np.random.default_rng(1).normal(0, 0.004, n)  # scale noise of a depth mix
    assert not zoom_is_shake(walk, W, H)
    plan = plan_stabilization(track_of(walk), crop="auto")
    assert not plan.zoom_stabilized
    assert np.std(planner.high_frequency_residual(plan.delta[:, 3:4])) < 1e-4  # no zoom noise added
    # Grundmann's LP optimises the zoom whatever the jitter, and the plan says so
    assert plan_stabilization(track_of(walk), crop=0.9, smoothing="l1").zoom_stabilized


def test_zoom_option_is_checked():
    from pipeline.core.errors import SynthstabError

    with pytest.raises(SynthstabError, match="'auto', 'on' or 'off'"):
        plan_stabilization(track_of(shaky_path(20, shake_px=1.0, seed=1)), stabilize_zoom="maybe")


def test_no_drift_on_a_forward_walk_with_zoom():
    # Walking forward: the scene grows ~1 % a frame for 600 frames (log s goes to ~6) while
    # the camera bounces. The output keeps the walk's zoom (no correction piles up) and
    # loses the bounce.
    n = 600
    raw = shaky_path(n, shake_px=6.0, seed=4, zoom_per_frame=0.01)
    raw[:, 3] += 0.004 * np.sin(np.arange(n) / 2.0)  # zoom jitter on top of the walk
    plan = plan_stabilization(track_of(raw), crop="auto", stabilize_zoom=True)
    delta_log_s = plan.delta[:, 3]
    assert np.abs(delta_log_s).max() <= planner.MAX_LOG_ZOOM + 1e-9
    assert np.abs(delta_log_s).max() < 0.02
    # bounded: the last hundred frames are corrected no more than the first hundred
    assert np.abs(delta_log_s[-100:]).max() < 2 * np.abs(delta_log_s[:100]).max() + 0.005
    res = lambda p: np.std(planner.high_frequency_residual(p[:, 3:4]))  # noqa: E731
    assert res(plan.smooth_path) < 0.5 * res(plan.raw_path)
    assert np.all(window_ratio(plan.smooth_path, plan.raw_path) >= plan.crop - 1e-9)


def test_auto_crop_is_mild_for_mild_shake_and_gives_strong_shake_room():
    mild = plan_stabilization(track_of(shaky_path(240, shake_px=1.0, seed=5)), crop="auto", min_crop=0.7)
    strong = plan_stabilization(track_of(shaky_path(240, shake_px=12.0, seed=5)), crop="auto", min_crop=0.7)
    assert mild.crop >= 0.95
    assert strong.crop < mild.crop - 0.05
    assert strong.crop >= 0.7
    # the curve it chose from is recorded, and its choice is on it
    assert strong.crop_curve and strong.crop in [r for r, _ in strong.crop_curve]
    floor = planner.SHAKE_FLOOR_PX * motion.reference_length(W, H) / 360
    felt = {r: np.hypot(s, floor) for r, s in strong.crop_curve}
    assert felt[strong.crop] <= min(felt.values()) * (1 + planner.KNEE_TOLERANCE) + 1e-12


def test_auto_crop_respects_min_crop():
    plan = plan_stabilization(track_of(shaky_path(120, shake_px=20.0, seed=6)), crop="auto", min_crop=0.9)
    assert plan.crop >= 0.9 - 1e-12
    assert np.all(window_ratio(plan.smooth_path, plan.raw_path) >= plan.crop - 1e-9)


def test_crop_candidates():
    c = planner.crop_candidates(0.85)
    assert c[0] == 1.0 and c[-1] == 0.85 and len(c) == 16
    assert np.all(np.diff(c) < 0)
    assert planner.crop_candidates(0.855)[-1] == 0.855


def test_plan_shake_is_the_high_frequency_residual_at_the_corners():
    n = 100
    line = np.column_stack([np.linspace(0, 0.3, n), np.zeros(n), np.zeros(n), np.zeros(n)])
    assert planner.path_shake_px(line, 1.0, W, H) < 1e-9  # a steady pan does not shake
    jitter = line.copy()
    jitter[::2, 0] += 1.0 / motion.reference_length(W, H)  # 1 px alternating
    s1 = planner.path_shake_px(jitter, 1.0, W, H)
    assert 0.4 < s1 < 0.6
    np.testing.assert_allclose(planner.path_shake_px(jitter, 0.5, W, H), 2 * s1)  # the crop magnifies it


@settings(max_examples=8, deadline=None)
@given(shake=st.floats(2.0, 20.0), seed=st.integers(0, 2**16), crop=st.sampled_from(["auto", 0.8, 0.9]))
def test_no_output_frame_shows_a_border(shake, seed, crop):
    # The pixel-level promise: warping a white frame with a black constant border shows no
    # black (bilinear sampling at the window's edge may blend a sliver of a pixel).
    import cv2

    w, h = 96, 54
    plan = plan_stabilization(track_of(shaky_path(60, shake_px=shake / 3, seed=seed, width=w, height=h), w, h),
                              crop=crop, min_crop=0.75)
    white = np.full((h, w), 255, np.uint8)
    for m in plan.matrices:
        out = cv2.warpAffine(white, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        assert out.min() >= 250, out.min()
