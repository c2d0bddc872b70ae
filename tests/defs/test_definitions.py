"""Dagster: the definitions load, and the real-video assets materialize on a small clip."""

import json

import dagster as dg
import pytest

from pipeline.definitions import build_definitions, defs


def test_definitions_load():
    keys = {k.to_user_string() for k in defs.resolve_all_asset_keys()}
    assert {"real_videos", "stabilized_videos", "metric_tables"} <= keys


@pytest.mark.slow
def test_materialize_real_assets_on_a_small_clip(shaky_video, tmp_path):
    from pipeline.evaluation.sample import write_shaky_clip

    folder = tmp_path / "videos"
    folder.mkdir()
    write_shaky_clip(folder / "tiny_fog.mp4", width=256, height=144, n_frames=30, seed=1)
    (folder / "manifest.csv").write_text("file,condition\ntiny_fog.mp4,fog\n")
    storage = tmp_path / "data"
    local = build_definitions(video_folder=folder, storage_root=storage)
    assets = {k.to_user_string(): a for a in local.assets for k in a.keys}
    resources = {"storage": local.resources["storage"]}
    instance = dg.DagsterInstance.ephemeral()

    result = dg.materialize([assets["real_videos"]], resources=resources, instance=instance)
    assert result.success
    index = json.loads((storage / "real_videos" / "index.json").read_text())
    assert index[0]["condition"] == "fog" and index[0]["width"] == 256

    config = {"ops": {"stabilized_videos": {"config": {"methods": ["klt", "orb-ransac"], "vidstab": True}}}}
    result = dg.materialize([assets["stabilized_videos"]], resources=resources, instance=instance,
                            partition_key="tiny_fog", run_config=config, selection=["stabilized_videos"])
    assert result.success
    rows = json.loads((storage / "stabilized" / "tiny_fog" / "scores.json").read_text())
    assert [r["method"] for r in rows][:3] == ["klt", "orb-ransac", "grundmann-l1"]
    assert (storage / "stabilized" / "tiny_fog" / "klt.mp4").is_file()

    checks = {c.check_name: c for c in result.get_asset_check_evaluations()}
    assert set(checks) == {"outputs_decode", "frames_and_size", "no_border"}
    assert all(c.passed for c in checks.values()), {n: c.metadata for n, c in checks.items()}

    result = dg.materialize([assets["metric_tables"]], resources=resources, instance=instance)
    assert result.success
    summary = json.loads((storage / "metrics" / "real_summary.json").read_text())
    fog = [r for r in summary if r["method"] == "klt" and r["condition"] == "fog"][0]
    assert fog["videos"] == 1 and 0 < fog["stability"] <= 1
    mat = result.asset_materializations_for_node("metric_tables")[0]
    assert "summary" in mat.metadata


@pytest.mark.slow
def test_learned_methods_use_the_trained_checkpoint_once_it_exists(tmp_path):
    """Nothing trained: the shipped weights (recorded with their hash); a finished training in
    the storage root: that one, with no copy into assets/models."""
    import os
    import shutil

    from pipeline.core.layout import SHIPPED_WEIGHTS
    from pipeline.evaluation.sample import write_shaky_clip
    from pipeline.evaluation.weight_sources import sha256_prefix

    folder = tmp_path / "videos"
    folder.mkdir()
    write_shaky_clip(folder / "clip.mp4", width=192, height=112, n_frames=16, seed=4)
    storage = tmp_path / "data"
    local = build_definitions(video_folder=folder, storage_root=storage, profile="tiny")
    assets = {k.to_user_string(): a for a in local.assets for k in a.keys}
    resources = {"storage": local.resources["storage"]}
    config = {"ops": {"stabilized_videos": {"config": {"methods": ["ours"], "vidstab": False, "l1_baseline": False,
                                                       "recordings": False}}}}

    def weights_used():
        result = dg.materialize([assets["stabilized_videos"]], resources=resources, partition_key="clip",
                                run_config=config)
        assert result.success
        assert all(c.passed for c in result.get_asset_check_evaluations())
        return result.asset_materializations_for_node("stabilized_videos")[0].metadata["weights"].value

    shipped = weights_used()
    assert shipped == [{"estimator": "learned", "source": "shipped", "path": str(SHIPPED_WEIGHTS / "f_fit.npz"),
                        "sha256": sha256_prefix(SHIPPED_WEIGHTS / "f_fit.npz"), "note": shipped[0]["note"]}]
    trained = storage / "models" / "tiny"  # where the f_fit asset of profile tiny writes
    trained.mkdir(parents=True)
    for name in ("f_fit.pt", "f_fit.npz"):
        shutil.copy(SHIPPED_WEIGHTS / name, trained / name)
    os.utime(trained / "f_fit.pt", (1_000, 1_000))  # the export follows the checkpoint
    (row,) = weights_used()
    assert (row["source"], row["path"]) == ("trained", str(trained / "f_fit.npz"))
