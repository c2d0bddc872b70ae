"""Held-out synthetic evaluation: every method on each ``adverse_test`` video, scored with the
real-clip metrics plus the camera-path error against the true motion (group ``evaluation``).

Partitioned per held-out video of the active profile; each partition reads the rendered
``frames.mp4`` and ``gt_motion.npz`` of ``synthetic/<profile>/<key>/``.
"""

import json

import dagster as dg

from ... import evaluation, tables
from ...atomic import atomic_write_json
from ...errors import SynthstabError
from ...silver import datasets
from ...stabilize import DEFAULT_SMOOTHING
from ..resources import StorageRoot
from ..synthetic.assets import load_recipe

TEST_DATASET = "adverse_test"
SCORE_COLUMNS = ["method", "path_error_px", "stability", "residual_shake_px", "distortion", "cropping", "valid",
                 "seconds"]
SUMMARY_COLUMNS = ["method", "condition", "videos", "success_rate", "path_error_px", "stability",
                   "residual_shake_px", "distortion", "cropping"]


class SyntheticStabilizedConfig(dg.Config):
    """Which methods run on each held-out video (default: all of :data:`pipeline.evaluation.METHODS`
    whose dependencies are here; the others are skipped with a logged reason)."""

    methods: list[str] | None = None   # method names or bare estimator names; None = all available
    smoothing: str = DEFAULT_SMOOTHING    # smoother for bare estimator names
    weights: str = ""                     # folder of the learned checkpoints (default: assets/models)


def runnable_methods(context, methods, *, smoothing: str, weights: str | None):
    """``(specs, skipped)`` of :func:`pipeline.evaluation.available_methods`, each skip logged;
    a ``dg.Failure`` when none can run."""
    try:
        specs, skipped = evaluation.available_methods(methods, smoothing=smoothing, weights=weights or None)
    except SynthstabError as err:
        raise dg.Failure(str(err)) from None
    for name, why in skipped.items():
        context.log.warning(f"skipping {name}: {why}")
    if not specs:
        raise dg.Failure("none of the requested methods can run here")
    return specs, skipped


def build_evaluation_assets(profile: datasets.Profile | None = None):
    """``synthetic_stabilized`` (partitioned per held-out video) and ``synthetic_metric_tables``."""
    profile = profile or datasets.active_profile()
    keys = datasets.dataset_keys(TEST_DATASET, profile)
    partitions = dg.StaticPartitionsDefinition(keys or ["none"])

    @dg.asset(group_name="evaluation", partitions_def=partitions,
              deps=[dg.AssetDep("gt_motion", partition_mapping=dg.IdentityPartitionMapping())],
              description="One held-out synthetic video stabilized by every evaluated method; metric scores "
                          "and the camera-path error against the true motion.")
    def synthetic_stabilized(context: dg.AssetExecutionContext, config: SyntheticStabilizedConfig,
                             storage: StorageRoot) -> dg.MaterializeResult:
        key = context.partition_key
        if key not in keys:
            raise dg.Failure(f"{key!r} is not a held-out video of profile {profile.name!r}")
        video_dir = storage.synthetic_video(profile.name, key)
        source, gt_path = video_dir / "frames.mp4", video_dir / "gt_motion.npz"
        for path, asset in ((source, "rendered_videos"), (gt_path, "gt_motion")):
            if not path.is_file():
                raise dg.Failure(f"no {path.name} for {key}: materialize {asset} first")
        condition = load_recipe(storage, profile, key).condition
        try:
            true_params = evaluation.load_true_motion(gt_path)
        except SynthstabError as err:
            raise dg.Failure(str(err)) from None
        specs, skipped = runnable_methods(context, config.methods, smoothing=config.smoothing, weights=config.weights)
        out_dir = storage.folder("evaluation", "synthetic", profile.name, key)
        runs = []
        for name, spec in specs.items():
            run = evaluation.run_method(name, spec, source, out_dir, weights=config.weights or None)
            if run.error:
                context.log.warning(f"{key} {name} failed: {run.error}")
            runs.append(run)
        rows = [{"clip": key, "condition": condition, **row,
                 "motion": specs[row["method"]].motion, "smoothing": specs[row["method"]].smoothing}
                for row in evaluation.score_runs(source, runs, true_params=true_params)]
        path = atomic_write_json(out_dir / "scores.json", rows)
        return dg.MaterializeResult(metadata={
            "video": key, "condition": condition, "methods": len(rows), "path": dg.MetadataValue.path(str(path)),
            "skipped": dg.MetadataValue.json(skipped),
            "scores": dg.MetadataValue.md(tables.markdown_table(rows, SCORE_COLUMNS)),
        })

    @dg.asset(group_name="evaluation", deps=[synthetic_stabilized],
              description="Held-out synthetic set: method x video rows and per-condition averages (success rate, "
                          "camera-path error) -> metrics/synthetic_scores.json, synthetic_summary.json.")
    def synthetic_metric_tables(context: dg.AssetExecutionContext, storage: StorageRoot) -> dg.MaterializeResult:
        rows = []
        for key in keys:
            path = storage.base() / "evaluation" / "synthetic" / profile.name / key / "scores.json"
            if path.is_file():
                rows += json.loads(path.read_text())
            else:
                context.log.warning(f"no scores for {key}: materialize synthetic_stabilized for it first")
        if not rows:
            raise dg.Failure("no synthetic_stabilized partitions have been materialized")
        summary = evaluation.method_summary(rows)
        scores_path = atomic_write_json(storage.path("metrics", "synthetic_scores.json"), rows)
        atomic_write_json(storage.path("metrics", "synthetic_summary.json"), summary)
        return dg.MaterializeResult(metadata={
            "rows": len(rows), "videos": len({r["clip"] for r in rows}), "profile": profile.name,
            "path": dg.MetadataValue.path(str(scores_path)),
            "summary": dg.MetadataValue.md(tables.markdown_table(summary, SUMMARY_COLUMNS)),
        })

    return [synthetic_stabilized, synthetic_metric_tables]
