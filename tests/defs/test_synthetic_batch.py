"""The batch runner: per-video Dagster runs in long-lived workers, recorded in the instance."""

import io

import dagster as dg
import pytest

from pipeline.defs.synthetic import batch


@pytest.mark.slow  # a worker process renders a tiny video
def test_batch_materializes_a_video_and_records_its_runs(tmp_path, monkeypatch):
    monkeypatch.setenv("SYNTHSTAB_PROFILE", "tiny")
    monkeypatch.setenv("SYNTHSTAB_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "home"))
    (tmp_path / "home").mkdir()
    (tmp_path / "home" / "dagster.yaml").write_text("")
    log = io.StringIO()
    assert batch.materialize_videos(["vsnc35-000"], jobs=1, out=log) == []
    assert "[1/1] vsnc35-000" in log.getvalue() and " ok " in log.getvalue()
    video = tmp_path / "data" / "synthetic" / "tiny" / "vsnc35-000"
    assert (video / "frames.mp4").is_file() and (video / "flow_cache" / "flows.npy").is_file()
    with dg.DagsterInstance.from_config(str(tmp_path / "home")) as instance:
        for name in batch.VIDEO_ASSETS:
            event = instance.get_latest_materialization_event(dg.AssetKey(name))
            assert event is not None and event.dagster_event.partition == "vsnc35-000", name


def test_batch_refuses_keys_that_are_not_videos_of_the_profile(monkeypatch, capsys):
    monkeypatch.setenv("SYNTHSTAB_PROFILE", "tiny")
    assert batch.main(["vsnc35-000", "not-a-video"]) == 2
    assert "not-a-video" in capsys.readouterr().err


def test_batch_with_no_keys_does_nothing():
    assert batch.materialize_videos([], jobs=2) == []
