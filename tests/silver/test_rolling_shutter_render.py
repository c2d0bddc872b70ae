"""Rolling-shutter Silver renders (:mod:`pipeline.silver.rolling_shutter`): a readout of 0 is
the global-shutter video bit for bit, the band truth is exact, the reprojection stays within
its measured error of rendering every row, and the check flags broken truth files."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core import motion
from pipeline.core.layout import SyntheticVideo
from pipeline.core.video_io import iter_frames
from pipeline.silver import generate
from pipeline.silver import rolling_shutter as rs
from pipeline.silver.camera import camera_trajectory, heading_pose
from pipeline.silver.ground_truth import exact_pair_motions
from pipeline.silver.recipe import sample_recipe

pytestmark = pytest.mark.slow  # renders

W, H = 96, 54


def _recipe(n_frames: int = 3):
    return sample_recipe(3, complexity=0.2, n_frames=n_frames, width=W, height=H)


@pytest.fixture(scope="module")
def world():
    from pipeline.silver.scene import build_world

    return build_world(_recipe())


@pytest.fixture(scope="module")
def renderer(world):
    from pipeline.silver.city.sky import sun_shadows
    from pipeline.silver.render import Renderer

    recipe = _recipe()
    track = camera_trajectory(recipe, world.route)
    with Renderer(world, track.K, W, H, shadows=sun_shadows(recipe)) as r:
        yield r


@pytest.fixture(scope="module")
def global_and_zero_readout(tmp_path_factory):
    recipe = _recipe()
    root = tmp_path_factory.mktemp("rs")
    generate.render_video(recipe, root / "global")
    info = rs.render_rolling_video(recipe, root / "rolling0", 0.0)
    return recipe, SyntheticVideo(root / "global"), SyntheticVideo(root / "rolling0"), info


def test_camera_times_keep_the_frame_poses_bit_identical(world):
    recipe = _recipe(n_frames=12)
    default = camera_trajectory(recipe, world.route)
    frames = np.arange(12) / recipe.fps
    explicit = camera_trajectory(recipe, world.route, times=frames)
    for name in ("poses", "smooth_poses", "times", "shake_rotation_deg", "shake_translation_m"):
        np.testing.assert_array_equal(getattr(default, name), getattr(explicit, name))
    # denser instants around them: the same camera at the frame instants
    dense = np.unique(np.concatenate([frames, np.linspace(0, frames[-1], 301)]))
    track = camera_trajectory(recipe, world.route, times=dense)
    np.testing.assert_array_equal(track.poses[np.searchsorted(dense, frames)], default.poses)
    # the random draws do not depend on the number of frames
    longer = camera_trajectory(_recipe(n_frames=20), world.route)
    np.testing.assert_array_equal(longer.poses[:12], default.poses)


def test_zero_readout_frame_is_the_global_render_bit_for_bit(world, renderer):
    recipe = _recipe()
    tl = rs.shutter_timeline(recipe, world.route, 0.0)
    track = camera_trajectory(recipe, world.route)
    np.testing.assert_array_equal(tl.mid_poses, track.poses)
    np.testing.assert_array_equal(tl.row_poses[1], np.broadcast_to(track.poses[1], (H, 4, 4)))
    bgr, depth, poses = rs.render_rolling_frame(renderer, tl.K, tl.row_poses[1], tl.band_poses[1], tl.band_times[1])
    ref_bgr, ref_depth = renderer.render(track.poses[1], float(track.times[1]))
    np.testing.assert_array_equal(bgr, ref_bgr)
    np.testing.assert_array_equal(depth, ref_depth)
    assert poses.shape == (H, 4, 4)


def test_zero_readout_video_matches_render_video(global_and_zero_readout):
    recipe, a, b, info = global_and_zero_readout
    assert info["frames"] == recipe.n_frames
    for fa, fb in zip(iter_frames(a.frames), iter_frames(b.frames), strict=True):
        np.testing.assert_array_equal(fa, fb)
    np.testing.assert_array_equal(generate.load_depth(a.folder), generate.load_depth(b.folder))
    cam_a, cam_b = generate.load_camera(a.folder), generate.load_camera(b.folder)
    for key in ("poses", "smooth_poses", "K", "times"):
        np.testing.assert_array_equal(cam_a[key], cam_b[key])
    assert float(cam_b["readout_s"]) == 0.0 and cam_b["row_times"].shape == (recipe.n_frames, H)
    assert b.recipe.read_text() == a.recipe.read_text() and b.static_mesh.is_file()


def test_zero_readout_bands_equal_the_exact_pair_motion(global_and_zero_readout):
    recipe, _, b, _ = global_and_zero_readout
    cam = generate.load_camera(b.folder)
    exact, _, _ = exact_pair_motions(cam["poses"], cam["K"], W, H, generate.load_depth(b.folder))
    with np.load(b.band_motion) as data:
        params, n_points = data["params"], data["n_points"]
        assert params.shape == (recipe.n_frames - 1, rs.BAND_COUNT_TRUTH, 4)
        np.testing.assert_allclose(data["global_params"], exact, rtol=0, atol=1e-12)
    assert (n_points > 0).all()
    np.testing.assert_allclose(params, np.broadcast_to(exact[:, None, :], params.shape), rtol=0, atol=1e-9)
    assert rs.check_band_motion(b.band_motion, n_frames=recipe.n_frames, n_bands=rs.BAND_COUNT_TRUTH) == []


def test_landing_at_one_pose_per_frame_is_the_exact_static_flow(renderer, world):
    from pipeline.silver.exact_flow import exact_static_flow_at

    track = camera_trajectory(_recipe(), world.route)
    _, depth = renderer.render(track.poses[0], 0.0)
    ys, xs = np.mgrid[0:H:3, 0:W:3].astype(np.float64)
    d = depth[ys.astype(int), xs.astype(int)]
    u, v, _, ok = rs.land_points(d.ravel(), xs.ravel(), ys.ravel(), np.broadcast_to(track.poses[0], (d.size, 4, 4)),
                                 np.broadcast_to(track.poses[1], (H, 4, 4)), track.K)
    flow = exact_static_flow_at(d, xs, ys, track.poses[0], track.poses[1], track.K).reshape(2, -1)
    assert ok.sum() > 0.5 * d.size and np.array_equal(ok, np.isfinite(flow[0]))
    np.testing.assert_allclose(u[ok] - xs.ravel()[ok], flow[0, ok], atol=1e-4)
    np.testing.assert_allclose(v[ok] - ys.ravel()[ok], flow[1, ok], atol=1e-4)


def test_a_swinging_pan_gives_each_band_the_shift_of_its_own_instants(renderer, world):
    """A pure yaw ``A sin(2 pi f t)`` (no translation, so depth does not matter): at its own
    centre row, band k of pair (0, 1) moves sideways by ``c f_px (yaw(t1 + r rows1 / H) -
    yaw(t0 + r rows0 / H))`` more than the pair's global motion at the mid-exposure instants
    does; ``c = 1 + mean(x^2) / f_px^2`` is the pan's perspective stretch over a row."""
    track = camera_trajectory(_recipe(), world.route)
    _, depth = renderer.render(track.poses[0], 0.0)
    eye, fps, readout = track.poses[0][:3, 3], 24.0, 1.0 / 30.0
    yaw = lambda t: 0.3 + np.deg2rad(1.5) * np.sin(2 * np.pi * 3.0 * t)  # noqa: E731

    def rows_at(frame, r):
        return np.stack([heading_pose(eye, yaw(t)) for t in rs.row_times([frame / fps], r, H)[0]])

    K = track.K
    fpx = K[0, 0]
    stretch = 1.0 + np.mean((np.arange(0, W, 2) - K[0, 2]) ** 2) / fpx ** 2   # grid_step 2
    for r in (0.0, readout):
        p0, p1 = rows_at(0, r), rows_at(1, r)
        mids = (heading_pose(eye, yaw(r / 2)), heading_pose(eye, yaw(1 / fps + r / 2)))
        truth = rs.band_truth(depth, p0, p1, K, reference_poses=mids, grid_step=2)
        assert (truth.n_points > 0).all()
        centres = np.column_stack([np.full(len(truth.rows0), K[0, 2]), truth.rows0, np.ones(len(truth.rows0))])
        at = lambda params: np.einsum("kij,kj->ki", motion.params_to_matrix(params, W, H), centres)  # noqa: E731
        measured = (at(truth.params) - at(np.broadcast_to(truth.global_params, truth.params.shape)))[:, 0]
        dyaw = yaw(1 / fps + r * truth.rows1 / H) - yaw(r * truth.rows0 / H)
        expected = stretch * fpx * (dyaw - (yaw(1 / fps + r / 2) - yaw(r / 2)))  # a left turn moves content right
        np.testing.assert_allclose(measured, expected, rtol=0.03, atol=0.005)
        if r == 0:
            assert np.ptp(truth.params, axis=0).max() < 1e-12
        else:
            assert np.ptp(expected) > 0.3  # a clearly row-dependent shift: the jello the bands must show
            assert np.all(np.diff(truth.rows0) > 0)


