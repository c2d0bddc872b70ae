"""Rolling shutter on held-out Silver: the default's wobble and shake with exact per-row truth.

The yardstick's rolling-shutter bed (:mod:`pipeline.evaluation.yardstick.rolling_shutter`)
moves a real still: a plane, no parallax, no moving objects. Silver renders a 3-D city
row by row (:mod:`pipeline.silver.rolling_shutter`), so the same measures can be made on
depth, parallax, people and cars, and Silver's own rain, fog, snow and night.

A method is known by its backward map (output pixel -> input pixel). Input pixel ``p`` of
frame ``i`` shows a world point, at its depth, seen from the pose of its row; the intended
view (the shake-free camera at the frame's mid-exposure) shows that point at ``v``
(:func:`pipeline.silver.rolling_shutter.view_positions`). On the yardstick's grid of output
pixels ``q`` each frame's ``v -> q`` is fitted by one similarity; ``wobble_px`` is what is
left of it per output row band, ``shake_px`` the high-pass of those similarities: the
yardstick's measures (:func:`pipeline.evaluation.yardstick.rolling_shutter.band_displacements`,
:func:`~pipeline.evaluation.yardstick.measures.residual_measures`). Parallax between the
shaky and the shake-free camera leaves a little of both even with a global shutter, so each
clip is also rendered with readout 0: that row is the floor. vid.stab is known by the maps
its transforms apply (:func:`pipeline.evaluation.baselines.vidstab_maps`), measured the same way.

The camera: each recipe's own walk and pan, with its shake replaced by a vibration-like
profile (dominant frequency :data:`VIBRATION_HZ`, sinusoids spread over half to twice it,
rotation amplitude :data:`VIBRATION_DEG`, almost no translation), as a vehicle or a drone
mount shakes. Seeds from :data:`SEED_BASE`, disjoint from every dataset's
(:data:`pipeline.silver.datasets.DATASET_SEED_BASE`): never trained on.
"""

from __future__ import annotations

import dataclasses
import shutil
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.core.layout import SyntheticVideo
from pipeline.evaluation import baselines
from pipeline.evaluation.yardstick import rolling_shutter as bed
from pipeline.evaluation.yardstick.measures import residual_measures
from pipeline.evaluation.yardstick.run import VIDSTAB

__all__ = ["silver_measures", "measure_video", "run_silver_rolling_shutter", "vibrating", "held_out_recipe", "SEED_BASE"]

#: Seeds of the rolling-shutter clips: a range no dataset draws from.
SEED_BASE = 950_000
#: The vibration that replaces each recipe's hand shake (Hz, degrees of rotation amplitude).
VIBRATION_HZ, VIBRATION_DEG = 9.0, 0.35
#: The methods measured: the default (``--rolling-shutter auto``) and the similarity model.
METHODS = {"default": "auto", "learned": "off"}


def vibrating(recipe, *, hz: float = VIBRATION_HZ, degrees: float = VIBRATION_DEG):
    """``recipe`` with its shake replaced by a vibration of ``hz`` and ``degrees`` (translation 2 mm)."""
    camera = dataclasses.replace(recipe.camera, shake_frequency_hz=float(hz), shake_rotation_deg=float(degrees),
                                 shake_translation_m=0.002)
    return dataclasses.replace(recipe, camera=camera)


def held_out_recipe(condition: str, *, n_frames: int = 72, width: int = 456, height: int = 256,
                    complexity: float = 0.5, seed: int = 0, index: int | None = None):
    """The bed's clip of ``condition``: a Silver recipe from :data:`SEED_BASE`, vibrating."""
    from pipeline.core.conditions import CONDITIONS
    from pipeline.silver.recipe import sample_recipe

    k = CONDITIONS.index(condition) if index is None else int(index)
    return vibrating(sample_recipe(SEED_BASE + 10 * seed + k, condition=condition, n_frames=n_frames, width=width,
                                   height=height, complexity=complexity))


def silver_measures(depth: np.ndarray, timeline, backward, width: int, height: int) -> dict:
    """``wobble_px``, ``shake_px``, ``roll_deg``, ``zoom`` of a method on a rolling-shutter Silver clip.

    Parameters
    ----------
    depth : (N, H, W) the clip's depth; timeline : its
        :class:`pipeline.silver.rolling_shutter.ShutterTimeline` (row poses, intended poses).
    backward : callable ``(frame, (G, 2) output px) -> (G, 2) input px``.
    """
    from pipeline.silver.rolling_shutter import view_positions

    q = bed.output_grid(width, height)
    v = np.empty((len(depth), len(q), 2))
    for i in range(len(depth)):
        p = np.asarray(backward(i, q), dtype=np.float64)
        v[i] = view_positions(depth[i], p[:, 0], p[:, 1], timeline.row_poses[i], timeline.mid_smooth_poses[i],
                              timeline.K)
    keep = np.isfinite(v).all(axis=(0, 2))  # grid pixels every frame sees in front of the camera
    maps, bands = bed.band_displacements(q[keep], v[:, keep], width, height)
    out = residual_measures(maps, width, height)
    out["wobble_px"] = bed.wobble_px(bands)
    return out


