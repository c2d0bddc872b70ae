"""Real videos: the clip collection, per-clip stabilizations with every evaluated method, metric tables."""

import json
from pathlib import Path

import dagster as dg

from pipeline.core import catalogue, clips, tables, video_io
from pipeline.core.atomic import atomic_write_json
from pipeline.core.errors import VideoError
from pipeline.defs.common.checks import output_check_results, output_check_specs
from pipeline.defs.common.methods import method_estimators, run_and_score, runnable_methods, used_weights
from pipeline.defs.common.resources import StorageRoot, ensure_folder
from pipeline.defs.common.weights import ModelWeights, choose_weights, weights_deps, weights_metadata
from pipeline.evaluation import runner
from pipeline.reporting import recording
from pipeline.silver import datasets
from pipeline.stabilizer.plan import DEFAULT_SMOOTHING


class StabilizedVideosConfig(dg.Config):
    """Which methods run on each clip (default: every method of :data:`pipeline.core.catalogue.METHODS`
    whose dependencies are here; the others are skipped with a logged reason)."""

    # names of pipeline.core.catalogue.METHODS ("ours", "paper", "klt", "vidstab", ...) or bare
    # estimator names ("orb-ransac", stabilized with `smoothing`); None = all available methods
    methods: list[str] | None = None
    smoothing: str = DEFAULT_SMOOTHING
    l1_baseline: bool = True      # add Grundmann L1 (SIFT motion + L1 path) when not listed; False drops it
    vidstab: bool = True          # add FFmpeg vid.stab when not listed (and ffmpeg has it); False drops it
    weights: ModelWeights = ModelWeights()  # trained (storage root) else shipped; see ModelWeights
    max_frames: int = 0           # 0 = whole clip
    recordings: bool = True       # a Rerun .rrd per stabilized video (trajectories + frames), next to it
    recording_width: int = 320    # frames in the recordings are downscaled to this width


def requested_methods(config: StabilizedVideosConfig) -> list[str]:
    """The method names a config asks for, baselines added or dropped by its flags."""
    names = list(catalogue.METHODS) if config.methods is None else list(config.methods)
    for flag, name in ((config.l1_baseline, "grundmann-l1"), (config.vidstab, "vidstab")):
        if flag and name not in names:
            names.append(name)
        elif not flag and name in names:
            names.remove(name)
    return list(dict.fromkeys(names))