def test_reprojection_stays_within_its_measured_error(world, renderer):
    """Module docstring: 10 bands differ from rendering every row by 0.25 grey levels mean
    (worst frame 0.6; a global-shutter frame by 1.5), 0.02 px of misregistration."""
    recipe = _recipe()
    tl = rs.shutter_timeline(recipe, world.route, 1.0 / recipe.fps)
    bgr, depth, _ = rs.render_rolling_frame(renderer, tl.K, tl.row_poses[1], tl.band_poses[1], tl.band_times[1])
    ref, ref_depth = rs.render_rows_brute_force(renderer, tl.row_poses[1], tl.row_times[1])
    glob, _ = renderer.render(tl.mid_poses[1], float(tl.mid_times[1]))
    mad = np.abs(bgr.astype(float) - ref).mean()
    assert mad <= 0.8
    assert mad < 0.5 * np.abs(glob.astype(float) - ref).mean()
    both = (depth > 0) & (ref_depth > 0)
    assert ((depth > 0) != (ref_depth > 0)).mean() < 0.005
    assert np.median(np.abs(depth[both] - ref_depth[both]) / ref_depth[both]) < 1e-3


def test_rolling_video_files_and_the_check(tmp_path):
    recipe = _recipe()
    readout = 1.0 / 30.0
    rs.render_rolling_video(recipe, tmp_path, readout, render_bands=6)
    files = SyntheticVideo(tmp_path)
    cam = generate.load_camera(tmp_path)
    assert cam["row_times"].shape == (recipe.n_frames, H) and cam["band_poses"].shape == (recipe.n_frames, 6, 4, 4)
    np.testing.assert_allclose(cam["times"], np.arange(recipe.n_frames) / recipe.fps + readout / 2)
    assert len(list(iter_frames(files.frames))) == recipe.n_frames
    assert rs.check_band_motion(files.band_motion, n_frames=recipe.n_frames) == []
    with np.load(files.band_motion) as data:
        arrays = {k: data[k] for k in data.files}
    exact, _, _ = exact_pair_motions(cam["poses"], cam["K"], W, H, generate.load_depth(tmp_path))
    np.testing.assert_allclose(arrays["global_params"], exact, atol=1e-12)

    def problems(name, **changes):
        path = tmp_path / f"{name}.npz"
        np.savez(path, **{**arrays, **changes})
        return rs.check_band_motion(path, n_frames=recipe.n_frames)

    params = arrays["params"].copy()
    params[0, 3, 0] = np.nan
    assert any("non-finite" in p for p in problems("nan", params=params))
    moved = arrays["params"].copy()
    moved[1, :, 0] += 3.0 / motion.reference_length(W, H)  # every band of pair 1 three pixels off
    assert any("pair 1" in p for p in problems("moved", params=moved))
    assert any("shape" in p for p in problems("shape", rows0=arrays["rows0"][:, :-1]))
    assert problems("fine") == []
    broken = tmp_path / "broken.npz"
    broken.write_bytes(b"not a zip file")
    assert rs.check_band_motion(broken)
    assert rs.check_band_motion(tmp_path / "absent.npz")


