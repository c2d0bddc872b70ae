"""The data layout: the only module that spells a path of the repository or the storage root.

Repository paths (read-only inputs shipped with the code):

- :data:`REPO_ROOT`, :data:`SHIPPED_WEIGHTS` (``assets/models``), :data:`SAMPLE_VIDEOS`
  (``assets/sample``), :data:`REPORT_NOTEBOOK` (``notebooks/report.py``),
  :data:`SHARED_REAL_VIDEOS` (the optional clip folder beside the checkout).

Everything generated lives under one storage root (``SYNTHSTAB_DATA``, default
``<repo>/data``; :func:`default_storage_root`), laid out as::

    synthetic/<profile>/<key>/          one Silver video (SyntheticVideo)
        recipe.json frames.mp4 preview.mp4 depth.npz camera.npz xml/ gt_motion.npz
        flow_cache/ flow_cache_full/    network images + flow (crop / full frame)
    synthetic/<profile>/contact_<dataset>.png
    models/<profile>/<checkpoint>.pt    trained networks (resumable checkpoints)
    real_videos/index.json              the clip collection
    stabilized/<clip>/                  every method's output, transforms, recordings, scores.json
    evaluation/synthetic/<profile>/<key>/   the same for a held-out synthetic video
    metrics/<table>.json                real_scores, real_summary, synthetic_scores, ...
    reports/                            report.ipynb, report.html, report_tables.json

:class:`Layout` answers every one of these; nothing else joins path strings.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
SHIPPED_WEIGHTS = REPO_ROOT / "assets" / "models"
SAMPLE_VIDEOS = REPO_ROOT / "assets" / "sample"
REPORT_NOTEBOOK = REPO_ROOT / "notebooks" / "report.py"
SHARED_REAL_VIDEOS = REPO_ROOT.parent / "shared" / "videos" / "real"

#: Metric tables written under ``metrics/``.
METRIC_TABLES = ("real_scores", "real_summary", "synthetic_scores", "synthetic_summary", "affine_accuracy",
                 "yardstick", "crop_curve")
#: Flow-cache folders of a synthetic video: the paper's centre crop and FlowFitNet's full frame.
CROP_CACHE, FULL_FRAME_CACHE = "flow_cache", "flow_cache_full"


def default_storage_root() -> Path:
    """``SYNTHSTAB_DATA`` when set, else ``<repo>/data`` (never the current directory)."""
    env = os.environ.get("SYNTHSTAB_DATA")
    return Path(env).expanduser().resolve() if env else REPO_ROOT / "data"


@dataclass(frozen=True)
class SyntheticVideo:
    """The files of one Silver video folder (nothing is created)."""

    folder: Path

    @property
    def recipe(self) -> Path:
        return self.folder / "recipe.json"

    @property
    def frames(self) -> Path:
        return self.folder / "frames.mp4"

    @property
    def preview(self) -> Path:
        return self.folder / "preview.mp4"

    @property
    def depth(self) -> Path:
        return self.folder / "depth.npz"

    @property
    def camera(self) -> Path:
        return self.folder / "camera.npz"

    @property
    def xml(self) -> Path:
        """Algorithm 1's XML set (file names: :data:`pipeline.silver.ground_truth.FRAME_FILE_PATTERN`)."""
        return self.folder / "xml"

    @property
    def gt_motion(self) -> Path:
        return self.folder / "gt_motion.npz"

    def flow_cache(self, *, full_frame: bool = False) -> Path:
        return self.folder / (FULL_FRAME_CACHE if full_frame else CROP_CACHE)


@dataclass(frozen=True)
class StabilizedFolder:
    """One clip's (or held-out synthetic video's) outputs: a video, transforms and recording per method."""

    folder: Path

    def video(self, method: str) -> Path:
        return self.folder / f"{method}.mp4"

    def transforms(self, method: str) -> Path:
        return self.folder / f"{method}.transforms.csv"

    def recording(self, method: str) -> Path:
        return self.folder / f"{method}.rrd"

    @property
    def trimmed_input(self) -> Path:
        return self.folder / "input.mp4"

    @property
    def scores(self) -> Path:
        return self.folder / "scores.json"


@dataclass(frozen=True)
class Layout:
    """Paths under a storage root (:func:`default_storage_root` when ``root`` is None).

    Methods return paths only; writers create parent folders themselves
    (:mod:`pipeline.core.atomic` does).
    """

    root: Path

    @classmethod
    def at(cls, root: str | os.PathLike | None = None) -> "Layout":
        return cls(Path(root) if root else default_storage_root())

    # --- Silver
    def synthetic_root(self, profile: str) -> Path:
        return self.root / "synthetic" / profile

    def synthetic_video(self, profile: str, key: str) -> SyntheticVideo:
        return SyntheticVideo(self.synthetic_root(profile) / key)

    def contact_sheet(self, profile: str, dataset: str) -> Path:
        return self.synthetic_root(profile) / f"contact_{dataset}.png"

    # --- learning
    def models(self, profile: str) -> Path:
        return self.root / "models" / profile

    def checkpoint(self, profile: str, name: str) -> Path:
        return self.models(profile) / f"{name}.pt"

    # --- real clips and evaluation
    @property
    def real_index(self) -> Path:
        return self.root / "real_videos" / "index.json"

    @property
    def stabilized_root(self) -> Path:
        return self.root / "stabilized"

    def stabilized(self, clip: str) -> StabilizedFolder:
        return StabilizedFolder(self.stabilized_root / clip)

    def synthetic_evaluation(self, profile: str, key: str) -> StabilizedFolder:
        return StabilizedFolder(self.root / "evaluation" / "synthetic" / profile / key)

    def metrics(self, table: str) -> Path:
        if table not in METRIC_TABLES:
            raise ValueError(f"unknown metric table {table!r}; one of {', '.join(METRIC_TABLES)}")
        return self.root / "metrics" / f"{table}.json"

    # --- reports
    @property
    def reports(self) -> Path:
        return self.root / "reports"
