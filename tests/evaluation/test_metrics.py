"""Metrics on known warps: exact homographies, and SIFT fits on synthetic textured frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.evaluation import homographies, metrics

W, H = 320, 240
MARGIN = 80


def make_canvas(width: int, height: int, seed: int = 0) -> np.ndarray:
    """A textured BGR image: blurred noise, rectangles, circles and text (SIFT needs texture)."""
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(0, 256, (height, width, 3), dtype=np.uint8), (0, 0), 2.0)
    for _ in range(width * height // 400):
        colour = tuple(int(v) for v in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        kind = rng.random()
        if kind < 0.35:
            cv2.rectangle(img, (x, y), (x + int(rng.integers(4, 40)), y + int(rng.integers(4, 40))), colour, -1)
        elif kind < 0.7:
            cv2.circle(img, (x, y), int(rng.integers(3, 20)), colour, -1)
        else:
            text = f"{int(rng.integers(0, 1000))}x"
            cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, float(rng.uniform(0.3, 1.0)), colour, 1)
    return img


CANVAS = make_canvas(W + 2 * MARGIN, H + 2 * MARGIN)


def render(hom: np.ndarray, canvas: np.ndarray = CANVAS, size=(W, H)) -> np.ndarray:
    """Frame in which a point p of the reference view (canvas centre crop) appears at ``hom @ p``."""
    margin_x, margin_y = (canvas.shape[1] - size[0]) / 2, (canvas.shape[0] - size[1]) / 2
    shift = np.array([[1.0, 0, -margin_x], [0, 1, -margin_y], [0, 0, 1]])
    return cv2.warpPerspective(canvas, hom @ shift, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def about_centre(linear: np.ndarray, tx: float = 0.0, ty: float = 0.0, size=(W, H)) -> np.ndarray:
    """3x3 homography applying a 2x2 ``linear`` part about the frame centre, then (tx, ty)."""
    c = np.array([(size[0] - 1) / 2, (size[1] - 1) / 2])
    m = np.eye(3)
    m[:2, :2] = linear
    m[:2, 2] = c - linear @ c + (tx, ty)
    return m


def rot(deg: float) -> np.ndarray:
    t = np.radians(deg)
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


def similarity(tx=0.0, ty=0.0, deg=0.0, s=1.0, size=(W, H)) -> np.ndarray:
    return about_centre(s * rot(deg), tx, ty, size)


def shaky_warps(n: int, seed: int = 1) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [similarity(*rng.uniform(-6, 6, 2), rng.uniform(-1.5, 1.5)) for _ in range(n)]


def pairs_from_path(path: np.ndarray) -> np.ndarray:
    """Pair homographies H_i = P_{i+1} P_i^-1, so that chaining them gives back the path."""
    return np.array([path[i + 1] @ np.linalg.inv(path[i]) for i in range(len(path) - 1)])


# ---------------------------------------------------------------- exact homographies


def test_rotation_deg_exact_and_vectorised():
    assert metrics.rotation_deg(similarity(10, -3, 5.0, 1.2)) == pytest.approx(5.0)
    angles = metrics.rotation_deg(np.stack([similarity(deg=d) for d in (-20, 0, 5)]))
    np.testing.assert_allclose(angles, [-20, 0, 5])


def test_cropping_and_distortion_of_exact_zoom():
    zoom = np.stack([similarity(s=1.1)] * 5)
    assert metrics.cropping_ratio(zoom) == pytest.approx(1 / 1.1)
    assert metrics.distortion_svd(zoom) == pytest.approx(1.0)
    assert metrics.cropping_ratio(np.stack([similarity(s=0.9)])) == 1.0  # zoom-out is capped


def test_svd_distortion_sees_shear_and_anisotropy_under_rotation_eig_does_not():
    shear = about_centre(np.array([[1.0, 0.1], [0.0, 1.0]]))[None]
    assert metrics.distortion_svd(shear) < 0.92
    assert metrics.distortion_eig(shear) == pytest.approx(1.0)  # both eigenvalues are 1
    for deg in (30, 90):
        aniso = about_centre(rot(deg) @ np.diag([1.2, 1.0]))[None]
        assert metrics.distortion_svd(aniso) == pytest.approx(1 / 1.2)
        assert metrics.distortion_eig(aniso) == pytest.approx(1.0)  # complex pair, equal moduli
    # without rotation both variants agree
    assert metrics.distortion_eig(about_centre(np.diag([1.2, 1.0]))[None]) == pytest.approx(1 / 1.2)


def test_chain_path_order_reproduces_the_path():
    rng = np.random.default_rng(3)
    path = np.stack([np.eye(3)] + [similarity(*rng.uniform(-20, 20, 2), rng.uniform(-10, 10), 1.05) for _ in range(6)])
    np.testing.assert_allclose(metrics.chain_path(pairs_from_path(path)), path, atol=1e-9)


def drift_path(n: int, jitter_px: float = 0.0, jitter_deg: float = 0.0, seed: int = 4) -> np.ndarray:
    rng = np.random.default_rng(seed)
    i = np.arange(n)
    tx = 30 * np.sin(2 * np.pi * i / (2 * n)) + jitter_px * rng.standard_normal(n)
    ty = 10 * np.sin(2 * np.pi * i / (3 * n)) + jitter_px * rng.standard_normal(n)
    deg = 2 * np.sin(2 * np.pi * i / (2 * n)) + jitter_deg * rng.standard_normal(n)
    path = np.stack([similarity(tx[k], ty[k], deg[k]) for k in range(n)])
    return np.einsum("nij,jk->nik", path, np.linalg.inv(path[0]))  # P_0 = I


def test_stability_smooth_beats_jittered_exact():
    smooth = metrics.stability_scores(pairs_from_path(drift_path(120)), W, H)
    shaky = metrics.stability_scores(pairs_from_path(drift_path(120, jitter_px=2.0, jitter_deg=0.3)), W, H)
    assert smooth[0] > 0.9
    assert smooth[0] > shaky[0] + 0.05
    assert smooth[1] > shaky[1] and smooth[2] > shaky[2]
    assert smooth[0] == pytest.approx((smooth[1] + smooth[2]) / 2)


def test_stability_of_a_static_path_is_one_and_short_paths_are_nan():
    assert metrics.stability_scores(np.stack([np.eye(3)] * 20), W, H) == (1.0, 1.0, 1.0)
    assert metrics.stability_scores_chained(np.stack([np.eye(3)] * 20)) == (1.0, 1.0, 1.0)
    # no successful pair: a path of one sample
    assert np.isnan(metrics.stability_scores(np.full((3, 3, 3), np.nan), W, H)[0])
    assert np.isnan(metrics.stability_scores_chained(np.full((3, 3, 3), np.nan))[0])


def test_residual_shake_zero_for_constant_pan_and_equals_white_jitter_rms():
    n = 400
    pan = np.stack([similarity(2.0 * k, 0.5 * k) for k in range(n)])
    assert metrics.residual_shake(pairs_from_path(pan), W, H) < 1e-9
    assert metrics.residual_shake_chained(pairs_from_path(pan)) < 1e-9
    rng = np.random.default_rng(5)
    jitter = 1.5 * rng.standard_normal((n, 2))
    shaky = np.stack([similarity(2.0 * k + jitter[k, 0], 0.5 * k + jitter[k, 1]) for k in range(n)])
    shaky = np.einsum("nij,jk->nik", shaky, np.linalg.inv(shaky[0]))
    true_rms = np.sqrt(np.mean(np.sum((jitter - jitter.mean(axis=0)) ** 2, axis=1)))
    measured = metrics.residual_shake(pairs_from_path(shaky), W, H)
    assert measured == pytest.approx(true_rms, rel=0.1)
    # pure translations: the chained and the per-pair paths agree
    chained = metrics.residual_shake_chained(pairs_from_path(shaky))
    assert chained == pytest.approx(measured, rel=1e-6)
    assert metrics.residual_shake_chained(pairs_from_path(shaky), px_scale=2.0) == pytest.approx(2 * chained)
    with pytest.raises(ValueError):
        metrics.residual_shake(pairs_from_path(pan), W, H, window=14)
    with pytest.raises(ValueError):
        metrics.residual_shake_chained(pairs_from_path(pan), window=14)


def test_failed_pair_is_skipped_not_frozen():
    pairs = pairs_from_path(np.stack([similarity(3.0 * k) for k in range(30)]))
    pairs[10] = np.nan
    assert len(metrics.chain_path(pairs)) == 29 and len(metrics.motion_path(pairs, W, H)) == 29
    assert metrics.residual_shake(pairs, W, H) < 1e-9  # a frozen step would show up as shake
    assert metrics.residual_shake_chained(pairs) < 1e-9


def test_failed_frames_are_skipped_and_counted():
    io = np.stack([similarity(s=1.1), np.full((3, 3), np.nan), np.eye(3), np.eye(3), np.eye(3)])
    oo = np.stack([np.eye(3)] * 4)
    scores = metrics.scores_from_homographies(io, oo, width=W, height=H)
    # the mean over the 4 scored frames; re-using frame 0's zoom for frame 1 would give less
    assert scores.cropping == pytest.approx((1 / 1.1 + 3) / 4)
    assert scores.n_failed_io == 1 and scores.n_failed_oo == 0
    assert scores.valid  # 80 % of the fits succeeded
    assert not metrics.scores_from_homographies(io, oo, width=W, height=H, min_valid_fraction=0.9).valid
    assert set(scores.as_dict()) == {f.name for f in metrics.dataclasses.fields(metrics.VideoScores)}


# ---------------------------------------------------------------- SIFT fits on frames


def fit(frame_a: np.ndarray, frame_b: np.ndarray):
    return homographies.fit_homography(homographies.extract_features(frame_a), homographies.extract_features(frame_b))


def test_extract_features_maps_points_back_to_full_resolution():
    frame = render(np.eye(3))
    big = cv2.resize(frame, (2 * W, 2 * H), interpolation=cv2.INTER_CUBIC)
    feat = homographies.extract_features(big, max_side=W)
    assert feat.factor == pytest.approx(0.5) and (feat.width, feat.height) == (2 * W, 2 * H)
    hom = homographies.fit_homography(homographies.extract_features(frame).rescaled(2 * W, 2 * H), feat)
    np.testing.assert_allclose(hom[:2, :2], np.eye(2), atol=0.005)
    np.testing.assert_allclose(hom[:2, 2], 0.0, atol=0.2)  # a pixel-centre slip would be ~0.5 px
    assert feat.points.dtype == np.float32 and feat.descriptors.shape[1] == 128


def test_rotation_recovered_from_sift_fit():
    base = similarity(4, -2)
    hom = fit(render(base), render(similarity(deg=5.0) @ base))
    assert metrics.rotation_deg(hom) == pytest.approx(5.0, abs=0.1)


def test_shear_lowers_svd_distortion_of_sift_fit():
    sheared = about_centre(np.array([[1.0, 0.1], [0.0, 1.0]]))
    hom = fit(render(np.eye(3)), render(sheared))
    assert metrics.distortion_svd(hom) < 0.93
    assert metrics.distortion_svd(hom) == pytest.approx(metrics.distortion_svd(sheared), abs=0.01)


def clustered_matches(n=30, seed=0):
    """A few matches in one corner of the frame (a dark road lit in one place), moved by a
    pure similarity with 1.5 px of matching noise."""
    rng = np.random.default_rng(seed)
    src = rng.uniform([10, 150], [110, 230], (n, 2))
    truth = similarity(3.0, -2.0, deg=1.0, s=1.01)
    dst = src @ truth[:2, :2].T + truth[:2, 2] + rng.normal(0, 1.5, (n, 2))
    descriptors = rng.normal(0, 1, (n, 128)).astype(np.float32)
    feat = lambda pts: homographies.FrameFeatures(pts.astype(np.float32), descriptors, W, H, 1.0)  # noqa: E731
    return feat(src), feat(dst), truth


def test_io_fit_prefers_the_similarity_that_explains_clustered_matches():
    a, b, truth = clustered_matches()
    hom = homographies.fit_homography(a, b)
    sim = homographies.fit_homography(a, b, prefer_similarity=True)
    assert metrics.distortion_svd(sim) == pytest.approx(1.0, abs=1e-9)  # a similarity has no distortion
    assert np.allclose(sim[2], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(sim[:2, 2], truth[:2, 2], atol=3.0)
    assert metrics.distortion_svd(hom) < metrics.distortion_svd(sim)  # what the free fit extrapolates


def test_io_fit_keeps_a_real_shear():
    sheared = about_centre(np.array([[1.0, 0.1], [0.0, 1.0]]))
    fa, fb = homographies.extract_features(render(np.eye(3))), homographies.extract_features(render(sheared))
    hom = homographies.fit_homography(fa, fb, prefer_similarity=True)
    assert metrics.distortion_svd(hom) == pytest.approx(metrics.distortion_svd(sheared), abs=0.01)


def test_constant_zoom_gives_cropping_and_unit_distortion():
    shake = shaky_warps(8)
    done = []
    scores = metrics.score_videos(
        (render(s) for s in shake), (render(similarity(s=1.1) @ s) for s in shake), progress=done.append
    )
    assert scores.cropping == pytest.approx(1 / 1.1, abs=0.01)
    assert scores.distortion == pytest.approx(1.0, abs=0.01)
    assert scores.valid and scores.n_frames == 8 and scores.n_failed_io == 0
    assert done == list(range(1, 9))


def test_crop_without_resize_back_is_a_zoom():
    """A smaller stabilized frame (the centre crop of 1/1.25 of the original) reads as a 1.25 zoom."""
    shake = shaky_warps(6)
    cw, ch = round(W / 1.25), round(H / 1.25)
    x0, y0 = (W - cw) // 2, (H - ch) // 2
    crops = (render(s)[y0 : y0 + ch, x0 : x0 + cw] for s in shake)
    scores = metrics.score_videos((render(s) for s in shake), crops)
    assert scores.cropping == pytest.approx(1 / 1.25, abs=0.01)
    assert scores.distortion > 0.98


def test_identity_video_scores_one():
    frames = [render(s) for s in shaky_warps(10)]
    exact = metrics.score_videos(frames, frames)
    assert exact.cropping == pytest.approx(1.0) and exact.distortion == pytest.approx(1.0)
    # re-encoded output: not byte-identical, so the fits are real
    jpeg = [cv2.imdecode(cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 90])[1], cv2.IMREAD_COLOR) for f in frames]
    scores = metrics.score_videos(frames, jpeg)
    assert scores.cropping == pytest.approx(1.0, abs=0.01)
    assert scores.distortion == pytest.approx(1.0, abs=0.01)
    assert scores.valid


def test_stability_smooth_beats_jittered_on_frames():
    n = 40
    smooth = [render(p) for p in drift_path(n)]
    shaky = [render(p) for p in drift_path(n, jitter_px=3.0, jitter_deg=0.5)]
    s_smooth = metrics.score_videos(smooth, smooth)
    s_shaky = metrics.score_videos(shaky, shaky)
    assert s_smooth.stability > s_shaky.stability + 0.1
    assert s_smooth.residual_shake_px < s_shaky.residual_shake_px


def test_blank_frames_fail_are_counted_and_not_replaced():
    shake = shaky_warps(10)
    originals = [render(s) for s in shake]
    grey = np.full((H, W, 3), 128, np.uint8)
    outputs = [grey if i in (2, 5, 8) else f for i, f in enumerate(originals)]
    io, oo = homographies.fit_video_homographies(originals, outputs)
    assert np.isnan(io[[2, 5, 8]]).all() and np.isfinite(io[[0, 1, 3, 4, 6, 7, 9]]).all()
    assert np.isnan(oo[[1, 2, 4, 5, 7, 8]]).all() and np.isfinite(oo[[0, 3, 6]]).all()
    bad = metrics.scores_from_homographies(io, oo, width=W, height=H)
    assert (bad.n_failed_io, bad.n_failed_oo, bad.valid) == (3, 6, False)

    last_blank = originals[:9] + [grey]
    good = metrics.score_videos(originals, last_blank)
    assert (good.n_failed_io, good.n_failed_oo, good.valid) == (1, 1, True)


def test_frame_count_mismatch_raises():
    frames = [render(np.eye(3))] * 3
    with pytest.raises(ValueError, match="fewer"):
        metrics.score_videos(frames, frames[:2])
    with pytest.raises(ValueError, match="more"):
        metrics.score_videos(frames[:2], frames)


def test_many_to_one_hub_matches_do_not_make_a_fit():
    """Regression: on hazy frames many keypoints matched one 'hub' descriptor and RANSAC
    returned a collapsing homography (distortion ~ 0). One match per target keypoint."""
    from pipeline.evaluation.homographies import FrameFeatures, fit_homography

    rng = np.random.default_rng(0)
    hub = rng.random(128).astype(np.float32) * 100
    others = rng.random((6, 128)).astype(np.float32) * 100
    pts_a = rng.uniform(0, 300, (36, 2)).astype(np.float32)
    desc_a = np.vstack([hub + rng.normal(0, 0.01, (30, 128)), others]).astype(np.float32)
    pts_b = np.vstack([[[150.0, 100.0]], rng.uniform(0, 300, (6, 2))]).astype(np.float32)
    desc_b = np.vstack([hub, others]).astype(np.float32)
    a = FrameFeatures(pts_a, desc_a, 320, 240, 1.0)
    b = FrameFeatures(pts_b, desc_b, 320, 240, 1.0)
    assert fit_homography(a, b) is None


def test_implausible_homographies_are_failed_fits_not_scores():
    from pipeline.evaluation.homographies import plausible_homography

    assert plausible_homography(np.eye(3), 640, 360)
    zoom = np.diag([1.2, 1.2, 1.0])
    assert plausible_homography(zoom, 640, 360)
    accident = np.array([[3.35, 0.30, -1241.0], [0.66, 3.20, -921.0], [0.0021, -0.0001, 1.0]])  # seen on rain
    assert not plausible_homography(accident, 478, 850)
    assert not plausible_homography(np.array([[1, 0, 0], [0, 1, 0], [0.002, 0, 1.0]]), 640, 360)


# ---------------------------------------------------------------- per-pair path vs the field's chain


def zoom_walk_pairs(n: int, zoom: float = 1.02, jitter_px: float = 1.5, seed: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of a forward walk: every pair zooms by ``zoom`` about the centre, plus white
    translation jitter of the output position (``jitter_px`` per axis). Returns (pairs, jitter)."""
    rng = np.random.default_rng(seed)
    jitter = jitter_px * rng.standard_normal((n, 2))
    path = np.stack([similarity(*jitter[k], s=zoom ** k) for k in range(n)])
    return pairs_from_path(path), jitter


