"""The fill-quality benchmark: its truth is exact, the naive fills do what they say, the
measures and tables are right, and our fill beats black by far when the motion is exact."""

import json
import shutil

import numpy as np
import pytest

from pipeline import cli
from pipeline.core import geometry
from pipeline.core.atomic import strict_json_dumps
from pipeline.evaluation import fill_quality as fq
from pipeline.evaluation import fill_tables
from pipeline.evaluation import yardstick as Y
from pipeline.evaluation.sample import textured_canvas
from pipeline.evaluation.yardstick.rendering import still_trajectory

W, H, N = 96, 64, 14
SPEC = Y.MotionSpec(shake_px=24.0, shake_deg=1.5)  # at 270 px; ~6 px and 1.5 deg at 64 px: a real ring


@pytest.fixture(scope="module")
def world():
    """A textured still on the padded sensor: trajectory, scene, pad, clean padded frames, F_i."""
    traj = Y.make_trajectory(W, H, N, spec=SPEC, seed=4)
    pad = fq.pad_px(H)
    ex, ey = fq.sensor_footprint(traj, pad)
    canvas = textured_canvas(int(2 * ex) + 16, int(2 * ey) + 16, seed=3)
    scene = fq.fit_scene_to_sensor(Y.Scene("canvas", canvas, "test"), traj, pad)
    clean = fq.render_clean_sensor(scene, traj, pad)
    frames = still_trajectory(scene.image, traj).frames_at(np.arange(N))
    return traj, scene, pad, clean, frames


def _identity(n=N):
    return np.tile(np.eye(3), (n, 1, 1))


def test_the_padded_sensor_is_the_yardsticks_frame_plus_a_margin(world):
    traj, scene, pad, clean, _ = world
    assert pad == 8 and clean.shape == (N, H + 2 * pad, W + 2 * pad, 3)
    own = fq.crop_sensor(clean, pad)
    reference = Y.render_clean(scene, traj)  # the yardstick's own render of the same camera
    assert np.abs(own.astype(int) - reference.astype(int)).max() <= 1
    # the margin is real content, not a copy of the edge
    assert clean[:, :pad].std() > 10 and clean[:, :, -pad:].std() > 10


def test_with_an_identity_correction_the_truth_is_the_rendered_frame(world):
    traj, scene, pad, clean, frames = world
    frame_luma = fq.luma(fq.crop_sensor(clean, pad))
    truth, valid = fq.truth_luma(_identity(), width=W, height=H, pad=pad, sensor=clean)
    assert valid.all()
    assert np.abs(truth - frame_luma).max() < 1e-3  # B-spline interpolation is exact on the samples
    exact, valid = fq.truth_luma(_identity(), width=W, height=H, pad=pad, still=scene.image, frames=frames)
    assert valid.all()
    assert np.abs(exact - frame_luma).max() <= 0.5 + 1e-3  # the frame is the exact render, rounded


def test_the_weather_enters_the_truth_as_the_larger_sensor_recorded_it(world):
    traj, scene, pad, clean, _ = world
    rain = fq.render_sensor(scene, traj, "rain", pad, seed=4, clean=clean)
    again = fq.render_sensor(scene, traj, "rain", pad, seed=4, clean=clean)
    assert np.array_equal(rain, again)  # seeded
    truth, _ = fq.truth_luma(_identity(), width=W, height=H, pad=pad, sensor=rain)
    assert np.abs(truth - fq.luma(fq.crop_sensor(rain, pad))).max() < 1e-3
    assert np.abs(truth - fq.luma(fq.crop_sensor(clean, pad))).mean() > 5  # the rain is in it


def test_both_truths_agree_beyond_the_frame_edge(world):
    traj, scene, pad, clean, frames = world
    corrections = np.linalg.inv(traj.shake)  # the exact stabilization: the output is the intended view
    assert fq.uncovered(corrections[3], W, H).mean() > 0.02  # a ring the frame does not cover
    from_still, valid = fq.truth_luma(corrections, width=W, height=H, pad=pad, still=scene.image, frames=frames)
    from_sensor, valid2 = fq.truth_luma(corrections, width=W, height=H, pad=pad, sensor=clean)
    assert np.array_equal(valid, valid2) and valid.mean() > 0.99
    diff = np.abs(from_still - from_sensor)[valid]
    # a raster resampled vs the still sampled directly: ~45 dB on this sharp tiny canvas (54 dB on
    # a real still at 480x270), far above what any fill scores
    assert fq.psnr_of(float(np.sum(diff ** 2)), diff.size) > 42 and diff.mean() < 1.0
    # a sensor read one pixel off is far off: the comparison has teeth
    off, _ = fq.truth_luma(corrections, width=W, height=H, pad=pad - 1, sensor=clean)
    assert np.abs(off - from_still)[valid].mean() > 5


