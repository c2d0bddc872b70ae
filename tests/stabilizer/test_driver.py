import csv
import dataclasses

import numpy as np
import pytest

from pipeline.core import motion, video_io
from pipeline.core.errors import SynthstabError
from pipeline.estimation.factory import CLASSICAL_METHODS, make_estimator
from pipeline.estimation.protocol import MotionTrack, bridge_failures, estimate_motion
from pipeline.stabilizer.driver import stabilize_video, write_transforms_csv
from pipeline.stabilizer.plan import MIN_CROP_RATIO, check_crop_ratio, parse_crop, plan_stabilization


@pytest.mark.parametrize("method", CLASSICAL_METHODS)
def test_classical_estimators_recover_true_motion(shaky_clip, method):
    track = estimate_motion(shaky_clip.frames, make_estimator(method))
    assert track.n_frames == len(shaky_clip.frames)
    assert track.ok.mean() > 0.9
    err = np.abs(track.params - shaky_clip.pair_params)[track.ok]
    ref = motion.reference_length(320, 180)
    assert np.median(err[:, 0]) * ref < 0.5 and np.median(err[:, 1]) * ref < 0.5   # pixels
    assert np.median(err[:, 2]) < np.deg2rad(0.2)
    assert np.median(err[:, 3]) < 0.004


def test_failed_pairs_are_bridged_by_interpolation():
    params = np.array([[0.01, 0, 0, 1.0], [0, 0, 0, 1.0], [0.03, 0, 0, 1.0]])
    bridged = bridge_failures(params, np.array([True, False, True]))
    np.testing.assert_allclose(bridged[1], [0.02, 0, 0, 1.0])
    np.testing.assert_allclose(bridge_failures(params, np.zeros(3, bool)), np.tile(motion.IDENTITY, (3, 1)))


def test_failure_on_blank_frames_is_reported_not_fatal(shaky_clip):
    frames = list(shaky_clip.frames[:10])
    frames[4] = np.full_like(frames[4], 128)  # featureless: pairs (3,4) and (4,5) fail
    track = estimate_motion(frames, make_estimator("sift-ransac"))
    assert not track.ok[3] and not track.ok[4] and track.ok[0]
    assert np.all(np.isfinite(track.params))


def test_stabilized_path_is_smoother_than_the_shaky_one(shaky_clip):
    track = estimate_motion(shaky_clip.frames, make_estimator("klt"))
    plan = plan_stabilization(track, crop=0.8)
    output_path = plan.raw_path + plan.delta  # where each output frame's camera sits
    jitter = lambda p: np.abs(np.diff(p[:, :2], 2, axis=0)).mean()
    assert jitter(output_path) < 0.35 * jitter(plan.raw_path)
    assert plan.crop == 0.8 and plan.matrices.shape == (48, 2, 3)


def test_short_clips_work(shaky_clip, tmp_path):
    for n in (2, 3, 7):
        track = estimate_motion(shaky_clip.frames[:n], make_estimator("sift-ransac"))
        for smoothing in ("envelope_savgol", "l1", "gaussian"):
            plan = plan_stabilization(track, smoothing=smoothing)
            assert plan.matrices.shape == (n, 2, 3) and np.all(np.isfinite(plan.matrices))


def test_parse_crop():
    assert parse_crop("auto") == "auto" and parse_crop("0.9") == 0.9 and parse_crop(" AUTO ") == "auto"
    assert parse_crop(MIN_CROP_RATIO) == MIN_CROP_RATIO and parse_crop(1) == 1.0
    for bad in ("0", "1.5", "big", "nan", "inf", "0.05", "1e-300", 0.0999, -0.5, None, [0.9]):
        with pytest.raises(SynthstabError) as info:
            parse_crop(bad)
        message = str(info.value)  # one line, the CLI's bound, the value given
        assert "\n" not in message and "[0.1, 1]" in message and message.startswith("crop must be"), message


