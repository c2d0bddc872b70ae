"""Real videos: the clip collection, per-clip stabilizations with every classical method, metric tables."""

import json
import time
from pathlib import Path

import dagster as dg

from ... import baselines, clips, metrics, tables, video_io
from ...estimators import CLASSICAL_METHODS
from ...stabilize import DEFAULT_SMOOTHING, stabilize_video, write_transforms_csv
from ...storage import atomic_write_json
from ..resources import StorageRoot


class StabilizedVideosConfig(dg.Config):
    """Which methods run on each clip (defaults: every classical estimator + baselines)."""

    methods: list[str] = list(CLASSICAL_METHODS)
    smoothing: str = DEFAULT_SMOOTHING
    l1_baseline: bool = True      # Grundmann L1 path with SIFT motion (paper's baseline and ablation)
    vidstab: bool = True          # FFmpeg vid.stab, when ffmpeg has it
    max_frames: int = 0           # 0 = whole clip


def build_real_assets(video_folder: str | Path | None = None):
    """Assets over the clips of ``video_folder`` (default :func:`clips.default_video_folder`).

    Partitions are the clip keys found when the definitions load.
    """
    folder = Path(video_folder) if video_folder else clips.default_video_folder()
    found = clips.list_clips(folder)
    partitions = dg.StaticPartitionsDefinition([c.key for c in found] or ["none"])
    by_key = {c.key: c for c in found}

    @dg.asset(group_name="real", description="The real shaky clips of the configured folder, with condition labels.")
    def real_videos(storage: StorageRoot) -> dg.MaterializeResult:
        rows = []
        for clip in clips.list_clips(folder):
            info = video_io.probe_video(clip.path)
            rows.append({"key": clip.key, "path": str(clip.path), "condition": clip.condition,
                         "width": info.width, "height": info.height, "fps": round(info.fps, 3),
                         "frames": info.frame_count, "audio": info.has_audio})
        atomic_write_json(storage.path("real_videos", "index.json"), rows)
        return dg.MaterializeResult(metadata={
            "folder": str(folder), "clips": len(rows),
            "table": dg.MetadataValue.md(tables.markdown_table(rows, ["key", "condition", "width", "height", "fps",
                                                                      "frames", "audio"])),
        })

    @dg.asset(group_name="real", partitions_def=partitions, deps=[real_videos],
              description="One clip stabilized by every classical method (+ L1 and vid.stab), with scores.")
    def stabilized_videos(context: dg.AssetExecutionContext, config: StabilizedVideosConfig,
                          storage: StorageRoot) -> dg.MaterializeResult:
        key = context.partition_key
        if key not in by_key:
            raise dg.Failure(f"no clip {key!r} in {folder}")
        clip = by_key[key]
        out_dir = storage.folder("stabilized", key)
        source = clip.path
        if config.max_frames:
            source = out_dir / "input.mp4"
            video_io.trim_video(clip.path, source, max_frames=config.max_frames)
        runs = [(m, m, config.smoothing) for m in config.methods]
        if config.l1_baseline:
            runs.append(("grundmann-l1", "sift-ransac", "l1"))
        rows = []
        for name, motion_method, smoothing in runs:
            out = out_dir / f"{name}.mp4"
            t0 = time.perf_counter()
            result = stabilize_video(source, out, motion_method=motion_method, smoothing=smoothing)
            seconds = time.perf_counter() - t0
            write_transforms_csv(out_dir / f"{name}.transforms.csv", result)
            scores = metrics.score_videos(video_io.iter_frames(source), video_io.iter_frames(out))
            rows.append({"clip": key, "condition": clip.condition, "method": name, "seconds": round(seconds, 2),
                         "crop_used": round(result.plan.crop, 3), "failed_pairs": result.track.n_failed,
                         **scores.as_dict()})
            context.log.info(f"{key} {name}: stability {scores.stability:.3f} in {seconds:.1f}s")
        if config.vidstab and baselines.has_vidstab():
            out = out_dir / "vidstab.mp4"
            t0 = time.perf_counter()
            baselines.run_vidstab(source, out)
            seconds = time.perf_counter() - t0
            scores = metrics.score_videos(video_io.iter_frames(source), video_io.iter_frames(out))
            rows.append({"clip": key, "condition": clip.condition, "method": "vidstab",
                         "seconds": round(seconds, 2), "crop_used": float("nan"), "failed_pairs": 0,
                         **scores.as_dict()})
        atomic_write_json(out_dir / "scores.json", rows)
        return dg.MaterializeResult(metadata={
            "clip": key, "condition": clip.condition, "methods": len(rows),
            "scores": dg.MetadataValue.md(tables.markdown_table(
                rows, ["method", "stability", "residual_shake_px", "distortion", "cropping", "valid", "seconds"])),
        })

    @dg.asset(group_name="real", deps=[stabilized_videos],
              description="Method x clip metrics and per-condition averages with success rate.")
    def metric_tables(context: dg.AssetExecutionContext, storage: StorageRoot) -> dg.MaterializeResult:
        rows = []
        for clip in found:
            path = storage.base() / "stabilized" / clip.key / "scores.json"
            if path.is_file():
                rows += json.loads(path.read_text())
            else:
                context.log.warning(f"no scores for {clip.key}: materialize stabilized_videos for it first")
        if not rows:
            raise dg.Failure("no stabilized_videos partitions have been materialized")
        summary = tables.condition_summary(rows)
        atomic_write_json(storage.path("metrics", "real_scores.json"), rows)
        atomic_write_json(storage.path("metrics", "real_summary.json"), summary)
        return dg.MaterializeResult(metadata={
            "rows": len(rows), "clips": len({r["clip"] for r in rows}),
            "summary": dg.MetadataValue.md(tables.markdown_table(
                summary, ["method", "condition", "videos", "success_rate", "stability", "residual_shake_px",
                          "distortion", "cropping"])),
        })

    return [real_videos, stabilized_videos, metric_tables]