def test_pair_motions_of_zoom_and_roll_about_the_centre_move_only_scale_and_angle():
    steps = metrics.pair_motions(np.stack([similarity(s=1.05), similarity(deg=2.0), similarity(3.0, -1.0),
                                           np.full((3, 3), np.nan)]), W, H)
    np.testing.assert_allclose(steps[0], [0, 0, 0, np.log(1.05)], atol=1e-12)
    np.testing.assert_allclose(steps[1], [0, 0, np.radians(2.0), 0], atol=1e-12)
    np.testing.assert_allclose(steps[2], [3.0, -1.0, 0, 0], atol=1e-12)
    assert np.isnan(steps[3]).all()


def test_forward_walk_chained_path_diverges_per_pair_path_does_not():
    """Regression (issue 13): on a forward walk the chained homographies compound the zoom and
    the chained residual shake reached 10^3-10^4 px; the per-pair path measures the jitter."""
    pairs, jitter = zoom_walk_pairs(300)
    true_rms = np.sqrt(np.mean(np.sum((jitter - jitter.mean(axis=0)) ** 2, axis=1)))
    shake = metrics.residual_shake(pairs, W, H)
    assert shake == pytest.approx(true_rms, rel=0.15)
    # 1.02^300 ~ 380x: the chained path's origin flies off by ~6e4 px, and its shake follows
    assert np.hypot(*metrics.chain_path(pairs)[-1, :2, 2]) > 1e4
    assert metrics.residual_shake_chained(pairs) > 20 * shake
    stab, st_t, st_r = metrics.stability_scores(pairs, W, H)
    assert 0.0 <= st_t <= 1.0 and st_r == 1.0  # no rotation at all
    scores = metrics.scores_from_homographies(np.stack([np.eye(3)] * (len(pairs) + 1)), pairs, width=W, height=H)
    assert scores.valid and np.isfinite(scores.residual_shake_px)
    assert scores.residual_shake_px == pytest.approx(shake)