def test_our_fill_with_exact_motion_beats_every_naive_fill_by_far(world):
    traj, scene, pad, clean, frames = world
    planes = [fq.planes_from_bgr(f) for f in fq.crop_sensor(clean, pad)]
    corrections = np.linalg.inv(traj.shake)
    ours = fq.ours_fill(planes, corrections, fq.exact_pairs(frames))
    outputs = {fq.OURS: ours.y, **fq.naive_fills(planes, corrections)}
    truth, valid = fq.truth_luma(corrections, width=W, height=H, pad=pad, still=scene.image, frames=frames)
    scores = fq.score_clip(truth, valid, ours.filled, outputs, corrections @ geometry.homogeneous(frames))
    got = {k: v["psnr"] for k, v in scores["fills"].items()}
    assert scores["filled_fraction"] > 0.03
    assert got[fq.OURS] > 30
    assert got[fq.OURS] > got["black"] + 15
    assert all(got[fq.OURS] > got[k] + 3 for k in fq.NAIVE), got
    assert scores["fills"][fq.OURS]["ssim"] > max(scores["fills"][k]["ssim"] for k in fq.NAIVE)
    # with wrong motion (every pair the identity) the same fill is no longer good
    wrong = fq.ours_fill(planes, corrections, [np.eye(3)] * (N - 1))
    bad = fq.score_clip(truth, valid, wrong.filled, {fq.OURS: wrong.y}, corrections @ geometry.homogeneous(frames))
    assert bad["fills"][fq.OURS]["psnr"] < got[fq.OURS] - 5


def _ramp_planes(n=3, value=None):
    """I420 frames 32x16 whose luma is 10 + 4 x (or a constant), chroma 128."""
    y = np.tile((10 + 4 * np.arange(32)).astype(np.uint8), (16, 1)) if value is None else np.full((16, 32), value,
                                                                                                    np.uint8)
    planes = np.concatenate([y.reshape(-1), np.full(2 * 8 * 16, 128, np.uint8)]).reshape(24, 32)
    return [planes.copy() for _ in range(n)]


def _shift_x(dx):
    return np.array([[1.0, 0, dx], [0, 1.0, 0], [0, 0, 1.0]])


def test_the_naive_fills_do_what_they_say():
    planes = _ramp_planes()
    corrections = np.stack([np.eye(3), _shift_x(3), _shift_x(5)])  # the frame moves right: the left strip is bare
    out = fq.naive_fills(planes, corrections)
    y = fq.luma_plane(planes[0]).astype(int)
    for name in fq.NAIVE:
        assert np.array_equal(out[name][0], y), name  # nothing to fill in frame 0
        assert np.array_equal(out[name][1][:, 3:], y[:, :-3]), name  # the frame where it covers
    assert (out["black"][1][:, :3] == fq.BLACK_Y).all()
    assert (out["replicate"][1][:, :3] == y[:, :1]).all()  # the edge column, smeared
    # keep: the previous output frame's pixels at the same place (frame 1's own fill included)
    assert np.array_equal(out["keep"][1][:, :3], out["keep"][0][:, :3])
    assert np.array_equal(out["keep"][2][:, :3], out["keep"][1][:, :3])
    assert np.array_equal(out["keep"][2][:, 3:5], out["replicate"][1][:, 3:5])
    # keep starts black when the first frame already has a hole
    first = fq.naive_fills(planes[:1], _shift_x(3)[None])
    assert (first["keep"][0][:, :3] == fq.BLACK_Y).all()
    # inpaint: the hole of a flat frame is filled flat, the covered pixels are left alone
    flat = fq.naive_fills(_ramp_planes(1, value=90), _shift_x(4)[None])["inpaint"][0]
    assert np.abs(flat.astype(int) - 90).max() <= 2  # (Telea's gradient term leaves a level or two)
    ramp = fq.naive_fills(planes[:2], corrections[:2])["inpaint"][1]
    assert np.array_equal(ramp[:, 3:], y[:, :-3]) and not np.array_equal(ramp[:, :3], y[:, :3])


def test_flicker_is_motion_compensated(world):
    traj, scene, pad, clean, frames = world
    truth, valid = fq.truth_luma(_identity(), width=W, height=H, pad=pad, sensor=clean)
    filled = np.zeros((N, H, W), np.float32)
    filled[:, :, :12] = 1.0  # pretend the left strip was filled
    frozen = np.repeat(truth[:1], N, axis=0)  # a border that never moves while the world does
    s = fq.score_clip(truth, valid, filled, {"perfect": truth, "frozen": frozen}, geometry.homogeneous(frames), own="perfect")
    assert s["fills"]["perfect"]["psnr"] == float("inf")
    assert s["fills"]["perfect"]["flicker"] == pytest.approx(s["truth_flicker"])
    assert s["previous_truth_psnr"] > 25  # the world barely changes once its motion is compensated
    assert s["own"]["flicker"] < 3 * s["truth_flicker"] + 1  # the frame's own pixels, compensated
    assert s["fills"]["frozen"]["flicker"] > 3 * s["truth_flicker"]
    # uncompensated (a wrong output motion), the perfect output flickers too
    wrong = fq.score_clip(truth, valid, filled, {"perfect": truth}, _identity(), own="perfect")
    assert wrong["fills"]["perfect"]["flicker"] > 3 * s["truth_flicker"]


