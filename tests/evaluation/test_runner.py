"""Evaluated methods: the registry, the camera-path error, and the held-out synthetic assets."""

import json
import math

import dagster as dg
import numpy as np
import pytest

from pipeline.core import geometry, motion
from pipeline.core.errors import SynthstabError
from pipeline.core.layout import SHIPPED_WEIGHTS
from pipeline.evaluation import runner as evaluation

W, H = 320, 180


# ---------------------------------------------------------------- the registry


def test_registry_names_ours_the_paper_ablations_and_baselines():
    assert list(evaluation.METHODS)[:1] == ["ours"]
    assert {"ours", "paper", "single-network", "sift-affine", "more-data", "no-flow", "l1-smoothing",
            "grundmann-l1", "klt", "vidstab", "vidstab-python"} <= set(evaluation.METHODS)
    m = evaluation.METHODS
    assert (m["ours"].motion, m["ours"].smoothing) == ("learned", "envelope_savgol")
    assert (m["l1-smoothing"].motion, m["l1-smoothing"].smoothing) == ("learned", "l1")
    assert (m["paper"].motion, m["more-data"].motion, m["no-flow"].motion, m["single-network"].motion) == (
        "learned-paper", "learned-vsac65", "learned-noflow", "learned-single")
    assert m["grundmann-l1"].smoothing == "l1" and m["sift-affine"].motion == "sift-ransac"
    assert m["vidstab"].kind == evaluation.FFMPEG_VIDSTAB


def test_bare_estimator_names_resolve_and_unknown_names_fail():
    spec = evaluation.resolve_method("orb-ransac", smoothing="gaussian")
    assert (spec.motion, spec.smoothing, spec.kind) == ("orb-ransac", "gaussian", evaluation.STABILIZER)
    with pytest.raises(SynthstabError, match="unknown method"):
        evaluation.resolve_method("nope")


def test_methods_without_their_dependencies_are_skipped_with_a_reason(tmp_path, monkeypatch):
    monkeypatch.setattr(evaluation.baselines, "has_vidstab", lambda: False)
    real_find_spec = evaluation.importlib.util.find_spec
    monkeypatch.setattr(evaluation.importlib.util, "find_spec",
                        lambda name, *a: None if name == "vidstab" else real_find_spec(name, *a))
    runnable, skipped = evaluation.available_methods(weights=tmp_path)  # an empty weights folder
    assert set(runnable) == {"sift-affine", "grundmann-l1", "klt"}
    assert "not trained" in skipped["ours"] and "f_fit.pt" in skipped["ours"]
    assert "vid.stab" in skipped["vidstab"] and "not installed" in skipped["vidstab-python"]
    (tmp_path / "f_fit.pt").write_bytes(b"")  # availability is the presence of the checkpoints
    runnable, skipped = evaluation.available_methods(["ours", "l1-smoothing", "paper", "klt"], weights=tmp_path)
    assert list(runnable) == ["ours", "l1-smoothing", "klt"] and list(skipped) == ["paper"]


# ---------------------------------------------------------------- camera-path error


def shake(n: int, seed: int = 0) -> np.ndarray:
    """(n-1, 4) pair motions: a slow pan with jitter in every parameter."""
    rng = np.random.default_rng(seed)
    add = np.column_stack([0.004 + rng.normal(0, 0.006, n - 1), rng.normal(0, 0.006, n - 1),
                           rng.normal(0, 0.004, n - 1), rng.normal(0, 0.002, n - 1)])
    return motion.from_additive(add)


@pytest.mark.parametrize("smoothing", ["envelope_savgol", "l1"])
def test_exact_corrections_have_zero_path_error(smoothing):
    true = shake(60)
    ideal = evaluation.true_plan(true, W, H, smoothing=smoothing, crop=0.85)
    assert np.abs(ideal.delta).max() > 1e-3  # there is shake to remove
    assert evaluation.path_error_px(ideal.delta, true, W, H, smoothing=smoothing, crop=0.85) == pytest.approx(
        0.0, abs=1e-9)


def test_perturbed_corrections_cost_their_displacement_in_pixels():
    true = shake(60, seed=1)
    ideal = evaluation.true_plan(true, W, H, smoothing="envelope_savgol", crop=0.9).delta
    # a translation error of e short sides moves every corner by e * min(W, H) pixels
    e = 0.01
    signs = np.where(np.arange(len(ideal)) % 2 == 0, 1.0, -1.0)
    off = ideal + np.column_stack([e * signs, np.zeros((len(ideal), 3))])
    assert evaluation.path_error_px(off, true, W, H, smoothing="envelope_savgol", crop=0.9) == pytest.approx(
        e * min(W, H), rel=1e-9)
    # a rotation error of a about the centre moves each corner (at r from it) by 2 s r sin(a / 2)
    a = 0.01
    rot = ideal.copy()
    rot[:, 2] += a
    r = math.hypot((W - 1) / 2, (H - 1) / 2)
    scale_rms = np.sqrt(np.mean(np.exp(ideal[:, 3]) ** 2))
    assert evaluation.path_error_px(rot, true, W, H, smoothing="envelope_savgol", crop=0.9) == pytest.approx(
        2 * scale_rms * r * math.sin(a / 2), rel=1e-9)


