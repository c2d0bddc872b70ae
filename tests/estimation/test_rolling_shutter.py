"""Row-band motions, the sub-frame camera path and the readout of pipeline.estimation.rolling_shutter."""

import cv2
import numpy as np
import pytest

from pipeline.core import motion
from pipeline.estimation import rolling_shutter as rs

W, H, L = 480, 270, 270.0


def _path(t):
    """A known path (additive coordinates): hand shake plus a 10-11.5 Hz vibration at 30 fps."""
    t = np.asarray(t, float)
    tx = (2.0 * np.sin(2 * np.pi * 10 / 30 * t + 0.3) + 4 * np.sin(2 * np.pi * 3 / 30 * t + 1)) / L
    ty = (1.8 * np.sin(2 * np.pi * 11.5 / 30 * t + 2) + 3 * np.sin(2 * np.pi * 2 / 30 * t)) / L
    th = np.deg2rad(0.4) * np.sin(2 * np.pi * 4 / 30 * t)
    return np.stack([tx, ty, th, 0.002 * np.sin(2 * np.pi * 2.5 / 30 * t)], -1)


def _bands(readout, n_pairs=80, noise_px=0.1, seed=0):
    rng = np.random.default_rng(seed)
    rows = rs.band_centres(H)
    out = []
    for i in range(n_pairs):
        d = _path(i + 1 + readout * rows / H) - _path(i + readout * rows / H)
        d[:, :2] += rng.normal(0, noise_px / L, d[:, :2].shape)
        out.append(rs.BandMotions(motion.from_additive(d), rows.copy(), rows.copy(), np.full(len(rows), 30.0), W, H))
    return out


@pytest.mark.parametrize("readout", [0.45, 0.9])
def test_readout_and_within_frame_path_recovered(readout):
    est = rs.estimate_readout(_bands(readout))
    assert abs(est.readout - readout) < 0.06
    rows = rs.band_centres(H)
    err = []
    for i in range(5, 75):
        got = est.path.at(est.path.row_times(i, rows)) - est.path.at(est.path.mid_exposure(i))
        want = _path(i + readout * rows / H) - _path(i + readout / 2)
        err.append((got - want)[:, :2] * L)
    rms = float(np.sqrt(np.mean(np.sum(np.square(err), -1))))
    assert rms < 0.1  # the true within-frame offsets are ~0.6-1.2 px RMS


def test_global_shutter_gives_zero_readout():
    est = rs.estimate_readout(_bands(0.0, noise_px=0.2, seed=3))
    assert est.readout == 0.0
    assert est.errors[0] == pytest.approx(est.errors.min(), rel=rs.PARSIMONY)


def test_path_differences_match_pair_motions():
    bands = _bands(0.5, noise_px=0.0)
    path = rs.fit_path(bands, 0.5)
    assert path.values.shape == (len(path.times), 4)
    b = bands[10]
    pred = path.at(10 + 1 + 0.5 * b.rows1 / H) - path.at(10 + 0.5 * b.rows0 / H)
    assert np.abs(pred - motion.to_additive(b.params))[:, :2].max() * L < 0.1  # the smoothness costs a little


def test_banded_solve_matches_dense():
    rng = np.random.default_rng(1)
    n, b = 40, 5
    a = np.zeros((n, n))
    for d in range(b + 1):
        v = rng.normal(size=n - d)
        a += np.diag(v, -d) + (np.diag(v, d) if d else 0)
    a += np.eye(n) * 20  # symmetric, diagonally dominant: positive definite
    band = np.zeros((n, b + 1))
    for d in range(b + 1):
        band[:n - d, d] = np.diag(a, -d)
    rhs = rng.normal(size=(n, 3))
    np.testing.assert_allclose(rs._banded_solve(band, rhs), np.linalg.solve(a, rhs), atol=1e-10)


