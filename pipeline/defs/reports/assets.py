"""Reports: the affine-accuracy table (paper Table 4), the flow-accuracy table and the
executed report notebook."""

import json
from pathlib import Path

import dagster as dg

from pipeline.core import catalogue, clips, tables
from pipeline.core.atomic import atomic_write_text
from pipeline.core.errors import SynthstabError
from pipeline.core.layout import REPORT_NOTEBOOK, Layout
from pipeline.defs.common.resources import StorageRoot
from pipeline.defs.common.synthetic import partitions_of
from pipeline.defs.common.weights import ModelWeights, choose_weights, weights_deps, weights_metadata
from pipeline.estimation.factory import make_estimator
from pipeline.evaluation import affine_benchmark
from pipeline.evaluation.weight_sources import training_schedule
from pipeline.reporting import reports
from pipeline.silver import datasets

TEST_DATASET = "adverse_test"


class AffineAccuracyConfig(dg.Config):
    """Which estimators and how many pairs (defaults: every estimator that can be built)."""

    methods: list[str] = []        # empty = every registered estimator whose weights are present
    weights: ModelWeights = ModelWeights()  # trained (storage root) else shipped; see ModelWeights
    real_clips: bool = True        # also frames of the real clips moved by a known similarity
    pairs_per_clip: int = 6
    max_pairs_per_video: int = 40


def buildable_methods(names, weights) -> tuple[list[str], dict[str, str]]:
    """The estimators of ``names`` that can be built here, and why the others cannot.

    ``weights``: estimator -> :class:`~pipeline.evaluation.weight_sources.WeightsChoice` for
    the learned ones (one absent from it loads the shipped weights).
    """
    ok, skipped = [], {}
    for name in names:
        choice = weights.get(name)
        if choice is not None and choice.error:
            skipped[name] = choice.error
            continue
        try:
            make_estimator(name, weights=choice.folder if choice is not None else None)
            ok.append(name)
        except (SynthstabError, ValueError, OSError) as err:  # e.g. a learned variant not trained yet
            skipped[name] = str(err)
    return ok, skipped


def by_weights_folder(methods, weights) -> list[tuple[str | None, list[str]]]:
    """``methods`` grouped by the weights folder each loads (classical ones join the first
    group), so each group is one pass of the benchmark with one folder."""
    groups: dict[str | None, list[str]] = {}
    for name in methods:
        choice = weights.get(name)
        groups.setdefault(str(choice.folder) if choice is not None else None, []).append(name)
    if None in groups and len(groups) > 1:
        classical = groups.pop(None)
        first = next(iter(groups))
        groups[first] = classical + groups[first]
    return list(groups.items())


def merge_accuracy(parts: list[dict], methods: list[str]) -> dict:
    """One :func:`pipeline.evaluation.affine_benchmark.accuracy` result from those of groups
    of ``methods`` run on the same pairs (methods in ``methods`` order)."""
    merged: dict = {}
    for part in parts:
        for bed, result in part.items():
            into = merged.setdefault(bed, {**result, "methods": {}, "conditions": []})
            into["methods"].update(result["methods"])
            into["conditions"] = sorted(set(into["conditions"]) | set(result["conditions"]))
    for result in merged.values():
        result["methods"] = {m: result["methods"][m] for m in methods if m in result["methods"]}
    return merged


class FlowAccuracyConfig(dg.Config):
    """Pairs per held-out video and per real clip; which SilverFlow checkpoint."""

    per_video: int = 8
    pairs_per_clip: int = 4
    weights: str = "auto"   # "auto": the trained f_flow.pt when finished, else the shipped one; or a path