def test_chained_variant_overflow_is_nan_and_does_not_invalidate():
    pairs = np.stack([similarity(s=2.9)] * 800)  # 2.9^800 overflows float64
    scores = metrics.scores_from_homographies(np.stack([np.eye(3)] * 801), pairs, width=W, height=H)
    assert np.isnan(scores.residual_shake_chained_px)
    assert scores.valid and np.isfinite(scores.residual_shake_px) and np.isfinite(scores.stability)


def test_residual_shake_counts_roll_and_zoom_jitter_at_the_corners():
    rng = np.random.default_rng(8)
    n = 200
    deg = 0.5 * rng.standard_normal(n)
    path = np.stack([similarity(deg=d) for d in deg])
    shake = metrics.residual_shake(pairs_from_path(path), W, H)
    # a roll of r rad about the centre moves the corners by r * half-diagonal
    half_diag = np.hypot((W - 1) / 2, (H - 1) / 2)
    expected = np.radians(deg - deg.mean()).std() * half_diag
    assert shake == pytest.approx(expected, rel=0.15)


def test_success_rate_counts_every_processed_video():
    from pipeline.core import tables

    rows = [{"method": "m", "condition": "rain", "valid": v, "stability": 0.9} for v in (True, False, True, None)]
    (rain, overall) = tables.condition_summary(rows)
    assert rain["success_rate"] == 0.5 and overall["success_rate"] == 0.5 and rain["videos"] == 4


