"""pipeline.core.settings: the one reader of the environment, and who takes what from it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from pipeline.core import settings
from pipeline.core.settings import VARIABLES, Settings

PIPELINE = Path(__file__).resolve().parents[2] / "pipeline"


def test_defaults_when_nothing_is_set():
    s = Settings.from_environment({})
    assert s == Settings()
    assert (s.data_root, s.real_videos, s.profile, s.schedule) == (None, None, "default", None)
    assert (s.executor, s.dask_scheduler, s.dask_workers, s.jobs) == ("multiprocess", None, "2", "2")
    assert Settings.from_environment({name: "  " for name in VARIABLES}) == s  # blank is unset


def test_values_are_read_as_given(tmp_path):
    env = {"SYNTHSTAB_DATA": str(tmp_path / "d"), "SYNTHSTAB_REAL_VIDEOS": str(tmp_path / "clips"),
           "SYNTHSTAB_PROFILE": "tiny", "SYNTHSTAB_SCHEDULE": " paper-cpu ", "SYNTHSTAB_EXECUTOR": "In-Process",
           "SYNTHSTAB_DASK_SCHEDULER": "tcp://h:8786", "SYNTHSTAB_DASK_WORKERS": "two", "JOBS": "3"}
    s = Settings.from_environment(env)
    assert s.data_root == (tmp_path / "d").resolve() and s.real_videos == (tmp_path / "clips").resolve()
    assert (s.profile, s.schedule, s.executor) == ("tiny", "paper-cpu", "in_process")
    assert (s.dask_scheduler, s.dask_workers, s.jobs) == ("tcp://h:8786", "two", "3")  # checked by their users
    with pytest.raises(AttributeError):
        s.profile = "paper"  # frozen


def test_current_follows_the_environment(monkeypatch, tmp_path):
    for name in VARIABLES:
        monkeypatch.delenv(name, raising=False)
    first = settings.current()
    assert first == Settings() and settings.current() is first  # parsed once
    monkeypatch.setenv("SYNTHSTAB_PROFILE", "tiny")
    monkeypatch.setenv("SYNTHSTAB_REAL_VIDEOS", str(tmp_path))
    assert settings.current().profile == "tiny" and settings.current().real_videos == tmp_path.resolve()


def test_the_users_take_it_from_here(monkeypatch, tmp_path):
    from pipeline.core import clips, layout
    from pipeline.silver import datasets
    from pipeline.training.config import schedule_name

    monkeypatch.setenv("SYNTHSTAB_DATA", str(tmp_path / "root"))
    monkeypatch.delenv("SYNTHSTAB_REAL_VIDEOS", raising=False)
    monkeypatch.setenv("SYNTHSTAB_PROFILE", "tiny")
    monkeypatch.setenv("SYNTHSTAB_SCHEDULE", "paper-cpu")
    assert layout.Layout.at().root == (tmp_path / "root").resolve()
    assert clips.default_video_folder() == layout.SAMPLE_VIDEOS   # never a folder beside the checkout
    assert datasets.active_profile().name == "tiny" and schedule_name("tiny") == "paper-cpu"
    monkeypatch.setenv("SYNTHSTAB_REAL_VIDEOS", str(tmp_path / "clips"))
    assert clips.default_video_folder() == (tmp_path / "clips").resolve()


def test_no_other_module_reads_the_environment():
    """Only this module reads configuration from the environment (render.py *sets*
    PYOPENGL_PLATFORM for PyOpenGL and threads.py OPENBLAS_NUM_THREADS for OpenBLAS; a child
    process's environment is built, not read)."""
    readers = []
    for path in sorted(PIPELINE.rglob("*.py")):
        if path == PIPELINE / "core" / "settings.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in ("getenv", "environ"):
                readers.append(f"{path.relative_to(PIPELINE.parent)}:{node.lineno}")
    allowed = {"pipeline/silver/render.py", "pipeline/core/threads.py", "pipeline/evaluation/fuzz.py",
               "pipeline/evaluation/cli_runs.py"}
    assert {r.split(":")[0] for r in readers} <= allowed, readers
