"""Silver through Dagster on the tiny profile: one video per condition kind, GT checks pass."""

import json

import dagster as dg
import numpy as np
import pytest

pytestmark = pytest.mark.slow  # a Dagster run, a cluster or subprocesses


def test_tiny_synthetic_videos_materialize_with_passing_checks(tiny_location):
    storage, assets = tiny_location.storage, tiny_location.assets
    resources, instance = tiny_location.resources, tiny_location.instance
    chain = [assets[n] for n in ("scene_recipes", "rendered_videos", "gt_xml", "gt_motion", "flow_cache_synthetic")]
    for key in ("vsnc35-000", "adverse_test-003"):  # a normal day and a night
        result = dg.materialize(chain, resources=resources, instance=instance, partition_key=key)
        assert result.success
        checks = result.get_asset_check_evaluations()
        assert {c.check_name for c in checks} == {"fit_residual", "tracked_objects", "xml_count", "finite"}
        assert all(c.passed for c in checks), [(c.check_name, c.metadata) for c in checks if not c.passed]
        cache = result.asset_materializations_for_node("flow_cache_synthetic")[0].metadata
        assert 0.0 <= cache["epe_vs_exact_px"].value < 10.0  # the cached flow scored against the exact flow
        vdir = storage / "synthetic" / "tiny" / key
        recipe = json.loads((vdir / "recipe.json").read_text())
        assert len(list((vdir / "xml").glob("frame_*.xml"))) == recipe["n_frames"]
        with np.load(vdir / "depth.npz") as d:
            assert d["depth"].shape == (recipe["n_frames"], recipe["height"], recipe["width"])
        assert np.load(vdir / "flow_cache" / "flows.npy").shape == (recipe["n_frames"] - 1, 2, 256, 256)
        assert (vdir / "preview.mp4").is_file()
        # Hypothetical objects sit on the *rendered* surface: their depth equals the depth map.
        from pipeline.silver.ground_truth import read_frame_xml

        with np.load(vdir / "depth.npz") as d:
            depth = d["depth"].astype(np.float32)
        for i in (0, recipe["n_frames"] - 1):
            rec = read_frame_xml(vdir / "xml" / f"frame_{i:06d}.xml")
            u, v = np.round(rec.uv).astype(int).T
            rendered = depth[i][v, u]
            assert len(rec.uids) > 8
            assert np.median(np.abs(rendered - rec.depth) / rec.depth) < 0.02
    assert json.loads((storage / "synthetic" / "tiny" / "adverse_test-003" / "recipe.json").read_text())["night"]
    result = dg.materialize([assets["synthetic_contact_sheets"]], resources=resources, instance=instance)
    assert result.success
    assert (storage / "synthetic" / "tiny" / "contact_vsnc35.png").is_file()


def test_a_rolling_shutter_clip_materializes_with_its_band_truth_checked(tiny_location):
    storage, assets = tiny_location.storage, tiny_location.assets
    chain = [assets["rolling_shutter_videos"], assets["rolling_shutter_scores"]]
    result = dg.materialize(chain, resources=tiny_location.resources, instance=tiny_location.instance,
                            partition_key="rain")
    assert result.success
    checks = result.get_asset_check_evaluations()
    assert [c.check_name for c in checks] == ["band_truth"] and checks[0].passed, checks[0].metadata
    folder = storage / "synthetic" / "tiny" / "rolling_shutter" / "rain"
    with np.load(folder / "band_motion.npz") as truth:
        assert truth["params"].shape[1:] == (10, 4) and float(truth["readout_s"]) == pytest.approx(0.03)
    scores = result.asset_materializations_for_node("rolling_shutter_scores")[0].metadata
    assert scores["finite"].value and scores["input_wobble_px"].value > 0