def _texture(seed=0, h=H + 60, w=W + 60):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def test_band_motions_from_a_sheared_pair():
    """A pair whose rows shift by a row-dependent amount: each band recovers its own shift."""
    tex = _texture()
    prev = tex[30:30 + H, 30:30 + W]
    shift = lambda y: 1.0 + 3.0 * y / H  # noqa: E731  px to the right, growing down the frame
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float32)
    curr = cv2.remap(tex, xs + 30 - shift(ys), ys + 30, cv2.INTER_CUBIC)
    from pipeline.estimation.refine import find_corners

    corners = find_corners(prev)
    bands = rs.pair_band_motions(prev, curr, corners, np.array([2.5 / L, 0, 0, 1.0]))
    assert bands.params.shape == (rs.BAND_COUNT, 4) and bands.support.shape == (rs.BAND_COUNT,)
    assert (bands.support > 0).all()
    c = motion.image_centre(W, H)
    for k in range(rs.BAND_COUNT):
        m = motion.params_to_matrix(bands.params[k], W, H)
        at = np.array([c[0], bands.rows0[k]])
        moved = m[:, :2] @ at + m[:, 2]
        assert moved[0] - at[0] == pytest.approx(shift(bands.rows0[k]), abs=0.15)
        assert abs(moved[1] - at[1]) < 0.15


def test_unobserved_bands_fall_back():
    p0 = np.column_stack([np.linspace(10, 400, 40), np.full(40, 20.0)])  # tracks only near the top
    fallback = np.array([0.01, 0.0, 0.0, 1.0])
    b = rs.band_motions(p0, p0 + [2.7, 0.0], W, H, fallback=fallback)
    assert b.support[0] > 0 and b.support[-1] == 0
    np.testing.assert_allclose(b.params[-1], fallback)
    assert b.params[0][0] * L == pytest.approx(2.7, abs=1e-6)


def test_a_window_of_the_clip_gives_the_same_path_at_the_same_times():
    bands = _bands(0.6, noise_px=0.0)
    whole = rs.fit_path(bands, 0.6)
    window = rs.fit_path(bands[30:60], 0.6, first_pair=30)
    assert window.times[0] == 30
    t = np.linspace(40, 50, 7)
    rows = rs.band_centres(H)[[0, -1]]
    # within-frame offsets (what the warp uses) agree; the path's constant is free
    for frame in (40, 45, 50):
        a = whole.at(whole.row_times(frame, rows)) - whole.at(whole.mid_exposure(frame))
        b = window.at(window.row_times(frame, rows)) - window.at(window.mid_exposure(frame))
        np.testing.assert_allclose(a[:, :2] * L, b[:, :2] * L, atol=0.02)
    assert np.ptp(window.at(t)[:, 0] - whole.at(t)[:, 0]) * L < 0.05


def test_mid_exposure_track_follows_the_path_where_it_has_bands():
    from pipeline.estimation.protocol import MotionTrack

    readout = 0.6
    bands = _bands(readout, n_pairs=40, noise_px=0.0)
    path = rs.fit_path(bands, readout)
    truth = motion.from_additive(_path(np.arange(1, 41) + readout / 2) - _path(np.arange(40) + readout / 2))
    biased = truth.copy()
    biased[:, 2] += 0.002                                   # a global fit's rotation bias (~0.3 px at the corners)
    biased[7, 0] += 10.0 / L                                # and one pair it lost (10 px away)
    bands[12] = None                                        # a pair with no band motions
    track = MotionTrack(biased, np.ones(40, bool), np.zeros(40, int), W, H)
    mid = rs.mid_exposure_track(path, track, bands)
    err = np.abs(mid.params - truth)[:, :2] * L
    assert np.delete(err, 12, axis=0).max() < 0.1
    np.testing.assert_allclose(mid.params[12], biased[12])  # unobserved: the global motion is kept
    assert rs.mid_exposure_track(rs.fit_path(bands, 0.0), track, bands) is track  # global shutter: unchanged


