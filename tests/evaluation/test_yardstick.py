"""The exact yardstick: the measure itself is exact, overlays are deterministic, registration
agrees with the analytic maps, and a real tracker scores well below the input."""

import json
import math

import cv2
import numpy as np
import pytest

from pipeline.core import geometry, motion, video_io
from pipeline.evaluation import baselines
from pipeline.evaluation import yardstick as Y
from pipeline.evaluation.sample import textured_canvas
from pipeline.evaluation.yardstick import conditions, registration, rendering

W, H, N = 160, 90, 30


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A 160x90, 30-frame clip of a textured still: trajectory, scene, clean frames, references, video."""
    traj = Y.make_trajectory(W, H, N, seed=5)
    need_w, need_h = Y.required_still_size(traj)
    scene = Y.fit_scene(Y.Scene("canvas", textured_canvas(need_w + 8, need_h + 8, seed=2), "test"), traj)
    assert scene.image.shape[1] >= need_w and scene.image.shape[0] >= need_h  # the camera never leaves it
    clean = Y.render_clean(scene, traj)
    refs = Y.render_intended(scene, traj)
    video = tmp_path_factory.mktemp("yardstick") / "clean.mp4"
    with video_io.VideoWriter(video, fps=30, width=W, height=H, crf=12) as writer:
        for f in clean:
            writer.write(f)
    return traj, scene, clean, refs, video


def corner_rms(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) RMS over the four corners of the distance between two map sequences."""
    return np.sqrt(np.mean(geometry.corner_distances(a, b, W, H) ** 2, axis=1))


def _zoom(z: float) -> np.ndarray:
    return motion.params_to_matrix(np.array([0.0, 0.0, 0.0, z]), W, H)


def test_high_pass_removes_constant_velocity_and_keeps_fast_shake():
    t = np.arange(100.0)
    assert np.allclose(geometry.high_pass(3.0 + 0.7 * t, Y.HP_WINDOW), 0.0, atol=1e-9)
    # A 5-frame period: 3 whole periods in the 15-frame window, so the average is 0 inside.
    a = 2.0
    maps = np.tile(np.eye(3), (100, 1, 1))
    maps[:, 0, 2] = a * np.sin(2 * np.pi * t / 5)
    shake = Y.residual_measures(maps, W, H)["shake_px"]
    assert shake == pytest.approx(a / math.sqrt(2), rel=0.05)


def test_a_fixed_crop_scores_zero_and_the_input_scores_its_injected_shake(tiny):
    traj = tiny[0]
    perfect = Y.residual_measures(np.tile(_zoom(1.1), (N, 1, 1)), W, H)
    assert perfect["shake_px"] < 1e-9 and perfect["roll_deg"] < 1e-9 and perfect["zoom"] == pytest.approx(1.1)
    measured = Y.residual_measures(traj.shake, W, H)
    # Injected: the RMS corner displacement of the shake about its mean (the high-pass keeps
    # most of a 1.5-8 Hz shake; it cannot keep all of it on 30 frames).
    q = np.column_stack([geometry.frame_corners(W, H), np.ones(4)])
    disp = np.einsum("nij,kj->nki", traj.shake[:, :2], q) - q[None, :, :2]
    injected = float(np.sqrt(np.mean(np.sum((disp - disp.mean(axis=0)) ** 2, axis=-1))))
    assert 0.6 * injected < measured["shake_px"] <= 1.05 * injected
    assert measured["shake_px"] > 1.0 and measured["zoom"] == pytest.approx(1.0, abs=0.01)


def test_registration_of_intended_and_shaky_views_is_exact(tiny):
    traj, scene, clean, refs, _ = tiny
    # A perfect stabilizer's output: the intended views behind a fixed 1.1 zoom.
    zoom = _zoom(1.1)
    gray = cv2.cvtColor(scene.image, cv2.COLOR_BGR2GRAY)
    still = rendering.still_trajectory(scene.image, traj)
    outputs = Y.render_exact(rendering.spline_coefficients(gray), geometry.homogeneous(zoom)[None] @ still.intended,
                             W, H)[..., 0]
    perfect = Y.register_outputs(refs, outputs)
    assert corner_rms(perfect, np.tile(zoom, (N, 1, 1))).max() < 0.01
    assert Y.residual_measures(perfect, W, H)["shake_px"] < 0.01
    # The shaky input itself, registered, scores what the known shake scores.
    shaky = Y.register_outputs(refs, registration.gray_frames(clean))
    assert corner_rms(shaky, traj.shake).max() < 0.02
    assert Y.residual_measures(shaky, W, H)["shake_px"] == pytest.approx(
        Y.residual_measures(traj.shake, W, H)["shake_px"], abs=0.01)


def test_overlays_change_pixels_and_are_deterministic_per_seed(tiny):
    traj, scene, clean, _, _ = tiny
    assert np.array_equal(Y.render_condition(scene, traj, "normal", seed=1, clean=clean), clean)
    assert np.array_equal(Y.render_condition(scene, traj, "clean", seed=1, clean=clean), clean)  # an alias, read
    for condition in ("fog", "rain", "snow", "night"):
        a = Y.render_condition(scene, traj, condition, seed=1, clean=clean)
        assert a.shape == clean.shape and a.dtype == np.uint8
        assert np.abs(a.astype(int) - clean).mean() > 5, condition
        assert np.array_equal(a, Y.render_condition(scene, traj, condition, seed=1, clean=clean)), condition
        assert not np.array_equal(a, Y.render_condition(scene, traj, condition, seed=2, clean=clean)), condition
    fog = Y.render_condition(scene, traj, "fog", seed=1, clean=clean)
    assert fog.std() < 0.3 * clean.std()  # contrast crushed
    night = Y.render_condition(scene, traj, "night", seed=1, clean=clean)
    assert night.mean() < 0.4 * clean.mean()