def test_doing_nothing_costs_the_ideal_correction():
    # A method whose estimate failed everywhere sees a still camera, crops nothing and
    # corrects nothing; the ideal is planned at its own crop, so this is not a perfect score.
    true = shake(60, seed=2)
    ideal = evaluation.true_plan(true, W, H, smoothing="envelope_savgol")
    assert ideal.crop < 1.0
    nothing = np.zeros_like(ideal.delta)
    expected = np.sqrt(np.mean(geometry.corner_distances(motion.additive_to_matrix(nothing, W, H),
                                                         motion.additive_to_matrix(ideal.delta, W, H), W, H) ** 2))
    error = evaluation.path_error_px(nothing, true, W, H, smoothing="envelope_savgol")
    assert error == pytest.approx(expected, rel=1e-9) and error > 1.0


def test_path_error_checks_lengths():
    with pytest.raises(ValueError, match="N-1"):
        evaluation.path_error_px(np.zeros((10, 4)), shake(5), W, H, smoothing="l1", crop=0.9)


def test_stabilizing_known_motion_gives_a_small_path_error(shaky_video, tmp_path):
    path, clip = shaky_video
    spec = evaluation.METHODS["klt"]
    run = evaluation.run_method("klt", spec, path, tmp_path)
    assert not run.error and (tmp_path / "klt.transforms.csv").is_file()
    error = evaluation.run_path_error(run, clip.pair_params)
    # a motion that ignores the shake applies no correction: its error is the shake itself
    still = evaluation.path_error_px(np.zeros_like(run.result.plan.delta), clip.pair_params, W, H,
                                     smoothing=spec.smoothing)
    assert 0 <= error < 0.25 * still and still > 2.0


def test_python_vidstab_baseline_keeps_every_frame(shaky_video, tmp_path):
    pytest.importorskip("vidstab", exc_type=ImportError)
    from pipeline.core import video_io

    path, clip = shaky_video
    run = evaluation.run_method("vidstab-python", evaluation.METHODS["vidstab-python"], path, tmp_path)
    assert not run.error, run.error
    assert video_io.count_frames(run.video) == len(clip.frames)
    row = evaluation.score_runs(path, [run], true_params=clip.pair_params)[0]
    assert row["n_frames"] == len(clip.frames) and math.isnan(row["path_error_px"])


# ---------------------------------------------------------------- the held-out synthetic assets


def write_held_out_video(storage, key: str, seed: int, n_frames: int = 24):
    """A handmade held-out video: the recipe of the tiny profile, a shaky clip, its true motion."""
    from pipeline.core.atomic import atomic_save_npz
    from pipeline.evaluation.sample import write_shaky_clip
    from pipeline.silver import datasets

    vdir = storage / "synthetic" / "tiny" / key
    vdir.mkdir(parents=True)
    (vdir / "recipe.json").write_text(datasets.recipe_for(key, datasets.PROFILES["tiny"]).to_json())
    clip = write_shaky_clip(vdir / "frames.mp4", width=256, height=144, n_frames=n_frames, seed=seed)
    atomic_save_npz(vdir / "gt_motion.npz", params=clip.pair_params)
    return clip


