"""Rerun recordings: write one for a tiny stabilized clip, read it back."""

import dataclasses

import numpy as np
import pytest

from pipeline.evaluation.sample import write_shaky_clip
from pipeline.reporting import recording
from pipeline.stabilizer.driver import stabilize_video
from pipeline.stabilizer.plan import plan_stabilization

N_FRAMES = 24


@pytest.fixture(scope="module")
def stabilized(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rec")
    src, out = folder / "shaky.mp4", folder / "stable.mp4"
    write_shaky_clip(src, width=160, height=96, n_frames=N_FRAMES, seed=3)
    result = stabilize_video(src, out, motion_method="klt")
    return folder, src, out, result


def test_recording_has_every_layer_and_frame(stabilized):
    folder, src, out, result = stabilized
    rrd = folder / "stable.rrd"
    counts = recording.record_stabilization(rrd, result, src, out, width=80)
    assert rrd.is_file() and not [p for p in folder.iterdir() if p.name.startswith(".")]  # no temp file left
    read = recording.read_recording(rrd)
    for p in recording.PARAMS:
        for layer in recording.LAYERS:
            assert read[f"trajectory/{p}/{layer}"] == N_FRAMES
    assert read["video/input"] == read["video/output"] == N_FRAMES
    assert "info" in read
    assert {k: v for k, v in read.items() if k in counts} == counts
    # The stored values are the plan's, in frame order.
    np.testing.assert_allclose(recording.read_scalars(rrd, "trajectory/theta/raw"), result.plan.raw_path[:, 2])
    np.testing.assert_allclose(recording.read_scalars(rrd, "trajectory/tx/smooth"), result.plan.smooth_path[:, 0])
    assert rrd.stat().st_size < 2_000_000


def test_other_smoothers_have_no_envelopes_and_frame_step(stabilized):
    folder, src, out, result = stabilized
    rrd = folder / "gauss.rrd"
    gaussian = dataclasses.replace(result, plan=plan_stabilization(result.track, smoothing="gaussian"))
    recording.record_stabilization(rrd, gaussian, src, None, frame_step=5)
    read = recording.read_recording(rrd)
    assert read["trajectory/tx/raw"] == read["trajectory/tx/smooth"] == N_FRAMES
    assert "trajectory/tx/upper" not in read and "video/output" not in read
    assert read["video/input"] == len(range(0, N_FRAMES, 5))


def test_failed_write_leaves_nothing(tmp_path):
    def frames():
        yield np.zeros((10, 10, 3), np.uint8)
        raise RuntimeError("decoder broke")

    with pytest.raises(RuntimeError, match="decoder broke"):
        recording.write_recording(tmp_path / "x.rrd", {"raw": np.zeros((3, 4))}, input_frames=frames())
    assert list(tmp_path.iterdir()) == []


def test_cli_rrd_flag(stabilized, tmp_path):
    from pipeline.cli import main

    _, src, _, _ = stabilized
    assert main(["stabilize", str(src), "-o", str(tmp_path / "o.mp4"), "--rrd", str(tmp_path / "o.rrd"), "-q"]) == 0
    assert recording.read_recording(tmp_path / "o.rrd")["video/output"] == N_FRAMES
    assert main(["stabilize", str(src), "-o", str(tmp_path / "p.mp4"), "--rrd", str(tmp_path / "p.txt"), "-q"]) == 2
    assert not (tmp_path / "p.mp4").exists()


@pytest.mark.slow
def test_stabilized_videos_asset_writes_recordings(stabilized, tmp_path):
    import shutil

    import dagster as dg

    from pipeline.definitions import build_definitions

    _, src, _, _ = stabilized
    videos = tmp_path / "videos"
    videos.mkdir()
    shutil.copy(src, videos / "tiny.mp4")
    local = build_definitions(video_folder=videos, storage_root=tmp_path / "data")
    assets = {k.to_user_string(): a for a in local.assets for k in a.keys}
    config = {"ops": {"stabilized_videos": {"config": {"methods": ["klt"], "l1_baseline": False, "vidstab": False}}}}
    result = dg.materialize([assets["stabilized_videos"]], resources={"storage": local.resources["storage"]},
                            partition_key="tiny", run_config=config, instance=dg.DagsterInstance.ephemeral())
    assert result.success
    rrd = tmp_path / "data" / "stabilized" / "tiny" / "klt.rrd"
    meta = result.asset_materializations_for_node("stabilized_videos")[0].metadata
    assert meta["recordings"].value == {"klt": str(rrd)} and meta["recording"].value == str(rrd)
    assert recording.read_recording(rrd)["trajectory/log_s/smooth"] == N_FRAMES
