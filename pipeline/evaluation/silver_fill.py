"""The full-frame fill on held-out Silver: a wider rendered field of view is the truth of the border.

The yardstick's fill benchmark (:mod:`pipeline.evaluation.fill_quality`) films real stills:
planes, no parallax, no moving objects. Silver renders a 3-D city, so it can film the same
shot on a **larger sensor**: the same camera and focal length, :func:`fill_quality.pad_px`
more pixels on every side (the principal point moved by as much), Silver's own weather
applied to the whole padded frame. The video the stabilizer reads is the centre (the
camera's own sensor); the truth of any output pixel is the padded frame of that instant at
the pixel's preimage, exactly as on the yardstick (:func:`fill_quality.truth_luma` with a
sensor). There the scene has depth, people and cars move, rain and snow fall in 3-D: the
parallax, ghosting and stale-content risks of a motion-compensated mosaic are all in play.

Scored as the yardstick's benchmark scores (:func:`fill_quality.score_clip`: the pixels our
fill makes, luma PSNR and SSIM, flicker), beside the same naive fills. The flicker's motion
compensation uses each pair's exact global similarity (the fit to the exact static flow,
:func:`pipeline.silver.ground_truth.exact_pair_motions`): with parallax that is an
approximation, the same for every fill and for the truth's own flicker. There is no
"exact motion" fill here (no similarity is exact in 3-D).

Clips: :data:`SEED_BASE`, a seed range no dataset draws from (never trained on).
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.core import geometry, motion
from pipeline.evaluation import fill_quality as fq
from pipeline.evaluation import fill_tables

__all__ = ["render_sensor_video", "measure_clip", "run_silver_fill", "SEED_BASE"]

#: Seeds of the fill clips: a range no dataset draws from.
SEED_BASE = 960_000


def render_sensor_video(recipe, pad: int, *, weather: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                            np.ndarray]:
    """Render ``recipe`` on a sensor ``pad`` px larger on every side, its weather applied to
    the whole sensor (``weather=False``: the renders as they are).

    Returns
    -------
    sensor : (N, H + 2 pad, W + 2 pad, 3) uint8 BGR; depth : (N, H, W) float32 of the
    camera's own frame; poses : (N, 4, 4); K : (3, 3) intrinsics of the camera's own frame.
    """
    from pipeline.silver.camera import camera_trajectory
    from pipeline.silver.city.sky import sun_shadows
    from pipeline.silver.render import Renderer
    from pipeline.silver.scene import build_world
    from pipeline.silver.weather import WeatherEffect

    world = build_world(recipe)
    track = camera_trajectory(recipe, world.route)
    w, h = recipe.width + 2 * pad, recipe.height + 2 * pad
    k_sensor = track.K.copy()
    k_sensor[0, 2] += pad
    k_sensor[1, 2] += pad
    effect = WeatherEffect(recipe, k_sensor, w, h) if weather else None
    sensor = np.empty((len(track.poses), h, w, 3), np.uint8)
    depth = np.empty((len(track.poses), recipe.height, recipe.width), np.float32)
    with Renderer(world, k_sensor, w, h, shadows=sun_shadows(recipe)) as renderer:
        for i, (pose, t) in enumerate(zip(track.poses, track.times)):
            bgr, d = renderer.render(pose, float(t))
            sensor[i] = effect.apply(bgr, d, pose, float(t)) if effect is not None else bgr
            depth[i] = d[pad:pad + recipe.height, pad:pad + recipe.width]
    return sensor, depth, track.poses, track.K


def _world_to_output(corrections: np.ndarray, poses: np.ndarray, K: np.ndarray, depth: np.ndarray,
                     width: int, height: int) -> np.ndarray:
    """(N, 3, 3) frame 0 -> output ``i`` maps: the corrections after the exact pair similarities chained."""
    from pipeline.silver.ground_truth import exact_pair_motions

    params, _, _ = exact_pair_motions(poses, K, width, height, depth)
    params = np.where(np.isfinite(params), params, motion.IDENTITY)
    chain = [np.eye(3)]
    for p in params:
        chain.append(geometry.homogeneous(motion.params_to_matrix(p, width, height)) @ chain[-1])
    return geometry.homogeneous(corrections) @ np.stack(chain)[:len(corrections)]


def measure_clip(recipe, work: Path, *, pad: int, motion_method: str | None = None) -> dict:
    """One row: ``recipe`` rendered on the larger sensor, stabilized full-frame end to end, scored."""
    from pipeline.core import catalogue
    from pipeline.evaluation.yardstick.run import write_input

    w, h = recipe.width, recipe.height
    sensor, depth, poses, K = render_sensor_video(recipe, pad)
    video = write_input(fq.crop_sensor(sensor, pad), work / "input.mp4", fps=recipe.fps)
    run = fq.stabilize_full_frame(video, work / "ours.mp4", motion_method=motion_method or catalogue.DEFAULT_ESTIMATOR)
    n, corr = run.n, run.corrections
    outputs = {fq.OURS: run.ours.y, **fq.naive_fills(run.planes, corr)}
    truth, valid = fq.truth_luma(corr, width=w, height=h, pad=pad, sensor=sensor[:n])
    scores = fq.score_clip(truth, valid, run.ours.filled, outputs,
                           _world_to_output(corr, poses[:n], K, depth[:n], w, h))
    return fq.fill_row(run, scores, valid, scene=recipe.name, condition=recipe.condition)


def run_silver_fill(*, conditions: Sequence[str] = ("normal", "fog", "rain", "snow", "night"), n_frames: int = 72,
                    width: int = 456, height: int = 256, complexity: float = 0.5, seed: int = 0,
                    markdown: bool = True, json_path=None) -> dict:
    """One held-out clip per condition: ``{"config", "rows", "summary", "table"}`` (the
    yardstick benchmark's summary and tables, :func:`fill_tables.summarise` /
    :func:`fill_tables.format_tables`); ``json_path``: also written there (strict JSON)."""
    from pipeline.silver.recipe import sample_recipe

    pad = fq.pad_px(height)
    rows: list[dict] = []
    work_root = Path(tempfile.mkdtemp(prefix="synthstab-silver-fill-"))
    try:
        for k, condition in enumerate(conditions):
            recipe = sample_recipe(SEED_BASE + 10 * seed + k, condition=condition, n_frames=n_frames, width=width,
                                   height=height, complexity=complexity)
            work = work_root / condition
            work.mkdir(parents=True, exist_ok=True)
            print(f"silver fill: {recipe.name} ({condition})", file=sys.stderr)
            row = measure_clip(recipe, work, pad=pad)
            rows.append(row)
            print("  " + ", ".join(f"{name} {fill_tables.number(v['psnr'], 1)} dB" for name, v in row["fills"].items()),
                  file=sys.stderr)
            shutil.rmtree(work, ignore_errors=True)
    finally:
        shutil.rmtree(work_root, ignore_errors=True)
    from pipeline.core import catalogue

    results = {"config": {"conditions": list(conditions), "frames": n_frames, "width": width, "height": height,
                          "pad_px": pad, "seed": seed, "motion": catalogue.DEFAULT_ESTIMATOR,
                          "fills": [fq.OURS, *fq.NAIVE]},
               "rows": rows, "summary": fill_tables.summarise(rows)}
    if json_path:
        from pipeline.core.atomic import atomic_write_json

        atomic_write_json(json_path, results)
    return {**results, "table": fill_tables.format_tables(results, markdown=markdown)}
