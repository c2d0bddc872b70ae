"""The asset graph: checkpoints feed every stabilization and evaluation asset, training sees
only training partitions, and the checks are registered (and run) where they belong."""

from __future__ import annotations

import shutil

import dagster as dg
import pytest

from pipeline.core import catalogue
from pipeline.core.layout import SHIPPED_WEIGHTS
from pipeline.definitions import build_definitions
from pipeline.evaluation import checks
from pipeline.silver import datasets

USERS_OF_WEIGHTS = ("stabilized_videos", "synthetic_stabilized", "affine_accuracy")
PROFILES = ("tiny", "default", "paper")


@pytest.fixture(scope="module", params=PROFILES)
def graph(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lineage")
    defs = build_definitions(video_folder=tmp / "none", storage_root=tmp / "data", profile=request.param)
    return datasets.PROFILES[request.param], defs, defs.resolve_asset_graph()


def _key(name):
    return dg.AssetKey(name)


def test_checkpoints_and_shipped_weights_feed_every_user_of_weights(graph):
    _, _, ag = graph
    for user in USERS_OF_WEIGHTS:
        parents = ag.get(_key(user)).parent_keys
        assert {_key(c) for c in catalogue.CHECKPOINTS} <= parents, user
        assert _key("shipped_weights") in parents, user
        ancestors = dg.AssetSelection.assets(user).upstream().resolve(ag)
        assert _key("flow_cache_synthetic") in ancestors and _key("rendered_videos") in ancestors
    assert not ag.get(_key("shipped_weights")).is_materializable  # external: shipped with the code


def _upstream_keys(ag, child, parent):
    mapping = ag.get_partition_mapping(_key(child), _key(parent))
    result = mapping.get_upstream_mapped_partitions_result_for_partitions(
        None, None, ag.get(_key(parent)).partitions_def)
    return set(result.partitions_subset.get_partition_keys())


def test_training_depends_on_training_partitions_only(graph):
    profile, _, ag = graph
    test_keys = set(datasets.dataset_keys("adverse_test", profile))
    assert test_keys and test_keys <= set(ag.get(_key("flow_cache_synthetic")).partitions_def.get_partition_keys())
    for name, spec in catalogue.CHECKPOINTS.items():
        upstream = _upstream_keys(ag, name, "flow_cache_synthetic")
        assert upstream == {k for d in spec.datasets for k in datasets.dataset_keys(d, profile)}, name
        assert not upstream & test_keys, name


def test_the_affine_table_reads_the_test_partitions_only(graph):
    profile, _, ag = graph
    assert _upstream_keys(ag, "affine_accuracy", "gt_motion") == set(datasets.dataset_keys("adverse_test", profile))


def test_checks_are_registered(graph):
    _, _, ag = graph
    check_keys = {(k.asset_key.to_user_string(), k.name) for k in ag.asset_check_keys}
    for name in catalogue.CHECKPOINTS:
        assert {(name, c) for c in checks.CHECKPOINT_CHECKS} <= check_keys
    for asset in ("stabilized_videos", "synthetic_stabilized"):
        assert {(asset, c) for c in checks.OUTPUT_CHECKS} <= check_keys


def _checkpoint_checks(defs, name):
    return next(c for c in defs.asset_checks if any(k.asset_key == _key(name) for k in c.check_keys))


def test_checkpoint_checks_run_on_the_trained_file(tmp_path):
    pytest.importorskip("torch")
    storage = tmp_path / "data"
    defs = build_definitions(video_folder=tmp_path / "none", storage_root=storage, profile="tiny")
    assets = {k.to_user_string(): a for a in defs.assets for k in a.keys}
    check_def = _checkpoint_checks(defs, "f_tr")
    resources = {"storage": defs.resources["storage"]}

    def run():
        result = dg.materialize([assets["f_tr"], check_def], resources=resources,
                                selection=dg.AssetSelection.checks(check_def))
        return {e.check_name: e for e in result.get_asset_check_evaluations()}

    missing = run()  # nothing trained: every check fails and says so
    assert set(missing) == set(checks.CHECKPOINT_CHECKS) and not any(e.passed for e in missing.values())
    folder = storage / "models" / "tiny"
    folder.mkdir(parents=True)
    shutil.copy(SHIPPED_WEIGHTS / "f_tr.pt", folder / "f_tr.pt")
    found = run()
    assert all(e.passed for e in found.values()), {n: e.metadata for n, e in found.items()}
