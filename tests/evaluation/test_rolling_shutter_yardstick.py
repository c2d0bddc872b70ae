"""The rolling-shutter yardstick: exact rolling renders, the wobble measure (analytic and
registered agree), and the rolling-shutter-aware method against a per-frame similarity."""

import numpy as np
import pytest

from pipeline.core import video_io
from pipeline.evaluation.sample import textured_canvas
from pipeline.evaluation.yardstick import rolling_shutter as bed
from pipeline.evaluation.yardstick import rolling_shutter_run as run
from pipeline.evaluation.yardstick.conditions import exposure_offsets, seen_shake
from pipeline.evaluation.yardstick.measures import residual_measures
from pipeline.evaluation.yardstick.registration import gray_frames, register_outputs
from pipeline.evaluation.yardstick.rendering import Scene, fit_scene, render_clean, render_intended, required_still_size

W, H, N = 160, 90, 12


def _scene(traj):
    need_w, need_h = required_still_size(traj)
    return fit_scene(Scene("canvas", textured_canvas(need_w + 8, need_h + 8, seed=2), "test"), traj)


def test_global_shutter_render_is_the_yardstick_render():
    traj = bed.make_rolling_trajectory(W, H, 4, readout_s=0.0, seed=1)
    scene = _scene(traj)
    rolling = bed.render_rolling_clean(scene, traj)
    assert rolling.shape == (4, H, W, 3) and rolling.dtype == np.uint8
    np.testing.assert_array_equal(rolling, render_clean(scene, traj))


def test_rolling_rows_are_exposed_later_down_the_frame():
    traj = bed.make_rolling_trajectory(W, H, 4, readout_s=0.03, seed=1)
    times = traj.row_times(2, np.array([0, H // 2, H]))
    np.testing.assert_allclose(times, [2.0, 2.0 + 0.9 * (H // 2) / H, 2.9])  # 30 ms at 30 fps: 0.9 frames
    maps = traj.row_maps(2)
    assert maps.shape == (H, 3, 3)
    np.testing.assert_allclose(maps[0], traj.frames_at([2.0])[0])
    assert not np.allclose(maps[0], maps[-1])


def test_wobble_is_zero_without_a_rolling_shutter_and_grows_with_readout():
    values = [bed.analytic_measures(bed.make_rolling_trajectory(W, H, 40, readout_s=ms / 1000, seed=2),
                                    lambda i, q: q)["wobble_px"] for ms in (0, 15, 30)]
    assert values[0] < 1e-9
    assert 0.15 < values[1] < values[2]
    assert values[2] == pytest.approx(2 * values[1], rel=0.2)  # nearly linear in the readout


def test_a_per_frame_similarity_leaves_the_wobble():
    traj = bed.make_rolling_trajectory(W, H, 40, readout_s=0.03, seed=2)
    rng = np.random.default_rng(0)
    mats = np.tile(np.array([[1.1, 0.0, -8.0], [0.0, 1.1, -4.5]]), (N * 4, 1, 1))
    mats[:, :, 2] += rng.normal(0, 2, (len(mats), 2))
    before = bed.analytic_measures(traj, lambda i, q: q)["wobble_px"]
    after = bed.analytic_measures(traj, bed.similarity_backward(mats))["wobble_px"]
    # the zoom magnifies each row's offset by 1.1 but shows rows exposed over 1 / 1.1 of the
    # readout: the wobble stays, nothing of it is removed
    assert after == pytest.approx(before, rel=0.05)


def test_a_blurred_frames_truth_is_its_exposures_mean_in_both_beds():
    """A night frame (sub-frames averaged) shows its exposure's mean pose: the rolling bed's
    analytic measure with the exposure's offsets reads what the yardstick's does."""
    traj = bed.make_rolling_trajectory(W, H, 40, readout_s=0.0, seed=2)
    offsets = exposure_offsets("night")
    blurred = bed.analytic_measures(traj, lambda i, q: q, offsets)
    assert blurred["shake_px"] == pytest.approx(residual_measures(seen_shake(traj, "night"), W, H)["shake_px"],
                                                rel=0.02)
    assert blurred["shake_px"] < 0.99 * bed.analytic_measures(traj, lambda i, q: q)["shake_px"]  # fast shake averaged
    assert blurred["wobble_px"] < 1e-6  # a mean of similarities is one: no wobble from the blur


def test_registered_band_displacements_match_the_analytic_ones():
    """What vid.stab's measure rests on. Registration weighs the frame's similarity by the
    texture, the analytic measure by a uniform grid: on a field that is no similarity the
    two differ a little, so bands agree to a few tenths and the wobble to ~10 %."""
    traj = bed.make_rolling_trajectory(W * 2, H * 2, N, readout_s=0.03, seed=4)
    scene = _scene(traj)
    gray = gray_frames(bed.render_rolling_clean(scene, traj)).astype(np.float64)
    refs = render_intended(scene, traj)
    q, v = bed.view_correspondences(traj, lambda i, q: q)
    _, analytic = bed.band_displacements(q, v, traj.width, traj.height)
    measured = np.stack([bed.register_bands(r, g, m) for r, g, m in zip(refs, gray, register_outputs(refs, gray))])
    a = analytic - analytic.mean(axis=1, keepdims=True)
    m = measured - measured.mean(axis=1, keepdims=True)
    assert np.abs(a).max() > 0.5  # there is wobble to measure
    assert np.sqrt(np.mean((a - m) ** 2)) < 0.25
    assert bed.wobble_px(measured) == pytest.approx(bed.wobble_px(analytic), rel=0.1)


def test_stabilize_rolling_shutter_removes_the_wobble_and_finds_the_readout(tmp_path):
    """End to end on a small 30 ms clip: the default's global motions, our bands and per-row warp."""
    traj = bed.make_rolling_trajectory(256, 144, 36, readout_s=0.03, seed=6)
    scene = _scene(traj)
    frames = bed.render_rolling_clean(scene, traj)
    video = tmp_path / "in.mp4"
    with video_io.VideoWriter(video, fps=30, width=256, height=144, crf=14) as writer:
        for f in frames:
            writer.write(f)
    out = tmp_path / "out.mp4"
    result = run.stabilize_rolling_shutter(video, output=out)
    assert result.matrices.shape == (36, len(result.rows), 2, 3)
    assert abs(result.readout_ms(30) - 30) < 5
    ours = bed.analytic_measures(traj, result.backward)
    plain = bed.analytic_measures(traj, bed.similarity_backward(result.plan.matrices))
    assert ours["wobble_px"] < 0.4 * plain["wobble_px"]
    assert ours["shake_px"] < 0.5 * bed.analytic_measures(traj, lambda i, q: q)["shake_px"]
    # the written video is those maps applied: registered like vid.stab's, it shows the same wobble
    decoded = gray_frames(np.stack(list(video_io.iter_frames(out))))
    assert len(decoded) == 36
    refs = render_intended(scene, traj)
    registered = run.registered_measures(refs[::5], decoded[::5], None, 256, 144)
    assert registered["wobble_px"] < 0.4 * plain["wobble_px"]
    assert abs(registered["wobble_px"] - ours["wobble_px"]) < 0.1, (registered, ours)
