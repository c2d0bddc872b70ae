"""Table 4 with trained and shipped weights side by side: one benchmark pass per weights folder."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import dagster as dg
import numpy as np
import pytest

from pipeline.core.layout import SHIPPED_WEIGHTS
from pipeline.defs.reports.assets import by_weights_folder, merge_accuracy
from pipeline.evaluation.weight_sources import WeightsChoice


def test_methods_group_by_weights_folder_classical_ones_join_the_first():
    weights = {"learned": WeightsChoice("learned", "trained", Path("/t")),
               "learned-paper": WeightsChoice("learned-paper", "shipped", Path("/s")),
               "learned-single": WeightsChoice("learned-single", "trained", Path("/t"))}
    groups = by_weights_folder(["klt", "learned", "learned-paper", "orb-ransac", "learned-single"], weights)
    assert groups == [("/t", ["klt", "orb-ransac", "learned", "learned-single"]), ("/s", ["learned-paper"])]
    assert by_weights_folder(["klt"], {}) == [(None, ["klt"])]


def test_merged_results_keep_the_requested_order():
    part = lambda methods: {"synthetic": {"title": "t", "sources": 1, "conditions": ["fog"],  # noqa: E731
                                          "methods": {m: {"mean": 1.0} for m in methods}}}
    merged = merge_accuracy([part(["learned", "klt"]), part(["learned-paper"])], ["klt", "learned-paper", "learned"])
    assert list(merged["synthetic"]["methods"]) == ["klt", "learned-paper", "learned"]
    assert merged["synthetic"]["conditions"] == ["fog"] and merged["synthetic"]["sources"] == 1


@pytest.mark.slow
def test_affine_accuracy_records_trained_and_shipped_weights(tmp_path):
    pytest.importorskip("torch")
    from pipeline.definitions import build_definitions
    from pipeline.evaluation.sample import write_shaky_clip
    from pipeline.silver.recipe import sample_recipe

    storage = tmp_path / "data"
    vdir = storage / "synthetic" / "tiny" / "adverse_test-000"
    vdir.mkdir(parents=True)
    (vdir / "recipe.json").write_text(sample_recipe(7, name="adverse_test-000", condition="fog", n_frames=8,
                                                    width=160, height=96, complexity=0.2).to_json())
    clip = write_shaky_clip(vdir / "frames.mp4", width=160, height=96, n_frames=8, seed=4)
    np.savez(vdir / "gt_motion.npz", params=clip.pair_params)
    trained = storage / "models" / "tiny"
    trained.mkdir(parents=True)
    for name in ("f_fit.pt", "f_fit.npz"):  # f_fit "trained" here; f_single only shipped
        shutil.copy(SHIPPED_WEIGHTS / name, trained / name)
    os.utime(trained / "f_fit.pt", (1_000, 1_000))

    local = build_definitions(video_folder=tmp_path / "none", storage_root=storage, profile="tiny")
    assets = {k.to_user_string(): a for a in local.assets for k in a.keys}
    config = {"ops": {"affine_accuracy": {"config": {"methods": ["klt", "learned-single", "learned"],
                                                     "real_clips": False}}}}
    result = dg.materialize([assets["affine_accuracy"]], resources={"storage": local.resources["storage"]},
                            run_config=config)
    assert result.success
    meta = result.asset_materializations_for_node("affine_accuracy")[0].metadata
    assert meta["weights_sources"].value == {"learned-single": "shipped", "learned": "trained"}
    paths = {r["estimator"]: r["path"] for r in meta["weights"].value}
    assert paths == {"learned-single": str(SHIPPED_WEIGHTS / "f_single.pt"), "learned": str(trained / "f_fit.npz")}
    table = json.loads((storage / "metrics" / "affine_accuracy.json").read_text())
    assert list(table["synthetic"]["methods"]) == ["klt", "learned-single", "learned"]
    assert all(m["pairs"]["fog"] == 7 for m in table["synthetic"]["methods"].values())
