"""The data layout: the only module that spells a path of the repository or the storage root.

Repository paths (read-only inputs shipped with the code):

- :data:`REPO_ROOT`, :data:`SHIPPED_WEIGHTS` (``assets/models``), :data:`SAMPLE_VIDEOS`
  (``assets/sample``, the clips used when no real-clip folder is configured),
  :data:`REPORT_NOTEBOOK` (``notebooks/report.py``).

A clip folder (the configured one or the sample) holds its clips and an optional
:data:`CLIP_MANIFEST` (:func:`clip_manifest`).

No path points outside the repository: the real clips' folder comes only from the
configuration (``SYNTHSTAB_REAL_VIDEOS``, :mod:`pipeline.core.settings`).

Everything generated lives under one storage root (``SYNTHSTAB_DATA``, default
``<repo>/data``; :func:`default_storage_root`), laid out as::

    synthetic/<profile>/<key>/          one Silver video (SyntheticVideo)
        recipe.json frames.mp4 preview.mp4 depth.npz camera.npz static_mesh.npz xml/ gt_motion.npz
        flow_cache/ flow_cache_full/    network images + flow (crop / full frame; FlowCache)
            grays.npy flows.npy params.npy flow_method.txt
    synthetic/<profile>/contact_<dataset>.png
    models/<profile>/<checkpoint>.pt    trained networks (resumable checkpoints)
    models/<profile>/<checkpoint>.npz   FlowFitNet's numpy export (what the default estimator loads)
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

from pipeline.core import settings

REPO_ROOT = Path(__file__).resolve().parents[2]
SHIPPED_WEIGHTS = REPO_ROOT / "assets" / "models"
SAMPLE_VIDEOS = REPO_ROOT / "assets" / "sample"
REPORT_NOTEBOOK = REPO_ROOT / "notebooks" / "report.py"

#: Metric tables written under ``metrics/``.
METRIC_TABLES = ("real_scores", "real_summary", "synthetic_scores", "synthetic_summary", "affine_accuracy",
                 "yardstick", "crop_curve", "flow_accuracy")
#: Flow-cache folders of a synthetic video: the paper's centre crop and FlowFitNet's full frame.
CROP_CACHE, FULL_FRAME_CACHE = "flow_cache", "flow_cache_full"
#: A clip folder's optional labels, ``file,condition`` (and ``notes``, ``source``, ...):
#: :func:`pipeline.core.clips.read_manifest`.
CLIP_MANIFEST = "manifest.csv"


def default_storage_root() -> Path:
    """``SYNTHSTAB_DATA`` when set, else ``<repo>/data`` (never the current directory)."""
    return settings.current().data_root or REPO_ROOT / "data"


def clip_manifest(folder: str | os.PathLike) -> Path:
    """The manifest of a clip folder (:data:`CLIP_MANIFEST`; it may not exist)."""
    return Path(folder) / CLIP_MANIFEST


def inference_weights(checkpoint: str | os.PathLike) -> Path:
    """The numpy export beside a FlowFitNet checkpoint (``f_fit.pt`` -> ``f_fit.npz``)."""
    return Path(checkpoint).with_suffix(".npz")


@dataclass(frozen=True)
class FlowCache:
    """The arrays of one flow-cache folder (:mod:`pipeline.training.data` writes and reads them)."""

    folder: Path

    #: The arrays, in the order they are written.
    ARRAYS = ("grays", "flows", "params")

    def array(self, name: str) -> Path:
        if name not in self.ARRAYS:
            raise ValueError(f"unknown flow-cache array {name!r}; one of {', '.join(self.ARRAYS)}")
        return self.folder / f"{name}.npy"

    @property
    def grays(self) -> Path:
        return self.array("grays")

    @property
    def flows(self) -> Path:
        return self.array("flows")

    @property
    def params(self) -> Path:
        """Written last: its presence marks a complete cache."""
        return self.array("params")

    @property
    def method(self) -> Path:
        """The flow method the cache holds (one line of text; caches without it hold DIS)."""
        return self.folder / "flow_method.txt"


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
    def static_mesh(self) -> Path:
        """The static geometry that was rendered (:func:`pipeline.silver.generate.load_static_mesh`)."""
        return self.folder / "static_mesh.npz"

    @property
    def xml(self) -> Path:
        """Algorithm 1's XML set (file names: :data:`pipeline.silver.ground_truth.FRAME_FILE_PATTERN`)."""
        return self.folder / "xml"

    @property
    def gt_motion(self) -> Path:
        return self.folder / "gt_motion.npz"

    @property
    def band_motion(self) -> Path:
        """A rolling-shutter render's per-row-band truth (:mod:`pipeline.silver.rolling_shutter`)."""
        return self.folder / "band_motion.npz"

    def flow_cache(self, *, full_frame: bool = False) -> Path:
        """The flow-cache folder (its arrays: :class:`FlowCache`)."""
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

    def rolling_shutter_video(self, profile: str, condition: str) -> SyntheticVideo:
        """A held-out rolling-shutter Silver clip of ``condition`` (:mod:`pipeline.silver.rolling_shutter`)."""
        return SyntheticVideo(self.synthetic_root(profile) / "rolling_shutter" / condition)

    def contact_sheet(self, profile: str, dataset: str) -> Path:
        return self.synthetic_root(profile) / f"contact_{dataset}.png"

    # --- learning
    def models(self, profile: str) -> Path:
        return self.root / "models" / profile

    def checkpoint(self, profile: str, name: str) -> Path:
        return self.models(profile) / f"{name}.pt"

    def checkpoint_inference(self, profile: str, name: str) -> Path:
        """A checkpoint's numpy export (:func:`inference_weights`)."""
        return inference_weights(self.checkpoint(profile, name))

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

    @property
    def report_notebook(self) -> Path:
        """The report notebook as executed, with its outputs (``report`` asset)."""
        return self.reports / "report.ipynb"

    @property
    def report_html(self) -> Path:
        """The report notebook, executed and exported (``report`` asset)."""
        return self.reports / "report.html"

    @property
    def report_tables(self) -> Path:
        """Every table of the report as strict JSON."""
        return self.reports / "report_tables.json"