def test_view_positions_follow_the_exact_flow_and_fix_the_own_view(renderer, world):
    from pipeline.silver.exact_flow import exact_static_flow_at

    track = camera_trajectory(_recipe(), world.route)
    _, depth = renderer.render(track.poses[0], 0.0)
    ys, xs = np.mgrid[1:H - 1:3, 1:W - 1:3].astype(np.float64)
    rows = np.broadcast_to(track.poses[0], (H, 4, 4))
    own = rs.view_positions(depth, xs.ravel(), ys.ravel(), rows, track.poses[0], track.K)
    np.testing.assert_allclose(own, np.column_stack([xs.ravel(), ys.ravel()]), atol=1e-6)  # sky included
    seen = rs.view_positions(depth, xs.ravel(), ys.ravel(), rows, track.poses[1], track.K)
    flow = exact_static_flow_at(depth[ys.astype(int), xs.astype(int)], xs, ys, track.poses[0], track.poses[1],
                                track.K).reshape(2, -1)
    ok = np.isfinite(flow[0])
    assert ok.sum() > 0.5 * ok.size
    np.testing.assert_allclose(seen[ok] - np.column_stack([xs.ravel(), ys.ravel()])[ok], flow.T[ok], atol=1e-4)


def test_the_truth_has_the_estimators_bands():
    from pipeline.estimation import rolling_shutter as estimator

    assert rs.BAND_COUNT_TRUTH == estimator.BAND_COUNT
    np.testing.assert_array_equal(estimator.band_centres(H), rs.band_centres(H, rs.BAND_COUNT_TRUTH))
