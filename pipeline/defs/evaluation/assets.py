"""Held-out synthetic evaluation: every method on each ``adverse_test`` video, scored with the
real-clip metrics plus the camera-path error against the true motion (group ``evaluation``).

Partitioned per held-out video of the active profile; each partition reads the rendered
``frames.mp4`` and ``gt_motion.npz`` of ``synthetic/<profile>/<key>/``.
"""

import json

import dagster as dg

from pipeline.core import tables
from pipeline.core.atomic import atomic_write_json
from pipeline.core.errors import SynthstabError
from pipeline.defs.common.checks import output_check_results, output_check_specs
from pipeline.defs.common.methods import method_estimators, run_and_score, runnable_methods, used_weights
from pipeline.defs.common.resources import StorageRoot, ensure_folder
from pipeline.defs.common.synthetic import load_recipe
from pipeline.defs.common.weights import ModelWeights, choose_weights, weights_deps, weights_metadata
from pipeline.evaluation import runner
from pipeline.silver import datasets
from pipeline.stabilizer.plan import DEFAULT_SMOOTHING

TEST_DATASET = "adverse_test"
SCORE_COLUMNS = ["method", "path_error_px", "stability", "residual_shake_px", "distortion", "cropping", "valid",
                 "seconds"]
SUMMARY_COLUMNS = ["method", "condition", "videos", "success_rate", "path_error_px", "stability",
                   "residual_shake_px", "distortion", "cropping"]


class SyntheticStabilizedConfig(dg.Config):
    """Which methods run on each held-out video (default: all of :data:`pipeline.core.catalogue.METHODS`
    whose dependencies are here; the others are skipped with a logged reason)."""

    methods: list[str] | None = None   # method names or bare estimator names; None = all available
    # keep the last run's rows of the methods not run now (add methods without rerunning all)
    keep_other_methods: bool = False
    smoothing: str = DEFAULT_SMOOTHING    # smoother for bare estimator names
    weights: ModelWeights = ModelWeights()  # trained (storage root) else shipped; see ModelWeights


def build_evaluation_assets(profile: datasets.Profile | None = None):
    """``synthetic_stabilized`` (partitioned per held-out video) and ``synthetic_metric_tables``."""
    profile = profile or datasets.active_profile()
    keys = datasets.dataset_keys(TEST_DATASET, profile)
    partitions = dg.StaticPartitionsDefinition(keys or ["none"])

    @dg.asset(group_name="evaluation", partitions_def=partitions,
              deps=[dg.AssetDep("gt_motion", partition_mapping=dg.IdentityPartitionMapping()), *weights_deps()],
              check_specs=output_check_specs("synthetic_stabilized"),
              description="One held-out synthetic video stabilized by every evaluated method; metric scores "
                          "and the camera-path error against the true motion. Learned methods use the "
                          "trained checkpoints when finished, else the shipped weights.")
    def synthetic_stabilized(context: dg.AssetExecutionContext, config: SyntheticStabilizedConfig,
                             storage: StorageRoot) -> dg.MaterializeResult:
        key = context.partition_key
        if key not in keys:
            raise dg.Failure(f"{key!r} is not a held-out video of profile {profile.name!r}")
        files = storage.layout().synthetic_video(profile.name, key)
        source, gt_path = files.frames, files.gt_motion
        for path, asset in ((source, "rendered_videos"), (gt_path, "gt_motion")):
            if not path.is_file():
                raise dg.Failure(f"no {path.name} for {key}: materialize {asset} first")
        condition = load_recipe(storage, profile, key).condition
        try:
            true_params = runner.load_true_motion(gt_path)
        except SynthstabError as err:
            raise dg.Failure(str(err)) from None
        weights = choose_weights(context, config.weights, storage, profile.name,
                                 method_estimators(config.methods, smoothing=config.smoothing))
        specs, skipped = runnable_methods(context, config.methods, smoothing=config.smoothing, weights=weights)
        out = storage.layout().synthetic_evaluation(profile.name, key)
        out_dir = ensure_folder(out.folder)
        rows, outputs = run_and_score(context, key, condition, specs, source, out_dir, weights=weights,
                                      true_params=true_params)
        kept = []
        if config.keep_other_methods and out.scores.is_file():
            try:
                previous = json.loads(out.scores.read_text())
                merged = runner.merge_score_rows(previous, rows)
            except (ValueError, KeyError, TypeError) as err:
                raise dg.Failure(f"cannot keep the earlier rows of {out.scores}: {err}") from None
            kept = sorted({r["method"] for r in merged} - {r["method"] for r in rows})
            rows = merged
        path = atomic_write_json(out.scores, rows)
        return dg.MaterializeResult(check_results=output_check_results(source, outputs, specs), metadata={
            "video": key, "condition": condition, "methods": len(rows), "path": dg.MetadataValue.path(str(path)),
            "skipped": dg.MetadataValue.json(skipped), "kept_from_earlier_run": dg.MetadataValue.json(kept),
            **weights_metadata(used_weights(specs, weights)),
            "scores": dg.MetadataValue.md(tables.markdown_table(rows, SCORE_COLUMNS)),
        })

    @dg.asset(group_name="evaluation", deps=[synthetic_stabilized],
              description="Held-out synthetic set: method x video rows and per-condition averages (success rate, "
                          "camera-path error) -> metrics/synthetic_scores.json, synthetic_summary.json.")
    def synthetic_metric_tables(context: dg.AssetExecutionContext, storage: StorageRoot) -> dg.MaterializeResult:
        rows = []
        for key in keys:
            path = storage.layout().synthetic_evaluation(profile.name, key).scores
            if path.is_file():
                rows += json.loads(path.read_text())
            else:
                context.log.warning(f"no scores for {key}: materialize synthetic_stabilized for it first")
        if not rows:
            raise dg.Failure("no synthetic_stabilized partitions have been materialized")
        summary = runner.method_summary(rows)
        scores_path = atomic_write_json(storage.layout().metrics("synthetic_scores"), rows)
        atomic_write_json(storage.layout().metrics("synthetic_summary"), summary)
        return dg.MaterializeResult(metadata={
            "rows": len(rows), "videos": len({r["clip"] for r in rows}), "profile": profile.name,
            "path": dg.MetadataValue.path(str(scores_path)),
            "summary": dg.MetadataValue.md(tables.markdown_table(summary, SUMMARY_COLUMNS)),
        })

    return [synthetic_stabilized, synthetic_metric_tables]
