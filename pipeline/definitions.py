"""The Dagster code location: ``dagster asset materialize -m pipeline.definitions ...``."""

from __future__ import annotations

from pathlib import Path

import dagster as dg

from .defs.learning.assets import build_learning_assets
from .defs.real.assets import build_real_assets
from .defs.synthetic.assets import build_synthetic_assets
from .defs.resources import StorageRoot
from .silver import datasets


def build_definitions(*, video_folder: str | Path | None = None, storage_root: str | Path | None = None,
                      profile: str | None = None) -> dg.Definitions:
    """All assets and resources; arguments override the environment (used by tests)."""
    synthetic_profile = datasets.PROFILES[profile] if profile else None
    return dg.Definitions(
        assets=[*build_real_assets(video_folder), *build_synthetic_assets(synthetic_profile),
                *build_learning_assets(synthetic_profile)],
        resources={"storage": StorageRoot(root=str(storage_root) if storage_root else "")},
    )


defs = build_definitions()