def measure_video(folder: Path, recipe, timeline) -> dict[str, dict]:
    """{method: measures} of one rendered rolling-shutter clip (:func:`silver_measures`): the
    input, each of :data:`METHODS` (the default also with the readout it found and whether it
    rectified the rows) and vid.stab where FFmpeg has it. Outputs are written beside the clip."""
    from pipeline.silver.generate import load_depth
    from pipeline.stabilizer.driver import stabilize_video

    depth = load_depth(folder)
    video = SyntheticVideo(folder).frames
    width, height = recipe.width, recipe.height
    measured = {"input": silver_measures(depth, timeline, lambda i, q: q, width, height)}
    for method, mode in METHODS.items():
        result = stabilize_video(video, folder / f"{method}.mp4", rolling_shutter=mode)
        measured[method] = silver_measures(depth, timeline, bed.run_backward(result), width, height)
        if method == "default":
            measured[method].update(est_readout_ms=result.readout_ms, rectified=result.rolling_rows)
    if baselines.has_vidstab():
        backward = bed.vidstab_backward(video, folder, len(depth), width, height, fps=recipe.fps)
        measured[VIDSTAB] = silver_measures(depth, timeline, backward, width, height)
    return measured


def run_silver_rolling_shutter(*, conditions: Sequence[str] = ("normal", "fog", "rain", "snow", "night"),
                               readouts_ms: Sequence[float] = (0.0, 30.0), n_frames: int = 72, width: int = 456,
                               height: int = 256, complexity: float = 0.5, seed: int = 0,
                               markdown: bool = True) -> dict:
    """Render one held-out clip per condition at each readout, stabilize it, measure it.

    Returns ``{"rows": [...], "table": str}``; a row per (condition, readout, method), with
    the default's estimated readout and whether it rectified the rows.
    """
    from pipeline.silver.rolling_shutter import render_rolling_video, shutter_timeline
    from pipeline.silver.scene import build_world

    rows: list[dict] = []
    work = Path(tempfile.mkdtemp(prefix="synthstab-silver-rs-"))
    try:
        for condition in conditions:  # each condition's own clip, whichever others are asked for
            recipe = held_out_recipe(condition, n_frames=n_frames, width=width, height=height, complexity=complexity,
                                     seed=seed)
            route = build_world(recipe).route
            for readout in readouts_ms:
                print(f"silver rolling shutter: {recipe.name} ({condition}) / {readout:g} ms", file=sys.stderr)
                folder = work / f"{condition}-{readout:g}"
                render_rolling_video(recipe, folder, readout / 1000.0)
                measured = measure_video(folder, recipe, shutter_timeline(recipe, route, readout / 1000.0))
                for method, m in measured.items():
                    rows.append({"clip": recipe.name, "condition": condition, "readout_ms": readout,
                                 "method": method, **m})
                    print(f"  {method}: wobble {m['wobble_px']:.2f} px, shake {m['shake_px']:.2f} px", file=sys.stderr)
                shutil.rmtree(folder, ignore_errors=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    table = format_table(rows, conditions, readouts_ms)
    return {"rows": rows, "table": table if markdown else table.replace("**", "")}


def format_table(rows: list[dict], conditions: Sequence[str], readouts_ms: Sequence[float]) -> str:
    """One Markdown table per readout: ``wobble px / shake px`` per method and condition."""
    def cell(method, readout, condition):
        r = [x for x in rows if x["method"] == method and x["readout_ms"] == readout and x["condition"] == condition]
        if not r:
            return "n/a"
        text = f"{r[0]['wobble_px']:.2f} / {r[0]['shake_px']:.2f}"
        if method == "default" and r[0].get("est_readout_ms") is not None:
            text += f" ({r[0]['est_readout_ms']:.0f} ms{', rows' if r[0]['rectified'] else ''})"
        return text

    parts = []
    for readout in readouts_ms:
        lines = [f"**Readout {readout:g} ms: wobble px / shake px**\n", "| method | " + " | ".join(conditions) + " |",
                 "|---|" + "---|" * len(conditions)]
        for method in ("input", "learned", "default", VIDSTAB):
            lines.append(f"| {method} | " + " | ".join(cell(method, readout, c) for c in conditions) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts)