def test_klt_on_clean_footage_scores_well_below_the_input_and_registration_agrees(tiny, tmp_path):
    traj, scene, clean, refs, video = tiny
    measures, extra = Y.measure_ours("klt", video, tmp_path, traj, clean=clean, references=refs, check_output=True)
    assert measures["shake_px"] < 0.4 * Y.residual_measures(traj.shake, W, H)["shake_px"]
    assert 1.0 < measures["zoom"] < 1.2 and extra["border"] == 0.0
    # The registration vid.stab's outputs go through agrees with the exact composition.
    assert extra["registration_check_px"]["rms"] < 0.05 and extra["registration_check_px"]["failed"] == 0
    assert extra["registered"]["shake_px"] == pytest.approx(measures["shake_px"], abs=0.03)
    # The encoded output is plan.matrices applied (up to H.264 noise): the contract the
    # exact measure rests on.
    assert extra["output_check_px"]["rms"] < 0.15 and extra["output_check_px"]["failed"] == 0


@pytest.mark.skipif(not baselines.has_vidstab(), reason="ffmpeg lacks vid.stab")
def test_vidstab_replay_is_registered_and_its_border_read(tiny, tmp_path):
    traj, scene, clean, refs, video = tiny
    measures, extra = Y.measure_vidstab(video, tmp_path, traj, clean, refs)
    assert measures["failed"] == 0
    assert measures["shake_px"] < 0.5 * Y.residual_measures(traj.shake, W, H)["shake_px"]
    assert measures["zoom"] >= 1.0 and 0.0 <= extra["border"] <= 1.0
    # The rim mask (vid.stab's own pixels) and the registered maps agree on the border.
    assert extra["border_mask"] >= extra["border"] - 1.5 / N  # the rim mask is the stricter of the two


def test_run_yardstick_writes_strict_json_and_a_table(tmp_path, capsys):
    empty = tmp_path / "no-clips"
    empty.mkdir()
    out = tmp_path / "yardstick.json"
    results = Y.run_yardstick(methods=["klt"], conditions=["clean", "fog"], n_scenes=1, videos=empty, width=W,
                              height=H, n_frames=N, json_path=out)

    def refuse(name):
        raise AssertionError(f"non-strict JSON: {name}")

    data = json.loads(out.read_text(), parse_constant=refuse)
    assert data["scenes"][0]["key"] == "canvas0"
    assert {(r["method"], r["condition"]) for r in data["rows"]} == {
        (m, c) for m in ("input", "klt") for c in ("normal", "fog")}  # the alias "clean" is written "normal"
    assert data["config"]["conditions"] == ["normal", "fog"]
    assert data["summary"]["klt"]["normal"]["shake_px"] < data["summary"]["input"]["normal"]["shake_px"]
    assert results["registration_check"]["rms_px"] < 0.05
    printed = capsys.readouterr().out
    assert "| method | normal | fog |" in printed and "| klt |" in printed


@pytest.mark.skipif(not baselines.has_vidstab(), reason="no ffmpeg")
def test_the_degraded_input_is_encoded_reproducibly(tiny, tmp_path):
    clean = tiny[2]
    a = Y.write_input(clean, tmp_path / "a.mp4")
    b = Y.write_input(clean, tmp_path / "b.mp4")
    assert a.read_bytes() == b.read_bytes()
    decoded = np.stack(list(video_io.iter_frames(a)))
    assert decoded.shape == clean.shape and np.abs(decoded.astype(int) - clean).mean() < 6


def test_a_motion_blurred_frame_registers_at_its_exposures_mean_pose():
    """The night's truth: a frame averaged over its exposure shows the mean of the exposure's
    poses (what registration finds), not the pose at mid-exposure; sharp frames keep theirs."""
    w, h = 320, 180  # the yardstick's shake at this size: the two truths ~0.1 px apart
    traj = Y.make_trajectory(w, h, N, seed=5)
    scene = Y.fit_scene(Y.Scene("canvas", textured_canvas(*[s + 8 for s in Y.required_still_size(traj)], seed=2),
                                "test"), traj)
    offsets = conditions.exposure_offsets("night")
    assert conditions.motion_blurred("night-codec") and not conditions.motion_blurred("rain")
    assert conditions.exposure_offsets("fog").tolist() == [0.0]
    assert np.array_equal(Y.seen_shake(traj, "rain"), traj.shake)
    still = rendering.still_trajectory(scene.image, traj)
    gray = cv2.cvtColor(scene.image, cv2.COLOR_BGR2GRAY).astype(np.float32)
    blurred = np.stack([Y.render_views(gray, still.frames_at(i + offsets), w, h).mean(axis=0) for i in range(N)])
    registered = Y.register_outputs(Y.render_intended(scene, traj), blurred)

    def rms(a, b):
        return np.sqrt(np.mean(geometry.corner_distances(a, b, w, h) ** 2, axis=1)).mean()

    to_seen, to_instant = rms(registered, Y.seen_shake(traj, "night")), rms(registered, traj.shake)
    assert to_seen < 0.03 and to_instant > 4 * to_seen
