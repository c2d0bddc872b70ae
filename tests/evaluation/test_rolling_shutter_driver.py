"""The streaming pass corrects a rolling shutter by itself (``auto``), and leaves a global shutter alone."""

import numpy as np

from pipeline.core import video_io
from pipeline.evaluation.sample import textured_canvas
from pipeline.evaluation.yardstick import rolling_shutter as bed
from pipeline.evaluation.yardstick import rolling_shutter_run as run
from pipeline.evaluation.yardstick.registration import gray_frames
from pipeline.evaluation.yardstick.rendering import Scene, fit_scene, render_intended, required_still_size
from pipeline.stabilizer.driver import stabilize_video

W, H, N = 256, 144, 36


def _clip(tmp_path, readout_s: float, n_frames: int = N):
    traj = bed.make_rolling_trajectory(W, H, n_frames, readout_s=readout_s, seed=6)
    need_w, need_h = required_still_size(traj)
    scene = fit_scene(Scene("canvas", textured_canvas(need_w + 8, need_h + 8, seed=2), "test"), traj)
    video = tmp_path / f"in_{readout_s}.mp4"
    with video_io.VideoWriter(video, fps=30, width=W, height=H, crf=14) as writer:
        for f in bed.render_rolling_clean(scene, traj):
            writer.write(f)
    return video, traj, scene


def _wobble(out, traj, scene) -> float:
    decoded = gray_frames(np.stack(list(video_io.iter_frames(out))))
    refs = render_intended(scene, traj)
    return run.registered_measures(refs[::5], decoded[::5], None, W, H)["wobble_px"]


def test_auto_finds_a_30ms_readout_and_removes_most_of_the_wobble(tmp_path):
    video, traj, scene = _clip(tmp_path, 0.03)
    auto = stabilize_video(video, tmp_path / "auto.mp4")  # the default
    off = stabilize_video(video, tmp_path / "off.mp4", rolling_shutter="off")
    assert auto.rolling_rows and not off.rolling_rows
    assert abs(auto.readout_ms - 30.0) < 6.0
    assert off.readout_ms is None
    assert _wobble(tmp_path / "auto.mp4", traj, scene) < 0.5 * _wobble(tmp_path / "off.mp4", traj, scene)
    summary = auto.summary()
    assert summary["rolling_shutter_corrected"] and summary["readout_ms"] > 20


def test_a_global_shutter_clip_is_left_exactly_as_without_the_model(tmp_path):
    video, _, _ = _clip(tmp_path, 0.0)
    auto = stabilize_video(video, tmp_path / "auto.mp4", rolling_shutter="auto")
    off = stabilize_video(video, tmp_path / "off.mp4", rolling_shutter="off")
    assert not auto.rolling_rows
    assert auto.readout_ms is not None and auto.readout_ms <= 2.0
    np.testing.assert_array_equal(auto.plan.matrices, off.plan.matrices)


def test_a_known_readout_is_used_as_given(tmp_path):
    video, _, _ = _clip(tmp_path, 0.03)
    given = stabilize_video(video, tmp_path / "given.mp4", rolling_shutter="30")
    assert given.rolling_rows and abs(given.readout_ms - 30.0) < 1e-9


def test_the_rectified_rows_never_show_a_border(tmp_path):
    from pipeline.stabilizer import rs_warp

    video, _, _ = _clip(tmp_path, 0.03)
    result = stabilize_video(video, tmp_path / "auto.mp4")
    matrices, rows = result.row_corrections
    assert not any(rs_warp.border_rows(m, rows, W, H) for m in matrices)


def test_the_summary_line_says_why_a_readout_was_left(tmp_path, capsys):
    from pipeline.cli import main

    video, _, _ = _clip(tmp_path, 0.03, n_frames=80)  # the readout is estimated after 60 pairs
    assert main(["stabilize", str(video), "-o", str(tmp_path / "live.mp4"), "--lookahead", "0.5"]) == 0
    assert "rolling shutter" in (err := capsys.readouterr().err) and "--lookahead clip" in err
    assert main(["stabilize", str(video), "-o", str(tmp_path / "file.mp4")]) == 0
    assert "ms corrected" in capsys.readouterr().err
