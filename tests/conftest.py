"""Shared fixtures: small synthetic shaky clips with exact ground truth, the real-clip folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.core import settings
from pipeline.evaluation.sample import make_shaky_frames, write_shaky_clip


def _real_clip_folder() -> Path | None:
    """The real clips the tests may read: ``SYNTHSTAB_REAL_VIDEOS`` when it is set, else the
    folder a development checkout has beside it (``../shared/videos/real``) when it exists.
    None: the tests that need real clips skip (the pipeline itself never looks beside the
    checkout: without the variable it uses the embedded sample)."""
    configured = settings.current().real_videos
    if configured is not None:
        return configured if configured.is_dir() else None
    beside = Path(__file__).resolve().parents[1].parent / "shared" / "videos" / "real"
    return beside if beside.is_dir() else None


REAL_VIDEOS = _real_clip_folder()


@pytest.fixture(scope="session")
def shaky_clip():
    """48 frames at 320x180 with exact pair motions (in memory)."""
    return make_shaky_frames(width=320, height=180, n_frames=48, seed=3)


@pytest.fixture(scope="session")
def shaky_video(tmp_path_factory):
    """The same kind of clip encoded to an mp4, with its ground truth."""
    path = tmp_path_factory.mktemp("clips") / "shaky.mp4"
    clip = write_shaky_clip(path, width=320, height=180, n_frames=48, seed=3)
    return path, clip


@pytest.fixture
def real_videos():
    if REAL_VIDEOS is None:
        pytest.skip("real clips not available (set SYNTHSTAB_REAL_VIDEOS to a clip folder)")
    return REAL_VIDEOS


@pytest.fixture
def tiny_location(tmp_path):
    """The Dagster code location on the tiny profile in a temp storage root: ``storage``,
    ``defs``, ``assets`` by key, ``resources`` and an ephemeral ``instance``."""
    from types import SimpleNamespace

    import dagster as dg

    from pipeline.definitions import build_definitions

    storage = tmp_path / "data"
    defs = build_definitions(storage_root=storage, profile="tiny", video_folder=tmp_path / "none")
    return SimpleNamespace(storage=storage, defs=defs,
                           assets={k.to_user_string(): a for a in defs.assets for k in a.keys},
                           resources={"storage": defs.resources["storage"]},
                           instance=dg.DagsterInstance.ephemeral())