@pytest.mark.slow
def test_synthetic_evaluation_assets_materialize(tmp_path):
    from pipeline.definitions import build_definitions
    from pipeline.silver import datasets

    storage = tmp_path / "data"
    keys = datasets.dataset_keys("adverse_test", datasets.PROFILES["tiny"])[:2]
    for i, key in enumerate(keys):
        write_held_out_video(storage, key, seed=10 + i)
    local = build_definitions(storage_root=storage, profile="tiny", video_folder=tmp_path / "none")
    assets = {k.to_user_string(): a for a in local.assets for k in a.keys}
    resources = {"storage": local.resources["storage"]}
    instance = dg.DagsterInstance.ephemeral()
    config = {"ops": {"synthetic_stabilized": {"config": {"methods": ["klt", "ours", "orb-ransac"]}}}}
    for key in keys:
        result = dg.materialize([assets["synthetic_stabilized"]], resources=resources, instance=instance,
                                partition_key=key, run_config=config)
        assert result.success
    rows = json.loads((storage / "evaluation" / "synthetic" / "tiny" / keys[0] / "scores.json").read_text())
    by_method = {r["method"]: r for r in rows}
    has_ours = (SHIPPED_WEIGHTS / "f_fit.pt").is_file()
    assert set(by_method) == {"klt", "orb-ransac"} | ({"ours"} if has_ours else set())
    klt = by_method["klt"]
    assert klt["condition"] == datasets.recipe_for(keys[0], datasets.PROFILES["tiny"]).condition
    assert math.isfinite(klt["path_error_px"]) and 0 <= klt["path_error_px"] < 1.0  # accurate motion: ~0.05 px
    assert {"stability", "cropping", "distortion", "residual_shake_px", "valid", "n_frames"} <= set(klt)

    # Running one method again with keep_other_methods replaces its row and keeps the others.
    again = {"ops": {"synthetic_stabilized": {"config": {"methods": ["orb-ransac"], "keep_other_methods": True}}}}
    result = dg.materialize([assets["synthetic_stabilized"]], resources=resources, instance=instance,
                            partition_key=keys[0], run_config=again)
    assert result.success
    merged = json.loads((storage / "evaluation" / "synthetic" / "tiny" / keys[0] / "scores.json").read_text())
    assert sorted(r["method"] for r in merged) == sorted(by_method)
    assert next(r for r in merged if r["method"] == "klt") == klt  # kept as it was
    kept = result.asset_materializations_for_node("synthetic_stabilized")[0].metadata["kept_from_earlier_run"]
    assert set(kept.value) == set(by_method) - {"orb-ransac"}

    result = dg.materialize([assets["synthetic_metric_tables"]], resources=resources, instance=instance)
    assert result.success
    scores = json.loads((storage / "metrics" / "synthetic_scores.json").read_text())
    assert len(scores) == len(rows) * 2 and all("path_error_px" in r for r in scores)
    summary = json.loads((storage / "metrics" / "synthetic_summary.json").read_text())
    overall = next(s for s in summary if s["method"] == "klt" and s["condition"] == "all")
    assert overall["videos"] == 2 and 0 <= overall["success_rate"] <= 1 and math.isfinite(overall["path_error_px"])
    assert "summary" in result.asset_materializations_for_node("synthetic_metric_tables")[0].metadata


def test_merged_score_rows_replace_what_ran_and_keep_the_rest_in_catalogue_order():
    def row(method, value):
        return {"clip": "v", "method": method, "stability": value}

    previous = [row("vidstab", 0.1), row("klt", 0.2), row("ours", 0.3)]
    merged = evaluation.merge_score_rows(previous, [row("klt", 0.9), row("paper", 0.5)])
    assert [(r["method"], r["stability"]) for r in merged] == [
        ("ours", 0.3), ("paper", 0.5), ("klt", 0.9), ("vidstab", 0.1)]
    assert evaluation.merge_score_rows([], [row("klt", 1.0)]) == [row("klt", 1.0)]
    with pytest.raises(ValueError, match="more than one clip"):
        evaluation.merge_score_rows([{**row("klt", 0.2), "clip": "other"}], [row("ours", 0.3)])


def test_report_tables_show_the_synthetic_set_with_path_error(tmp_path):
    from pipeline.reporting import reports

    def row(clip, condition, method, error, valid=True):
        return {"clip": clip, "condition": condition, "method": method, "valid": valid, "stability": 0.8,
                "distortion": 0.99, "cropping": 0.9, "residual_shake_px": 1.0, "path_error_px": error}

    (tmp_path / "real_scores.json").write_text(json.dumps([row("r", "fog", "klt", float("nan"))]))
    (tmp_path / "synthetic_scores.json").write_text(json.dumps([
        row("s0", "fog", "klt", 1.0), row("s1", "fog", "klt", 3.0), row("s2", "night", "klt", 0.5, valid=False),
        row("s0", "fog", "vidstab", float("nan")), row("s0", "fog", "sift-affine", 0.2)]))
    out = reports.report_tables(tmp_path / "real_scores.json")
    assert out["synthetic_conditions"] == ["fog", "night"]
    errors = {r["method"]: r for r in out["synthetic_table2"]["path_error_px"]}
    # the path error needs no valid metric fit: the night video counts
    assert errors["klt"]["fog"] == pytest.approx(2.0) and errors["klt"]["night"] == pytest.approx(0.5)
    assert math.isnan(errors["vidstab"]["fog"])
    assert out["synthetic_table4"][0]["method"] == "sift-affine"  # the paper's ablations first
    assert "camera-path error" in reports.preview_markdown(out)


def test_score_rows_of_a_failed_run_are_strict_json(tmp_path):
    """A method that produced no video has a row of NaN scores; written as the assets write it,
    it parses with a strict JSON reader (null, never NaN)."""
    import json

    from pipeline.core.atomic import atomic_write_json
    from pipeline.evaluation import metrics, runner

    row = runner._nan_scores()
    assert set(row) == {f.name for f in metrics.dataclasses.fields(metrics.VideoScores)}
    assert {"stability_chained", "residual_shake_chained_px"} <= set(row) and row["valid"] is False

    def refuse(name):
        raise ValueError(name)

    path = atomic_write_json(tmp_path / "scores.json", [row])
    back = json.loads(path.read_text(), parse_constant=refuse)
    assert back[0]["stability"] is None and back[0]["valid"] is False
    summary = runner.method_summary([{**back[0], "method": "m", "condition": "rain"}])
    assert summary[0]["success_rate"] == 0.0