def build_report_assets(video_folder: str | Path | None = None, profile: datasets.Profile | None = None):
    """``affine_accuracy`` and ``report`` (group ``reports``).

    ``profile`` picks the synthetic data (default: ``SYNTHSTAB_PROFILE``); the real clips
    come from ``video_folder`` (default :func:`clips.default_video_folder`).
    """
    folder = Path(video_folder) if video_folder else clips.default_video_folder()
    profile = profile or datasets.active_profile()

    test_gt = dg.AssetDep("gt_motion", partition_mapping=partitions_of([TEST_DATASET], profile))

    @dg.asset(group_name="reports", deps=[test_gt, *weights_deps()],
              description="Table 4: mean corner error (px) per estimator and condition, on the held-out "
                          "synthetic set (when rendered) and on real frames moved by a known similarity; "
                          "learned estimators with the trained checkpoints when finished, else the shipped ones.")
    def affine_accuracy(context: dg.AssetExecutionContext, config: AffineAccuracyConfig,
                        storage: StorageRoot) -> dg.MaterializeResult:
        keys = datasets.dataset_keys(TEST_DATASET, profile)
        videos = [storage.layout().synthetic_video(profile.name, k) for k in keys]
        synthetic = [v.folder for v in videos if v.gt_motion.is_file()]
        if not synthetic:
            context.log.warning(f"no rendered adverse_test videos of profile {profile.name!r}: real frames only")
        real = [c.path for c in clips.list_clips(folder)] if config.real_clips else []
        if not synthetic and not real:
            raise dg.Failure("nothing to evaluate: no rendered adverse_test videos and no real clips")
        names = config.methods or list(catalogue.ESTIMATORS)
        weights = choose_weights(context, config.weights, storage, profile.name, names)
        methods, skipped = buildable_methods(names, weights)
        for name, why in skipped.items():
            context.log.warning(f"skipping {name}: {why}")
        if not methods:
            raise dg.Failure("none of the requested estimators can be built")
        # one benchmark pass per weights folder (trained and shipped may both be in use)
        results = merge_accuracy([affine_benchmark.accuracy(
            synthetic_dirs=synthetic, real_clips=real, methods=group, weights=folder,
            pairs_per_clip=config.pairs_per_clip, max_pairs_per_video=config.max_pairs_per_video)
            for folder, group in by_weights_folder(methods, weights)], methods)
        # the Silver profile of the pairs, read by the report's claims (their scale)
        # and the schedule each learned estimator's weights were trained with (the claims' scale)
        schedules = {m: training_schedule(m, weights[m].folder) for m in methods if m in weights}
        results = {bed: {**result, "profile": profile.name, "schedules": schedules} for bed, result in results.items()}
        path = affine_benchmark.write_json(storage.layout().metrics("affine_accuracy"), results)
        metadata = {"path": dg.MetadataValue.path(str(path)), "methods": len(methods),
                    "synthetic_videos": len(synthetic), "real_clips": len(real),
                    "skipped": dg.MetadataValue.json(skipped),
                    **weights_metadata({m: weights[m] for m in methods if m in weights})}
        for bed in reports.affine_tables(results):
            metadata[f"table_{bed['bed']}"] = dg.MetadataValue.md(
                f"{bed['title']}: mean corner error, px\n\n" + tables.markdown_table(bed["rows"], bed["columns"]))
        return dg.MaterializeResult(metadata=metadata)

    test_renders = dg.AssetDep("rendered_videos", partition_mapping=partitions_of([TEST_DATASET], profile))

    @dg.asset(group_name="reports", deps=[test_renders, catalogue.FLOW_CHECKPOINT],
              description="Optical-flow accuracy: mean end-point error per condition of the learned flow "
                          "(SilverFlow) against DIS (every preset) and Farneback, on the held-out Silver videos "
                          "(rendered weather and the hard screen-space conditions) and on real frames moved by a "
                          "known similarity.")
    def flow_accuracy(context: dg.AssetExecutionContext, config: FlowAccuracyConfig,
                      storage: StorageRoot) -> dg.MaterializeResult:
        from pipeline.evaluation import flow_accuracy as accuracy

        layout = storage.layout()
        held_out = [layout.synthetic_video(profile.name, k) for k in datasets.dataset_keys(TEST_DATASET, profile)]
        synthetic = [v.folder for v in held_out if v.camera.is_file()]
        real = [c.path for c in clips.list_clips(folder)] if config.pairs_per_clip else []
        trained = layout.checkpoint(profile.name, catalogue.FLOW_CHECKPOINT)
        weights = (trained if trained.is_file() else None) if config.weights == "auto" else config.weights
        metadata, results = {"weights": str(weights or "shipped")}, {}
        beds = accuracy.flow_beds(synthetic, real, per_video=config.per_video, pairs_per_clip=config.pairs_per_clip)
        for bed in accuracy.BED_TITLES.keys() - beds.keys():
            context.log.warning(f"flow accuracy: no {bed} pairs")
        for bed, pairs in beds.items():
            errors = accuracy.evaluate(pairs, weights=weights)
            results[bed] = accuracy.summarize(errors)
            metadata[f"table_{bed}"] = dg.MetadataValue.md(accuracy.format_table(errors))
        if not results:
            raise dg.Failure("nothing to evaluate: no rendered adverse_test videos and no real clips")
        path = layout.metrics("flow_accuracy")
        atomic_write_text(path, json.dumps(results, indent=2))
        return dg.MaterializeResult(metadata={"path": dg.MetadataValue.path(str(path)), **metadata})

    @dg.asset(group_name="reports", deps=["metric_tables", affine_accuracy],
              description="The report (Tables 1-5 beside the paper's, the paper's five claims with verdicts, "
                          "the shake-vs-crop curve, trajectory plots, frame strips): "
                          "notebooks/report.py executed by papermill, exported to HTML.")
    def report(context: dg.AssetExecutionContext, storage: StorageRoot) -> dg.MaterializeResult:
        layout = Layout(storage.layout().root.resolve())  # the kernel needs absolute paths
        params = reports.notebook_parameters(layout, profile.name)
        missing = [k for k in ("scores_path", "affine_path") if not Path(params[k]).is_file()]
        for key in missing:
            context.log.warning(f"{key}: no file at {params[key]}; that section of the report is empty")
        ipynb, html = reports.run_notebook(REPORT_NOTEBOOK, params, ipynb_path=layout.report_notebook,
                                           html_path=layout.report_html)
        data = reports.report_tables(params["scores_path"], params["affine_path"], params["synthetic_root"],
                                     params["real_index_path"], params["synthetic_scores_path"],
                                     params["crop_curve_path"], params["models_path"])
        return dg.MaterializeResult(metadata={
            "html": dg.MetadataValue.path(str(html)), "notebook": dg.MetadataValue.path(str(ipynb)),
            "tables_json": dg.MetadataValue.path(str(layout.report_tables)),
            "methods": dg.MetadataValue.json(data["methods"]), "missing_inputs": dg.MetadataValue.json(missing),
            "html_kib": round(html.stat().st_size / 1024, 1),
            "preview": dg.MetadataValue.md(reports.preview_markdown(data)),
            "claims": dg.MetadataValue.json({c["id"]: c["verdict"] for c in data["claims"]["claims"]}),
        })

    return [affine_accuracy, flow_accuracy, report]