# ---------------------------------------------------------------- SIFT fits of clips with a known path

from pipeline.evaluation.sample import textured_canvas  # noqa: E402

KW, KH = 320, 180
KNOWN_CANVAS = textured_canvas(KW * 3, KH * 3, seed=11)
OTHER_CANVAS = textured_canvas(KW * 3, KH * 3, seed=12)


def view(path_matrix: np.ndarray, canvas: np.ndarray = KNOWN_CANVAS, *, noise: float = 2.0, seed: int = 0) -> np.ndarray:
    """The frame in which the canvas centre crop's point p appears at ``path_matrix @ p``
    (cv2.warpAffine of the canvas), with a little sensor noise so that fits are real fits."""
    ox, oy = (canvas.shape[1] - KW) / 2, (canvas.shape[0] - KH) / 2
    to_frame = path_matrix @ np.array([[1.0, 0, -ox], [0, 1, -oy], [0, 0, 1]])
    frame = cv2.warpAffine(canvas, to_frame[:2], (KW, KH), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    if noise:
        rng = np.random.default_rng(seed)
        frame = np.clip(frame + rng.normal(0, noise, frame.shape), 0, 255).astype(np.uint8)
    return frame


def known_path_scores(path: np.ndarray, canvases=None) -> tuple[metrics.VideoScores, np.ndarray]:
    """Scores of a video that shows ``path`` (the output is its own original, so the fits are
    the pair fits) and the exact pair homographies."""
    canvases = canvases or [KNOWN_CANVAS] * len(path)
    frames = [view(p, c, seed=k) for k, (p, c) in enumerate(zip(path, canvases))]
    return metrics.score_videos(frames, frames), pairs_from_path(path)


def known(tx=0.0, ty=0.0, deg=0.0, s=1.0) -> np.ndarray:
    return similarity(tx, ty, deg, s, size=(KW, KH))


def test_static_clip_has_no_shake():
    scores, _ = known_path_scores(np.stack([np.eye(3)] * 30))
    assert scores.valid and scores.n_failed_oo == 0
    assert scores.residual_shake_px < 0.1


def test_constant_pan_has_no_shake_and_a_stable_path():
    path = np.stack([known(3.0 * k, 0.8 * k) for k in range(40)])
    scores, pairs = known_path_scores(path)
    exact = metrics.stability_scores(pairs, KW, KH)
    assert scores.valid and scores.n_failed_oo == 0
    assert scores.residual_shake_px < 0.15
    assert scores.stability_translation == pytest.approx(exact[1], abs=0.02)
    assert scores.stability_translation > 0.85


def test_forward_walk_with_zoom_measures_the_true_jitter():
    rng = np.random.default_rng(2)
    n = 40
    jitter, roll = 2.0 * rng.standard_normal((n, 2)), 0.3 * rng.standard_normal(n)
    path = np.stack([known(*jitter[k], deg=roll[k], s=1.012 ** k) for k in range(n)])
    scores, pairs = known_path_scores(path)
    truth = metrics.residual_shake(pairs, KW, KH)
    assert scores.valid
    assert truth > 1.0
    assert scores.residual_shake_px == pytest.approx(truth, rel=0.1, abs=0.15)
    assert scores.stability == pytest.approx(metrics.stability_scores(pairs, KW, KH)[0], abs=0.05)


def test_hard_cut_fails_one_pair_and_leaves_the_path_intact():
    n, cut = 40, 20
    path = np.stack([known(2.0 * k) for k in range(n)])
    scores, _ = known_path_scores(path, [KNOWN_CANVAS] * cut + [OTHER_CANVAS] * (n - cut))
    assert scores.n_failed_oo == 1 and scores.n_failed_io == 0
    assert scores.valid
    assert scores.residual_shake_px < 0.2


# ---------------------------------------------------------------- rain


def rainy(frame: np.ndarray, rng: np.random.Generator, *, veil: float = 0.55, alpha: float = 0.6,
          n_streaks: int = 350) -> np.ndarray:
    """A rain-like overlay: a veil (blend towards grey, as the Silver rain's light fog), then thin
    bright near-vertical streaks at new random places every frame, then sensor noise."""
    h, w = frame.shape[:2]
    out = cv2.addWeighted(frame, 1 - veil, np.full_like(frame, 150), veil, 0).astype(np.float32)
    layer = np.zeros((h, w), np.float32)
    for _ in range(n_streaks):
        x, y, length = rng.uniform(0, w), rng.uniform(-20, h), rng.uniform(8, 25)
        dx = rng.uniform(-0.15, 0.05) * length
        cv2.line(layer, (int(x), int(y)), (int(x + dx), int(y + length)), 1.0, 1, cv2.LINE_AA)
    out = out * (1 - alpha * layer[..., None]) + 230 * alpha * layer[..., None]
    return np.clip(out + rng.normal(0, 2, out.shape), 0, 255).astype(np.uint8)


def rain_pair_successes(frames, **extract) -> int:
    feats = [homographies.extract_features(f, **extract) for f in frames]
    return sum(homographies.fit_homography(a, b) is not None for a, b in zip(feats, feats[1:]))


def test_rain_streaks_over_a_veil_break_plain_sift_fits_and_deraining_fixes_them():
    """Why the Silver rain videos failed the metric (docs/metrics.md, "Rain"): streaks over a
    veiled, low-contrast scene are the strongest gradients, so they carry the keypoints and
    spoil the descriptors of the scene; they move on every frame, and the ratio test rejects
    nearly every match. Streaks alone, or the veil alone, do not break the fits."""
    rng = np.random.default_rng(0)
    n = 16
    clean = [view(known(2.0 * k, 0.7 * k), seed=k) for k in range(n)]
    rain = [rainy(f, rng) for f in clean]
    plain = dict(derain_px=0, contrast=0.04, stretch=False)  # SIFT as before: OpenCV's defaults on the grey frame
    assert rain_pair_successes(rain, **plain) <= (n - 1) // 2
    assert rain_pair_successes(rain) == n - 1
    assert rain_pair_successes([rainy(f, rng, veil=0.0) for f in clean], **plain) == n - 1
    assert rain_pair_successes([rainy(f, rng, alpha=0.0) for f in clean], **plain) == n - 1
    scores = metrics.score_videos(rain, rain)
    assert scores.valid and scores.n_failed_oo == 0


def test_deraining_flattens_thin_bright_lines_only():
    gray = np.full((40, 60), 80, np.uint8)
    gray[:, 10:12] = 220          # a streak 2 px wide
    gray[:, 30:50] = 200          # a wide bright block
    out = homographies.derain(gray, homographies.derain_width(60 * 8))
    assert (out[:, 10:12] == 80).all() and (out[:, 30:50] == 200).all()
    assert homographies.derain(gray, 1) is gray


# ---------------------------------------------------------------- the real clip folder (skipped without it)

from conftest import REAL_VIDEOS  # noqa: E402  (SYNTHSTAB_REAL_VIDEOS, or the folder beside a checkout)

from pipeline.core import clips as clip_folder  # noqa: E402
from pipeline.core import video_io  # noqa: E402

REAL_CLIPS = clip_folder.list_clips(REAL_VIDEOS) if REAL_VIDEOS is not None else []


@pytest.mark.slow
@pytest.mark.skipif(not REAL_CLIPS, reason="no real clips (set SYNTHSTAB_REAL_VIDEOS to a clip folder)")
@pytest.mark.parametrize("clip", REAL_CLIPS, ids=[c.key for c in REAL_CLIPS])
def test_every_real_clip_has_a_finite_valid_path(clip):
    """The first 30 frames of every real clip, scored as their own output: every pair fit is a
    real fit of consecutive frames, and the per-pair path scores are finite and valid."""
    frames = list(video_io.iter_frames(clip.path, max_frames=30))
    scores = metrics.score_videos(frames, frames)
    assert scores.valid, scores
    for key in metrics.VALIDITY_SCORES:
        assert np.isfinite(getattr(scores, key)), key
    assert scores.residual_shake_px < 0.25 * max(frames[0].shape[:2])


def test_stretch_contrast_maps_percentiles_to_the_full_range_and_never_lowers_contrast():
    rng = np.random.default_rng(1)
    dark = rng.integers(0, 20, (50, 80)).astype(np.uint8)
    out = homographies.stretch_contrast(dark)
    assert out.min() == 0 and out.max() == 255 and out.dtype == np.uint8
    assert (np.diff(out.ravel()[np.argsort(dark.ravel(), kind="stable")].astype(int)) >= 0).all()  # monotone
    full = np.zeros((50, 80), np.uint8)
    full[:, 40:] = 255
    assert homographies.stretch_contrast(full) is full


def test_scoring_restores_opencvs_thread_count():
    before = cv2.getNumThreads()
    frames = [render(s) for s in shaky_warps(4)]
    metrics.score_videos(frames, frames, workers=2)
    assert cv2.getNumThreads() == before


# --- repeatability: the scores of a fixed pair do not move ----------------------------------

#: ``score_videos`` of :func:`fixed_pair`, computed before the scoring was reorganised for
#: speed (the same numbers since; SIFT, the fits and the scores are deterministic).
FIXED_PAIR_SCORES = dict(
    cropping=0.8950426184891693, distortion=0.9999999999999998, distortion_eig=1.0,
    stability=0.8264771603392373, stability_translation=0.8322412947240331, stability_rotation=0.8207130259544417,
    residual_shake_px=0.10613638690255665, stability_chained=0.730851270216235,
    residual_shake_chained_px=0.12182717985880015, n_frames=40, n_failed_io=0, n_failed_oo=0, valid=True)


def fixed_pair() -> tuple[list[np.ndarray], list[np.ndarray]]:
    """A 40-frame 320x180 shaky clip and its ideal stabilization behind a fixed 1.12 zoom."""
    from pipeline.core import motion
    from pipeline.evaluation.sample import make_shaky_frames

    clip = make_shaky_frames(width=320, height=180, n_frames=40, seed=3)
    zoom = np.array([[1.12, 0, -0.06 * 319], [0, 1.12, -0.06 * 179], [0, 0, 1.0]])
    out = []
    for frame, m in zip(clip.frames, motion.additive_to_matrix(clip.camera, 320, 180)):
        warp = zoom @ np.linalg.inv(np.vstack([m, [0, 0, 1]]))
        out.append(cv2.warpAffine(frame, warp[:2], (320, 180), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT))
    return clip.frames, out


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_the_scores_of_a_fixed_pair_are_unchanged_whatever_the_threads(workers):
    original, stabilized = fixed_pair()
    got = metrics.score_videos(original, stabilized, workers=workers).as_dict()
    # rel 1e-12: equal to the last digit or two on any CPU; a different keypoint or fit moves them by far more
    assert got == {k: pytest.approx(v, rel=1e-12, abs=0) if isinstance(v, float) else v
                   for k, v in FIXED_PAIR_SCORES.items()}


def test_default_workers_follow_the_cores_and_bad_counts_are_refused(monkeypatch):
    from pipeline.evaluation import homographies

    monkeypatch.setattr(homographies.os, "sched_getaffinity", lambda pid: set(range(3)), raising=False)
    assert homographies.default_workers() == 3
    monkeypatch.setattr(homographies.os, "sched_getaffinity", lambda pid: set(range(64)), raising=False)
    assert homographies.default_workers() == homographies.MAX_DEFAULT_WORKERS
    with pytest.raises(ValueError, match="workers"):
        homographies.fit_video_homographies([CANVAS], [CANVAS], workers=0)