def test_pair_band_motions_prefers_the_decluttered_pair_when_the_frame_is_dragged():
    from pipeline.estimation.refine import find_corners

    tex = _texture(4)
    prev, curr = tex[30:30 + H, 30:30 + W], tex[30:30 + H, 28:28 + W]   # the scene moves 2 px right
    wrong = tex[30:30 + H, 25:25 + W]       # a "frame" moving 5 px: within the gate, 3 px off the global motion
    glob = np.array([2.0 / L, 0, 0, 1.0])
    b = rs.pair_band_motions(prev, wrong, find_corners(prev), glob, decluttered=(prev, curr, find_corners(prev)))
    assert b is not None
    assert np.allclose(b.params[b.support > 0, 0] * L, 2.0, atol=0.1)
    assert rs.pair_band_motions(prev, curr, None, glob) is None


def test_streaming_state_estimates_the_readout_once_warm():
    state = rs.RollingShutterState(warmup=50)
    bands = _bands(0.6, n_pairs=70, noise_px=0.05)
    state.bands.extend(bands[:30])
    assert state.readout is None and state.path() is None
    state.bands.extend(bands[30:])
    assert abs(state.readout - 0.6) < 0.06
    first = state.readout
    window = state.path(20, 60)
    assert window.times[0] == 20 and window.readout == first
    assert rs.RollingShutterState(readout=0.3).path(0, 10).readout == 0.3  # a known readout: no estimate


def test_a_lost_global_motion_is_searched_for_on_the_decluttered_pair():
    from pipeline.estimation.refine import find_corners

    tex = _texture(5)
    prev, curr = tex[30:30 + H, 30:30 + W], tex[30:30 + H, 22:22 + W]   # the scene moves 8 px right
    lost = np.array([0.0, 0.0, 0.0, 1.0])                               # the global motion says it stood still
    b = rs.pair_band_motions(prev, curr, find_corners(prev), lost, decluttered=(prev, curr, find_corners(prev)))
    assert b is not None and (b.support > 0).all()
    assert np.allclose(b.params[:, 0] * L, 8.0, atol=0.1)
    assert rs.pair_band_motions(prev, curr, find_corners(prev), lost) is None  # without the search: nothing holds


def test_tracked_band_motions_keep_the_tracks_near_the_global_motion():
    """Tracks made elsewhere (the refinement's): the sheared pair's bands, strays gated out."""
    rng = np.random.default_rng(5)
    p0 = np.column_stack([rng.uniform(5, W - 5, 300), rng.uniform(5, H - 5, 300)])
    shift = 1.0 + 3.0 * p0[:, 1] / H                               # px right, growing down the frame
    p1 = p0 + np.column_stack([shift, np.zeros(300)])
    p1[:40] += 9.0                                                 # strays: beyond the 4 px gate
    glob = np.array([2.5 / L, 0, 0, 1.0])
    b = rs.tracked_band_motions(p0, p1, W, H, glob)
    assert (b.support > 0).all()
    c = motion.image_centre(W, H)
    for k in range(rs.BAND_COUNT):
        m = motion.params_to_matrix(b.params[k], W, H)
        at = np.array([c[0], b.rows0[k]])
        assert (m[:, :2] @ at + m[:, 2])[0] - at[0] == pytest.approx(1.0 + 3.0 * b.rows0[k] / H, abs=0.05)
    assert rs.tracked_band_motions(p0[:10], p1[:10], W, H, glob) is None     # too few tracks
    assert rs.tracked_band_motions(p0, p1 + 20.0, W, H, glob) is None         # none near the global motion


@pytest.mark.parametrize("readout", [0.0, 0.45, 0.9])
def test_predicted_wobble_is_the_paths_spread_within_a_frame(readout):
    bands = _bands(readout, noise_px=0.0)
    path = rs.fit_path(bands, readout)
    u = np.linspace(0.0, 1.0, 200)
    spread = []
    for i in range(len(bands) + 1):
        c = _path(i + readout * u)
        c -= c.mean(0)
        spread.append((c[:, 0] ** 2 + c[:, 1] ** 2) * L ** 2 + (c[:, 2] ** 2 + c[:, 3] ** 2) * (0.25 * L) ** 2)
    want = float(np.sqrt(np.mean(spread)))
    got = rs.predicted_wobble_px(path, bands)
    if readout == 0.0:
        assert got == 0.0
    else:
        assert got == pytest.approx(want, rel=0.1)   # 0.5-1 px here
