"""Where generated outputs live: one storage root (default ``<repo>/data``).

The atomic writers used to live here; they are in :mod:`pipeline.atomic` now and are
re-exported under their old names for the callers that import them from this module.
"""

from __future__ import annotations

import os
from pathlib import Path

from .atomic import (
    atomic_save_npz,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
)
from .clips import REPO_ROOT

__all__ = ["atomic_save_npz", "atomic_write_bytes", "atomic_write_json", "atomic_write_text", "default_storage_root"]


def default_storage_root() -> Path:
    """``SYNTHSTAB_DATA`` when set, else ``<repo>/data`` (never the current directory)."""
    env = os.environ.get("SYNTHSTAB_DATA")
    return Path(env).expanduser().resolve() if env else REPO_ROOT / "data"
