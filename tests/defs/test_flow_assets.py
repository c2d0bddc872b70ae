"""SilverFlow through Dagster on the tiny profile: trained from the training renders only,
checked against the held-out ones, scored in the flow-accuracy table."""

import json

import dagster as dg
import pytest

pytestmark = pytest.mark.slow  # Dagster runs with renders


def test_tiny_flow_network_trains_is_checked_and_scored(tiny_location):
    storage, local, assets = tiny_location.storage, tiny_location.defs, tiny_location.assets
    resources, instance = tiny_location.resources, tiny_location.instance
    renders = [assets["scene_recipes"], assets["rendered_videos"]]
    for key in ("vsnc35-000", "vsnc35-001", "vsac65-000", "vsac65-001", "adverse_test-003"):
        assert dg.materialize(renders, resources=resources, instance=instance, partition_key=key).success
    checks = [c for c in local.asset_checks if any("f_flow" in str(k) for k in c.check_keys)]
    result = dg.materialize([assets["f_flow"], *checks], resources=resources, instance=instance)
    assert result.success
    meta = result.asset_materializations_for_node("f_flow")[0].metadata
    assert meta["videos"].value == 4 and meta["steps"].value == 20     # the tiny schedule, training videos only
    assert (storage / "models" / "tiny" / "f_flow.pt").is_file()
    verdicts = {c.check_name: c for c in result.get_asset_check_evaluations()}
    assert verdicts["loads"].passed
    assert "held-out EPE" in verdicts["beats_dis"].metadata["message"].value  # scored on the night video
    result = dg.materialize([assets["flow_accuracy"]], resources=resources, instance=instance,
                            run_config={"ops": {"flow_accuracy": {"config": {"per_video": 2, "pairs_per_clip": 0}}}})
    assert result.success
    table = json.loads((storage / "metrics" / "flow_accuracy.json").read_text())
    from pipeline.core.conditions import HARD_CONDITIONS

    assert set(table["silver"]["silverflow"]) == {"night", *HARD_CONDITIONS}  # the rendered one and the hard ones
    assert table["silver"]["pairs"]["night"] == 2