def build_real_assets(video_folder: str | Path | None = None, profile: datasets.Profile | None = None):
    """Assets over the clips of ``video_folder`` (default :func:`clips.default_video_folder`).

    Partitions are the clip keys found when the definitions load. The learned methods use
    the checkpoints trained on ``profile``'s data (default: ``SYNTHSTAB_PROFILE``) when
    finished, else the shipped ones (:class:`~pipeline.defs.common.weights.ModelWeights`).
    """
    folder = Path(video_folder) if video_folder else clips.default_video_folder()
    profile = profile or datasets.active_profile()
    found = clips.list_clips(folder)
    partitions = dg.StaticPartitionsDefinition([c.key for c in found] or ["none"])
    by_key = {c.key: c for c in found}

    @dg.asset(group_name="real", description="The real shaky clips of the configured folder, with condition labels "
                                             "(a clip that cannot be read is listed with its error).")
    def real_videos(context: dg.AssetExecutionContext, storage: StorageRoot) -> dg.MaterializeResult:
        rows = []
        for clip in clips.list_clips(folder):
            row = {"key": clip.key, "path": str(clip.path), "condition": clip.condition}
            try:
                info = video_io.probe_video(clip.path)
            except VideoError as err:  # one bad clip must not hide the others
                context.log.warning(f"clip {clip.key!r} cannot be read: {err}")
                rows.append({**row, "width": None, "height": None, "fps": None, "frames": None, "audio": None,
                             "error": str(err)})
                continue
            rows.append({**row, "width": info.width, "height": info.height, "fps": round(info.fps, 3),
                         "frames": info.frame_count, "audio": info.has_audio, "error": None})
        atomic_write_json(storage.layout().real_index, rows)
        unreadable = [r["key"] for r in rows if r["error"]]
        return dg.MaterializeResult(metadata={
            "folder": str(folder), "clips": len(rows), "unreadable": dg.MetadataValue.json(unreadable),
            "table": dg.MetadataValue.md(tables.markdown_table(  # unknown cells of an unreadable clip: blank
                [{k: "" if v is None else v for k, v in r.items()} for r in rows],
                ["key", "condition", "width", "height", "fps", "frames", "audio", "error"])),
        })

    @dg.asset(group_name="real", partitions_def=partitions, deps=[real_videos, *weights_deps()],
              check_specs=output_check_specs("stabilized_videos"),
              description="One clip stabilized by every evaluated method (ours, the paper's ablations, "
                          "baselines), with scores; the learned ones with the trained checkpoints "
                          "when finished, else the shipped weights.")
    def stabilized_videos(context: dg.AssetExecutionContext, config: StabilizedVideosConfig,
                          storage: StorageRoot) -> dg.MaterializeResult:
        key = context.partition_key
        if key not in by_key:
            raise dg.Failure(f"no clip {key!r} in {folder}")
        clip = by_key[key]
        try:  # an unreadable clip fails its partition (instead of all-NaN scores)
            video_io.probe_video(clip.path)
        except VideoError as err:
            raise dg.Failure(f"clip {key!r} cannot be read: {err}") from None
        out = storage.layout().stabilized(key)
        out_dir = ensure_folder(out.folder)
        source = clip.path
        if config.max_frames:
            source = out.trimmed_input
            try:
                video_io.trim_video(clip.path, source, max_frames=config.max_frames)
            except VideoError as err:
                raise dg.Failure(f"clip {key!r} cannot be trimmed: {err}") from None
        names = requested_methods(config)
        weights = choose_weights(context, config.weights, storage, profile.name,
                                 method_estimators(names, smoothing=config.smoothing))
        specs, skipped = runnable_methods(context, names, smoothing=config.smoothing, weights=weights)
        rrds = {}

        def record(run) -> None:
            if config.recordings and run.result is not None:
                rrds[run.name] = out.recording(run.name)
                recording.record_stabilization(rrds[run.name], run.result, source, run.video,
                                               width=config.recording_width, info={"clip": key, "method": run.name})

        rows, outputs = run_and_score(context, key, clip.condition, specs, source, out_dir, weights=weights,
                                      on_run=record)
        if rows and all(r.get("error") for r in rows):  # nothing was stabilized: no scores to keep
            raise dg.Failure(f"every method failed on clip {key!r}; the first: {rows[0]['error']}")
        atomic_write_json(out.scores, rows)
        return dg.MaterializeResult(check_results=output_check_results(source, outputs, specs), metadata={
            "clip": key, "condition": clip.condition, "methods": len(rows),
            "skipped": dg.MetadataValue.json(skipped), **weights_metadata(used_weights(specs, weights)),
            "recordings": dg.MetadataValue.json({n: str(p) for n, p in rrds.items()}),
            **({"recording": dg.MetadataValue.path(str(next(iter(rrds.values()))))} if rrds else {}),
            "scores": dg.MetadataValue.md(tables.markdown_table(
                rows, ["method", "fill", "stability", "residual_shake_px", "distortion", "cropping", "valid",
                       "seconds"])),
        })

    @dg.asset(group_name="real", deps=[stabilized_videos],
              description="Method x clip metrics and per-condition averages with success rate.")
    def metric_tables(context: dg.AssetExecutionContext, storage: StorageRoot) -> dg.MaterializeResult:
        rows = []
        for clip in found:
            path = storage.layout().stabilized(clip.key).scores
            if path.is_file():
                rows += json.loads(path.read_text())
            else:
                context.log.warning(f"no scores for {clip.key}: materialize stabilized_videos for it first")
        if not rows:
            raise dg.Failure("no stabilized_videos partitions have been materialized")
        summary = runner.method_summary(rows)
        atomic_write_json(storage.layout().metrics("real_scores"), rows)
        atomic_write_json(storage.layout().metrics("real_summary"), summary)
        return dg.MaterializeResult(metadata={
            "rows": len(rows), "clips": len({r["clip"] for r in rows}),
            "summary": dg.MetadataValue.md(tables.markdown_table(
                summary, ["method", "condition", "videos", "success_rate", "stability", "residual_shake_px",
                          "distortion", "cropping"])),
        })

    return [real_videos, stabilized_videos, metric_tables]