def test_library_calls_get_the_clis_crop_bounds():
    # Was: only the CLI refused --crop 1e-300 (a flat grey video); the library took it.
    n = 12
    track = MotionTrack(params=np.tile(motion.IDENTITY, (n - 1, 1)), ok=np.ones(n - 1, bool),
                        n_inliers=np.full(n - 1, 100), width=160, height=90)
    assert plan_stabilization(track, crop=0.9).crop == pytest.approx(0.9)
    for kwargs, name in (({"crop": 1e-300}, "crop"), ({"crop": "0.01"}, "crop"), ({"min_crop": 0.05}, "min_crop"),
                         ({"min_crop": float("nan")}, "min_crop"), ({"min_crop": 1.5}, "min_crop")):
        with pytest.raises(SynthstabError, match=rf"^{name} must be .*\[0\.1, 1\]"):
            plan_stabilization(track, **kwargs)
    with pytest.raises(SynthstabError, match="min_crop"):
        check_crop_ratio(0.0)
    assert check_crop_ratio("0.5", "--min-crop") == 0.5


def test_stabilize_video_end_to_end(shaky_video, tmp_path):
    path, clip = shaky_video
    out = tmp_path / "out.mp4"
    result = stabilize_video(path, out, motion_method="klt", crop="auto")
    info = video_io.probe_video(out)
    assert (info.width, info.height) == (320, 180)
    assert abs(info.fps - clip.fps) < 1e-6
    assert video_io.count_frames(out) == 48
    assert 0.8 <= result.plan.crop <= 1.0
    csv_path = tmp_path / "t.csv"
    write_transforms_csv(csv_path, result)
    rows = list(csv.DictReader(csv_path.open()))
    assert len(rows) == 48 and rows[-1]["pair_tx"] == ""
    assert {"raw_tx", "smooth_tx", "correction_log_s", "crop"} <= set(rows[0])


def test_a_shot_cut_is_detected_and_each_shot_is_smoothed_alone(shaky_clip):
    # Cuts come from appearance (measured as the frames are read), not from the size of the motion.
    from pipeline.evaluation.sample import make_shaky_frames
    from pipeline.stabilizer.cuts import appearance_similarity, find_cuts

    other = make_shaky_frames(width=320, height=180, n_frames=30, seed=9)  # a different "shot"
    frames = list(shaky_clip.frames[:30]) + list(other.frames)
    track = estimate_motion(frames, make_estimator("klt"))
    track.params[29] = [0.17, -0.1, 0.0, 0.87]  # what a tracker reports across a cut (seen on a real clip)
    similarity = appearance_similarity(frames)
    cuts = find_cuts(similarity)
    assert cuts[29] and cuts.sum() == 1
    plan = plan_stabilization(track, crop=0.8, similarity=similarity)
    assert plan.cuts[29] and plan.cuts.sum() == 1
    # The held path does not jump at the cut, and the second shot is smoothed as if alone.
    np.testing.assert_allclose(plan.raw_path[30], plan.raw_path[29])
    alone = motion.camera_path(track.params[30:])
    by_itself = plan_stabilization(dataclasses.replace(track, params=track.params[30:], ok=track.ok[30:],
                                                       n_inliers=track.n_inliers[30:]), crop=0.8)
    np.testing.assert_allclose(plan.smooth_path[30:] - plan.raw_path[30:], by_itself.smooth_path - alone, atol=1e-9)


def test_a_default_stabilization_imports_nothing_heavy_mid_run(shaky_video, tmp_path):
    """What a run imports it pays for holding the interpreter lock in a stage thread: the
    default path needs neither numpy.ma (np.median's and np.unique's first call), scipy nor torch."""
    import subprocess
    import sys

    path, _ = shaky_video
    code = ("import sys; from pipeline.stabilizer.driver import stabilize_video; "
            f"stabilize_video({str(path)!r}, {str(tmp_path / 'out.mp4')!r}); "
            "print(sorted(m for m in ('numpy.ma', 'scipy', 'torch') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
