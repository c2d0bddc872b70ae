"""Video collections on disk: a folder of clips and its optional ``manifest.csv``.

The real evaluation clips live outside the repository (licences); they are read in place
from the folder the configuration names (``SYNTHSTAB_REAL_VIDEOS``,
:mod:`pipeline.core.settings`). Without one, the embedded synthetic sample in
``assets/sample`` is used.
"""

from __future__ import annotations

import csv
import os
import re
from dataclasses import dataclass
from pathlib import Path

from pipeline.core import settings
from pipeline.core.conditions import NORMAL
from pipeline.core.layout import SAMPLE_VIDEOS, clip_manifest

VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov", ".avi")


@dataclass(frozen=True)
class Clip:
    """One video of a collection: a partition-safe ``key``, its path and condition label."""

    key: str
    path: Path
    condition: str
    notes: str = ""


def default_video_folder() -> Path:
    """The configured real-clip folder (``SYNTHSTAB_REAL_VIDEOS``), else the embedded sample."""
    return settings.current().real_videos or SAMPLE_VIDEOS


def clip_key(filename: str) -> str:
    """A stable partition key from a file name: its stem, reduced to ``[A-Za-z0-9_-]``."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", Path(filename).stem)


def read_manifest(folder: str | os.PathLike) -> dict[str, dict[str, str]]:
    """The rows of a clip folder's manifest (:func:`pipeline.core.layout.clip_manifest`) by
    file name; columns as written (``file``, ``condition``, ``notes``, ``source``, ...).
    Empty when the folder has none; rows without a file name are skipped."""
    manifest = clip_manifest(folder)
    if not manifest.is_file():
        return {}
    with manifest.open(newline="") as fh:
        return {row["file"]: row for row in csv.DictReader(fh) if row.get("file")}


def list_clips(folder: str | os.PathLike | None = None) -> list[Clip]:
    """Clips of ``folder`` sorted by name, labelled from ``manifest.csv`` when present.

    Files missing from the manifest get the condition ``"normal"``
    (:data:`~pipeline.core.conditions.NORMAL`); manifest rows whose file is missing are
    ignored. Hidden files (names starting with ``.``, such as the
    ``.<name>.partial-XXXXXXXX.mp4`` a killed writer leaves) are not clips. A missing folder
    gives an empty list.
    """
    root = Path(folder) if folder is not None else default_video_folder()
    if not root.is_dir():
        return []
    labels = {file: ((row.get("condition") or NORMAL).strip(), (row.get("notes") or "").strip())
              for file, row in read_manifest(root).items()}
    clips = []
    for path in sorted(root.iterdir()):
        if not path.name.startswith(".") and path.suffix.lower() in VIDEO_SUFFIXES and path.is_file():
            condition, notes = labels.get(path.name, (NORMAL, ""))
            clips.append(Clip(key=clip_key(path.name), path=path, condition=condition, notes=notes))
    return clips
