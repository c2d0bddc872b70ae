"""The data layout: every path under the storage root comes from one place."""

from pathlib import Path

import pytest

from pipeline.core import layout
from pipeline.core.layout import Layout, SyntheticVideo


def test_paths_under_the_root(tmp_path):
    lay = Layout(tmp_path)
    video = lay.synthetic_video("default", "vsnc35-000")
    assert video.folder == tmp_path / "synthetic" / "default" / "vsnc35-000"
    assert video.frames.name == "frames.mp4" and video.gt_motion.parent == video.folder
    assert video.flow_cache().name != video.flow_cache(full_frame=True).name
    assert lay.checkpoint("tiny", "f_fit") == tmp_path / "models" / "tiny" / "f_fit.pt"
    assert lay.stabilized("clip").video("klt").name == "klt.mp4"
    assert lay.stabilized("clip").transforms("klt").name == "klt.transforms.csv"
    assert lay.metrics("real_scores").parent == tmp_path / "metrics"
    with pytest.raises(ValueError, match="unknown metric table"):
        lay.metrics("nope")


def test_storage_root_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("SYNTHSTAB_DATA", str(tmp_path / "elsewhere"))
    assert Layout.at().root == (tmp_path / "elsewhere").resolve()
    monkeypatch.delenv("SYNTHSTAB_DATA")
    assert Layout.at().root == layout.REPO_ROOT / "data"
    assert Layout.at(tmp_path).root == tmp_path


def test_repository_paths_exist():
    assert (layout.REPO_ROOT / "pyproject.toml").is_file()
    assert layout.SHIPPED_WEIGHTS.is_dir() and layout.SAMPLE_VIDEOS.is_dir() and layout.REPORT_NOTEBOOK.is_file()
    assert isinstance(SyntheticVideo(Path("x")).xml, Path)


def test_every_file_of_a_video_and_a_checkpoint(tmp_path):
    from pipeline.core.layout import FlowCache, inference_weights

    lay = Layout(tmp_path)
    video = lay.synthetic_video("tiny", "vsnc35-000")
    assert video.static_mesh == video.folder / "static_mesh.npz"
    cache = FlowCache(video.flow_cache(full_frame=True))
    assert [p.name for p in (cache.grays, cache.flows, cache.params)] == ["grays.npy", "flows.npy", "params.npy"]
    assert [cache.array(a) for a in FlowCache.ARRAYS] == [cache.grays, cache.flows, cache.params]
    with pytest.raises(ValueError, match="unknown flow-cache array"):
        cache.array("depth")
    assert lay.checkpoint_inference("tiny", "f_fit") == tmp_path / "models" / "tiny" / "f_fit.npz"
    assert inference_weights(lay.checkpoint("tiny", "f_fit")) == lay.checkpoint_inference("tiny", "f_fit")
    assert lay.report_html.parent == lay.report_tables.parent == lay.reports
    assert lay.report_notebook.parent == lay.reports and lay.report_notebook.suffix == ".ipynb"


def test_no_path_outside_the_repository():
    """Every repository path the layout names lies inside the checkout (the real clips come
    from the configuration only)."""
    named = [v for v in vars(layout).values() if isinstance(v, Path)]
    assert named and all(p.resolve().is_relative_to(layout.REPO_ROOT) for p in named)
    assert not hasattr(layout, "SHARED_REAL_VIDEOS")
