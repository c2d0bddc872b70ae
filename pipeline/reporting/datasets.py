"""The report's Table 1: the datasets on disk, and what the evaluated clips are.

Silver datasets are read from their recipes (``synthetic/<profile>/<key>/recipe.json``), the
evaluated clips from the real clip index (``real_videos/index.json``); synthetic sample
clips (``synthstab sample``, the embedded ``assets/sample``) are never called real.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from collections.abc import Iterable, Mapping
from pathlib import Path

from pipeline.core import tables
from pipeline.core.clips import read_manifest
from pipeline.core.layout import SAMPLE_VIDEOS, SyntheticVideo

#: Table labels of the Silver datasets (key prefixes of the folders under a synthetic root).
DATASET_LABELS = {"vsnc35": "VSNC35Synth", "vsac65": "VSAC65Synth", "adverse_test": "adverse test (held out)"}


def ordered_unique(values: Iterable[str]) -> list[str]:
    """Values in order of first appearance, without repeats."""
    return list(dict.fromkeys(values))


def _condition_of(recipe: Mapping) -> str:
    """The evaluation label of a recipe dict (``SceneRecipe.condition`` owns the rule)."""
    from pipeline.silver.recipe import SceneRecipe

    try:
        return SceneRecipe.from_json(json.dumps(recipe)).condition
    except (TypeError, ValueError, KeyError):  # a recipe of another schema: the same rule on its fields
        if recipe.get("night"):
            return "night"
        weather = recipe.get("weather", "")
        return weather if weather in ("fog", "rain", "snow") else "normal"


def _count_text(counts: Mapping[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))


def _size_text(rows: Iterable[Mapping]) -> str:
    """The distinct ``WxH`` of ``rows``; a row without a size (a clip that could not be read:
    its index row has ``width: null``) is "–", never "NonexNone"."""
    def one(r: Mapping) -> str:
        w, h = r.get("width"), r.get("height")
        return f"{w}x{h}" if isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0 else tables.MISSING

    return ", ".join(ordered_unique(one(r) for r in rows)) or tables.MISSING


SAMPLE_LABEL = "synthetic sample clips"
REAL_LABEL = "real clips"


def _manifest_sources(folder: Path) -> dict[str, str]:
    """``file -> source`` of a clip folder's manifest (empty when it has none)."""
    return {file: (row.get("source") or "") for file, row in read_manifest(folder).items()}


def is_sample_clip(path: str | os.PathLike) -> bool:
    """Whether a clip is one of our synthetic sample clips rather than real footage: it lies in
    the embedded sample folder (``assets/sample``), or its folder's manifest says it was made
    by ``synthstab sample``."""
    path = Path(path)
    try:
        if path.resolve().is_relative_to(SAMPLE_VIDEOS.resolve()):
            return True
    except OSError:
        pass
    return _manifest_sources(path.parent).get(path.name, "").strip().startswith("synthstab sample")


def clip_collection(real_index: str | os.PathLike | None) -> dict:
    """What the evaluated clips are (``real_videos/index.json``): ``label`` ("real clips",
    "synthetic sample clips", or a mix), ``clips``, ``synthetic`` (sample clips) and ``folder``."""
    clips = json.loads(Path(real_index).read_text()) if real_index and Path(real_index).is_file() else []
    sample = sum(bool(c.get("path")) and is_sample_clip(c["path"]) for c in clips)
    real = len(clips) - sample
    if not clips:
        label = "clips"
    elif sample == 0:
        label = REAL_LABEL
    elif real == 0:
        label = SAMPLE_LABEL
    else:
        label = f"clips ({real} real, {sample} synthetic sample)"
    folders = ordered_unique(str(Path(c["path"]).parent) for c in clips if c.get("path"))
    return {"label": label, "clips": len(clips), "synthetic": sample, "folder": ", ".join(folders)}


def dataset_statistics(synthetic_root: str | os.PathLike | None,
                       real_index: str | os.PathLike | None = None) -> list[dict]:
    """The paper's dataset table for the data on disk: one row per dataset.

    Synthetic datasets are the key prefixes of the folders under ``synthetic_root`` that
    hold a ``recipe.json`` (frames from the recipe; ``rendered`` counts ``frames.mp4``,
    ``with_gt`` counts ``gt_motion.npz``). The real clips (``real_videos/index.json``)
    add a row of their own, named by :func:`clip_collection` (synthetic sample clips are not
    called real).

    Returns
    -------
    list of dict with keys ``dataset, kind`` (``"silver"`` or ``"clips"``), ``videos, rendered,
    with_gt, avg_frames, total_frames, conditions, size``.
    """
    groups: dict[str, list[tuple[Path, dict]]] = defaultdict(list)
    root = Path(synthetic_root) if synthetic_root else None
    if root is not None and root.is_dir():
        for recipe_path in sorted(root.glob(f"*/{SyntheticVideo(root).recipe.name}")):
            prefix = recipe_path.parent.name.rpartition("-")[0] or recipe_path.parent.name
            groups[prefix].append((recipe_path.parent, json.loads(recipe_path.read_text())))
    rows = []
    order = [k for k in DATASET_LABELS if k in groups] + sorted(k for k in groups if k not in DATASET_LABELS)
    for name in order:
        members = groups[name]
        frames = [int(r.get("n_frames", 0)) for _, r in members]
        conditions: dict[str, int] = defaultdict(int)
        for _, r in members:
            conditions[_condition_of(r)] += 1
        rows.append({"dataset": DATASET_LABELS.get(name, name), "kind": "silver", "videos": len(members),
                     "rendered": sum(SyntheticVideo(d).frames.is_file() for d, _ in members),
                     "with_gt": sum(SyntheticVideo(d).gt_motion.is_file() for d, _ in members),
                     "avg_frames": sum(frames) / len(frames), "total_frames": sum(frames),
                     "conditions": _count_text(conditions), "size": _size_text(r for _, r in members)})
    if real_index is not None and Path(real_index).is_file():
        clips = json.loads(Path(real_index).read_text())
        if clips:
            # a clip that could not be read has no frame count: left out of the means, not a 0
            frames = [int(c["frames"]) for c in clips if isinstance(c.get("frames"), int) and c["frames"] > 0]
            conditions = defaultdict(int)
            for c in clips:
                conditions[str(c.get("condition", "normal"))] += 1
            rows.append({"dataset": clip_collection(real_index)["label"], "kind": "clips", "videos": len(clips),
                         "rendered": len(clips),
                         "with_gt": 0,
                         "avg_frames": sum(frames) / len(frames) if frames else None, "total_frames": sum(frames),
                         "conditions": _count_text(conditions), "size": _size_text(clips)})
    return rows
