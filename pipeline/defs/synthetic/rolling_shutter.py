"""Held-out rolling-shutter Silver clips and what the stabilizer leaves of their wobble.

One partition per condition: the clip of :func:`pipeline.evaluation.silver_rolling_shutter.held_out_recipe`
(a vibrating camera, seeds no dataset draws from) at the profile's size, rendered row by row
with a :data:`READOUT_MS` readout, its exact per-row-band truth checked; then the default,
the similarity model and (where FFmpeg has it) vid.stab, measured against that truth.
"""

import dagster as dg
import numpy as np

from pipeline.core.conditions import CONDITIONS
from pipeline.defs.common.resources import StorageRoot, image_md
from pipeline.silver import datasets, generate, previews

#: The rolling-shutter readout of the clips (ms): a phone's or action cam's.
READOUT_MS = 30.0


def build_rolling_shutter_assets(profile: datasets.Profile | None = None):
    profile = profile or datasets.active_profile()
    partitions = dg.StaticPartitionsDefinition(list(CONDITIONS))

    def recipe_of(condition: str):
        from pipeline.evaluation.silver_rolling_shutter import held_out_recipe

        return held_out_recipe(condition, n_frames=profile.n_frames, width=profile.width, height=profile.height,
                               complexity=profile.complexity)

    @dg.asset(group_name="synthetic", partitions_def=partitions,
              check_specs=[dg.AssetCheckSpec("band_truth", asset="rolling_shutter_videos",
                                             description="the per-row-band truth is finite, well formed and "
                                                         "agrees with each pair's global motion")],
              description=f"A held-out Silver clip filmed with a {READOUT_MS:g} ms rolling shutter (each row at "
                          "its own instant) and a vibrating camera, with exact per-row-band motion truth.")
    def rolling_shutter_videos(context: dg.AssetExecutionContext, storage: StorageRoot) -> dg.MaterializeResult:
        from pipeline.silver.rolling_shutter import check_band_motion, render_rolling_video

        condition = context.partition_key
        recipe = recipe_of(condition)
        files = storage.layout().rolling_shutter_video(profile.name, condition)
        summary = render_rolling_video(recipe, files.folder, READOUT_MS / 1000.0)
        problems = check_band_motion(files.band_motion, n_frames=recipe.n_frames)
        strip = previews.frame_strip(generate.first_frames(files.frames, recipe.n_frames), n=4)
        return dg.MaterializeResult(
            check_results=[dg.AssetCheckResult(check_name="band_truth", passed=not problems,
                                               metadata={"problems": "; ".join(problems) or "none"})],
            metadata={**summary, "condition": condition, "seed": recipe.seed, "preview": image_md(strip, condition)})

    @dg.asset(group_name="synthetic", partitions_def=partitions, deps=[rolling_shutter_videos],
              description="Wobble and residual shake left on the rolling-shutter clip (px, exact truth): the "
                          "default, the similarity model (--rolling-shutter off) and vid.stab.")
    def rolling_shutter_scores(context: dg.AssetExecutionContext, storage: StorageRoot) -> dg.MaterializeResult:
        from pipeline.evaluation import silver_rolling_shutter as srs
        from pipeline.silver.rolling_shutter import shutter_timeline
        from pipeline.silver.scene import build_world

        condition = context.partition_key
        recipe = recipe_of(condition)
        files = storage.layout().rolling_shutter_video(profile.name, condition)
        if not files.band_motion.is_file():
            raise dg.Failure(f"rolling_shutter_videos[{condition}] has not been materialized")
        timeline = shutter_timeline(recipe, build_world(recipe).route, READOUT_MS / 1000.0)
        rows = srs.measure_video(files.folder, recipe, timeline)
        table = "| method | wobble px | shake px |\n|---|---|---|\n" + "\n".join(
            f"| {m} | {r['wobble_px']:.3f} | {r['shake_px']:.3f} |" for m, r in rows.items())
        default = rows["default"]
        return dg.MaterializeResult(metadata={
            "scores": dg.MetadataValue.md(table), "default_wobble_px": float(default["wobble_px"]),
            "input_wobble_px": float(rows["input"]["wobble_px"]),
            "readout_found_ms": None if default.get("est_readout_ms") is None else float(default["est_readout_ms"]),
            "rows_rectified": bool(default.get("rectified", False)),
            "finite": bool(np.isfinite([r["wobble_px"] for r in rows.values()]).all())})

    return [rolling_shutter_videos, rolling_shutter_scores]
