"""The batch runner: per-video Dagster runs in long-lived workers, recorded in the instance."""

import dagster as dg
import pytest

from pipeline import batch
from pipeline.silver import datasets


@pytest.mark.slow  # a worker process renders a tiny video
def test_batch_materializes_a_video_and_records_its_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SYNTHSTAB_PROFILE", "tiny")
    monkeypatch.setenv("SYNTHSTAB_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "home"))
    (tmp_path / "home").mkdir()
    (tmp_path / "home" / "dagster.yaml").write_text("")
    every = len(datasets.all_keys())  # the subset is the profile's first video
    assert datasets.all_keys()[0] == "vsnc35-000"
    assert batch.main(["--jobs", "1", "--every", str(every)]) == 0
    captured = capsys.readouterr()
    log = captured.out + captured.err
    assert "[1/1] vsnc35-000" in log and " ok " in log
    assert f"1 of {every} videos" in log and "profile projects to" in log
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


@pytest.mark.parametrize("argv", [["--every", "0"], ["--every", "3", "vsnc35-000"], ["--jobs", "0"]])
def test_batch_argument_errors_exit_2(argv, monkeypatch, capsys):
    monkeypatch.setenv("SYNTHSTAB_PROFILE", "tiny")
    with pytest.raises(SystemExit) as exc:
        batch.main(argv)
    assert exc.value.code == 2 and "error" in capsys.readouterr().err
