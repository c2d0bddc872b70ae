"""pipeline.core.clips: which files of a folder are clips, and their labels."""

from __future__ import annotations

from pipeline.core.clips import clip_key, list_clips


def test_hidden_files_are_not_clips(tmp_path):
    # Was: a killed writer's '.x.partial-1234.mp4' was listed (and partitioned) as a clip.
    for name in ("b_rain.mp4", "a.MOV", ".x.partial-1234abcd.mp4", ".hidden.mkv", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "folder.mp4").mkdir()
    (tmp_path / "manifest.csv").write_text("file,condition,notes\nb_rain.mp4,rain, wet \nmissing.mp4,fog,\n")
    found = list_clips(tmp_path)
    assert [c.path.name for c in found] == ["a.MOV", "b_rain.mp4"]
    assert [(c.key, c.condition, c.notes) for c in found] == [("a", "normal", ""), ("b_rain", "rain", "wet")]


def test_missing_folder_and_keys(tmp_path):
    assert list_clips(tmp_path / "nope") == []
    assert clip_key("my clip (1).mp4") == "my_clip_1_"


def test_the_clip_folder_comes_from_the_configuration_only(tmp_path, monkeypatch):
    from pipeline.core.clips import default_video_folder
    from pipeline.core.layout import SAMPLE_VIDEOS

    monkeypatch.delenv("SYNTHSTAB_REAL_VIDEOS", raising=False)
    assert default_video_folder() == SAMPLE_VIDEOS       # the embedded sample, never a folder beside the checkout
    assert [c.key for c in list_clips()] == [c.key for c in list_clips(SAMPLE_VIDEOS)] != []
    monkeypatch.setenv("SYNTHSTAB_REAL_VIDEOS", str(tmp_path))
    (tmp_path / "one.mp4").write_bytes(b"")
    assert default_video_folder() == tmp_path.resolve() and [c.key for c in list_clips()] == ["one"]


def test_the_manifest_is_read_in_one_place_with_every_column(tmp_path):
    from pipeline.core.clips import read_manifest
    from pipeline.core.layout import CLIP_MANIFEST, SAMPLE_VIDEOS, clip_manifest

    assert read_manifest(tmp_path) == {} and clip_manifest(tmp_path) == tmp_path / CLIP_MANIFEST
    clip_manifest(tmp_path).write_text("file,condition,source\nx.mp4,rain,some archive\n,fog,no file\n")
    assert read_manifest(tmp_path) == {"x.mp4": {"file": "x.mp4", "condition": "rain", "source": "some archive"}}
    sample = read_manifest(SAMPLE_VIDEOS)  # the embedded sample says what made each clip
    assert {c.path.name for c in list_clips(SAMPLE_VIDEOS)} == set(sample)
    assert all(row["source"].startswith("synthstab sample") for row in sample.values())