def _fake_results():
    def fills(ours):
        base = {"psnr": 20.0, "psnr_worst": 19.0, "psnr_beyond": 18.0, "psnr_beyond_worst": 17.5, "ssim": 0.8,
                "ssim_worst": 0.7, "flicker": 5.0, "flicker_worst": 6.0}
        return {fq.OURS: {**base, "psnr": ours, "psnr_worst": ours - 1, "flicker": 1.0, "flicker_worst": 1.5},
                fq.ORACLE: {**base, "psnr": None, "psnr_worst": None},
                **{k: dict(base) for k in fq.NAIVE}}

    def cell(ours):
        return {"scenes": 2, "filled_fraction": 0.04, "filled_fraction_worst": 0.05, "beyond_fraction": 0.02,
                "fills": fills(ours), "own": {"psnr": 40.0, "psnr_worst": 39.0, "flicker": 1.2, "flicker_worst": 1.3},
                "truth_flicker": 0.9, "truth_flicker_worst": 1.0, "previous_truth_psnr": 45.0,
                "previous_truth_psnr_worst": 44.0, "unscored_fraction": 0.0, "driver_max_diff": 0.0,
                "driver_output_psnr_db": 41.0, "interpolated": 0.0001, "sources": 12.0}

    return {"config": {"frames": 90, "width": 480, "height": 270, "motion": "learned"}, "scenes": [{}, {}],
            "summary": {"normal": cell(38.5), "rain": cell(21.0)}}


def test_the_tables_format_plain_and_markdown():
    results = _fake_results()
    plain = fill_tables.format_tables(results)
    md = fill_tables.format_tables(results, markdown=True)
    for text in (plain, md):
        assert "38.50 (37.50)" in text and "0.040" in text and "keep (vid.stab)" in text
        assert fill_tables.MISSING in text  # the oracle's missing PSNR is a dash, never None or nan
        assert "None" not in text and "nan" not in text
        assert "normal: ours 38.50 dB, +18.50 dB over the best naive fill" in text
        assert "at least 32 dB on clean frames" in text
        assert "rain: ours 21.00 dB, +1.00 dB" in text and "NOT 3 dB better" in text
        assert "45.00 (44.00)" in text and "previous frame would score 45.00 dB" in text
    assert "| normal | 0.040 | 38.50 (37.50) |" in md and "|---|" in md
    assert "|" not in plain.split("\n")[1]
    header = plain.split("\n")[1]
    assert header.split()[:3] == ["condition", "filled", "ours"]
    # strict JSON: an infinite PSNR (a perfect fill) is null
    assert json.loads(strict_json_dumps({"psnr": float("inf")})) == {"psnr": None}


def test_bad_options_are_one_line_errors(capsys):
    for argv, words in ((["--size", "481x270"], "even"), (["--size", "big"], "--size"),
                        (["--frames", "1"], "--frames"), (["--conditions", "hail"], "unknown condition"),
                        (["--motion", "nope"], "unknown motion"), (["--scenes", "0"], "--scenes"),
                        (["--lookahead", "soon"], "--lookahead")):
        assert cli.main(["fill-benchmark", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("synthstab: error:") and "\n" not in err and words in err, (argv, err)
    with pytest.raises(SystemExit) as exit_:
        cli.main(["fill-benchmark", "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert "--no-oracle" in text and "--markdown" in text and "--json" in text


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="the yardstick's input is encoded by the ffmpeg CLI")
def test_end_to_end_reproduces_the_stabilizers_fill(tmp_path, capsys):
    empty = tmp_path / "clips"
    empty.mkdir()  # no clips: textured canvases
    out = tmp_path / "fill.json"
    results = fq.run_fill_benchmark(conditions=["normal"], n_scenes=1, videos=empty, width=W, height=H, n_frames=24,
                                    spec=SPEC, motion_method="klt", json_path=out)
    assert "fill-benchmark: canvas0 / normal: filled" in capsys.readouterr().err  # the progress line
    row = results["rows"][0]
    assert row["driver"]["frames"] == 24 and row["driver"]["max_diff"] == 0 and row["driver"]["sources_differ"] == 0
    assert row["filled_fraction"] > 0.01
    f = row["fills"]
    assert f[fq.OURS]["psnr"] > f["black"]["psnr"] + 10
    assert json.loads(out.read_text())["summary"]["normal"]["scenes"] == 1
    assert "normal" in fill_tables.format_tables(results)
