"""Where generated outputs live: one storage root (default ``<repo>/data``), atomic writes."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from .clips import REPO_ROOT


def default_storage_root() -> Path:
    """``SYNTHSTAB_DATA`` when set, else ``<repo>/data`` (never the current directory)."""
    env = os.environ.get("SYNTHSTAB_DATA")
    return Path(env).expanduser().resolve() if env else REPO_ROOT / "data"


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` via a temp file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_json(path: str | os.PathLike, data) -> Path:
    return atomic_write_text(path, json.dumps(data, indent=2, default=float) + "\n")
