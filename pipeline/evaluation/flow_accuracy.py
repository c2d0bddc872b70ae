"""Optical-flow accuracy: mean end-point error per condition, learned flow against DIS and Farneback.

Two test beds, both with exact dense flow:

- **held-out Silver**: the ``adverse_test`` videos (and any others given), each pair's
  visible static flow from depth and poses
  (:func:`pipeline.silver.generate.render_flow_truth`), under its rendered weather and
  under the hard screen-space conditions (:data:`pipeline.core.conditions.HARD_CONDITIONS`:
  dense uneven fog, drops on the lens, night noise under a block codec; a night video
  gets the block codec alone), each damaging the whole clip;
- **real frames moved by a known warp**: the affine benchmark's pairs
  (:func:`pipeline.evaluation.affine_benchmark.real_pairs`: a real frame and a copy moved by
  a random similarity, degraded together), whose flow is exactly ``A p - p`` wherever
  ``A p`` stays inside the frame. Frames are scored at the size the flow is used at:
  shorter side :data:`SCORE_SIDE`.

EPE of a pair: the mean ``|estimate - truth|`` (pixels) over the pixels where the truth is
defined. A table row per method, a column per condition, the mean over pairs; the last
row is the learned flow's ratio to DIS.
"""

from __future__ import annotations

from collections import defaultdict

import cv2
import numpy as np

from pipeline.core import geometry, motion, tables
from pipeline.core.conditions import HARD_CONDITIONS
from pipeline.core.flow import end_point_error, from_hwc
from pipeline.estimation.dense_flow import FLOW_METHODS, LEARNED_FLOW, check_gray_pair, learned_flow
from pipeline.training.flow_data import augment_clip, gray_clip, hold_out_pairs, make_flow_video

__all__ = ["DEFAULT_METHODS", "SCORE_SIDE", "HELD_OUT_NORMAL_SEEDS", "BED_TITLES", "load_flow_video",
           "held_out_recipes", "silver_pairs", "real_flow_pairs", "flow_beds", "evaluate", "format_table", "summarize",
           "check_flow_checkpoint"]

DEFAULT_METHODS = (LEARNED_FLOW, "dis", "dis-fast", "dis-ultrafast", "farneback")
#: Shorter side (pixels) the real test bed's frames are scored at: Silver's frame height and
#: the paper networks' input size.
SCORE_SIDE = 256


#: Seeds of the held-out normal-weather videos the accuracy table adds to ``adverse_test``
#: (which has no normal weather): outside every data set's seed range.
HELD_OUT_NORMAL_SEEDS = (950_000, 950_001)


def load_flow_video(render_dir, *, variants: int = 2, strides=(1, 2), seed: int = 0):
    """A rendered video as SilverFlow's training data
    (:func:`pipeline.silver.generate.render_flow_truth` then
    :func:`pipeline.training.flow_data.make_flow_video`)."""
    from pipeline.silver.generate import render_flow_truth

    truth = render_flow_truth(render_dir, strides=strides)
    return make_flow_video(truth["frames"], truth["flows"], truth["pairs"], name=truth["name"],
                           condition=truth["condition"], variants=variants, seed=seed, fps=truth["fps"],
                           info=truth["info"])


def held_out_recipes(profile) -> list:
    """The held-out videos of a data profile: its ``adverse_test`` recipes, then the
    :data:`HELD_OUT_NORMAL_SEEDS` in normal weather (same size and complexity)."""
    from pipeline.silver import datasets
    from pipeline.silver.recipe import sample_recipe

    recipes = [datasets.recipe_for(k, profile) for k in datasets.dataset_keys("adverse_test", profile)]
    recipes += [sample_recipe(seed, name=f"normal_test-{i:03d}", condition="normal", n_frames=profile.n_frames,
                              width=profile.width, height=profile.height, complexity=profile.complexity)
                for i, seed in enumerate(HELD_OUT_NORMAL_SEEDS)]
    return recipes


def silver_pairs(render_dirs, *, per_video: int = 8, hard=HARD_CONDITIONS, seed: int = 0):
    """Yield ``(condition, gray0, gray1, flow)`` from rendered videos (module doc).

    ``per_video`` evenly spaced consecutive pairs of each video, under the rendered weather
    (labelled with the video's condition) and under each of ``hard``.
    """
    from pipeline.silver.generate import render_flow_truth

    for k, folder in enumerate(render_dirs):
        truth = render_flow_truth(folder, strides=(1,))
        video = make_flow_video(truth["frames"], truth["flows"], truth["pairs"], name=truth["name"],
                                condition=truth["condition"], variants=0)
        # the variants, named by their condition: the rendered weather first, then the damage
        video.grays = {truth["condition"]: video.grays["rendered"]}
        rng = np.random.default_rng([seed, k])
        for name in hard:
            variant = "block-codec" if name == "night-codec" and truth["condition"] == "night" else name
            video.grays[name] = gray_clip(augment_clip(truth["frames"], variant, rng, fps=truth["fps"]))
        yield from hold_out_pairs(video, per_video=per_video)


def _similarity_flow(matrix: np.ndarray, width: int, height: int) -> np.ndarray:
    """Exact ``(2, H, W)`` flow ``A p - p`` of a 2x3 warp, NaN where ``A p`` leaves the frame."""
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    u = matrix[0, 0] * xs + matrix[0, 1] * ys + matrix[0, 2]
    v = matrix[1, 0] * xs + matrix[1, 1] * ys + matrix[1, 2]
    flow = np.stack([u - xs, v - ys]).astype(np.float32)
    flow[:, ~((u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1))] = np.nan
    return flow


def real_flow_pairs(clip_paths, *, pairs_per_clip: int = 4, conditions=None, seed: int = 0):
    """Yield ``(condition, gray0, gray1, flow)``: the affine benchmark's real pairs, resized to
    a shorter side of :data:`SCORE_SIDE`, with their exact flow (module doc)."""
    from pipeline.evaluation.affine_benchmark import REAL_CONDITIONS, real_pairs

    conditions = tuple(conditions) if conditions else (*REAL_CONDITIONS, *HARD_CONDITIONS)
    for condition, a, b, true in real_pairs(clip_paths, pairs_per_clip=pairs_per_clip, conditions=conditions,
                                            seed=seed):
        h, w = a.shape[:2]
        k = SCORE_SIDE / min(h, w)
        sw, sh = int(round(w * k)), int(round(h * k))
        # the warp in the scored frame: S A S^-1 with S the (pixel-centre exact) resize
        s = np.array([[sw / w, 0, 0.5 * sw / w - 0.5], [0, sh / h, 0.5 * sh / h - 0.5], [0, 0, 1]])
        a_full = geometry.homogeneous(motion.params_to_matrix(true, w, h))
        scaled = (s @ a_full @ np.linalg.inv(s))[:2]
        g0 = cv2.resize(cv2.cvtColor(a, cv2.COLOR_BGR2GRAY), (sw, sh), interpolation=cv2.INTER_AREA)
        g1 = cv2.resize(cv2.cvtColor(b, cv2.COLOR_BGR2GRAY), (sw, sh), interpolation=cv2.INTER_AREA)
        yield condition, g0, g1, _similarity_flow(scaled, sw, sh)


#: The test beds, and how tables title them.
BED_TITLES = {"silver": "held-out Silver", "real": "real frames moved by a known similarity"}


def flow_beds(render_dirs, clip_paths, *, per_video: int = 8, pairs_per_clip: int = 4) -> dict:
    """``{bed: pairs}`` of the :data:`BED_TITLES` beds that have inputs: :func:`silver_pairs`
    of ``render_dirs``, :func:`real_flow_pairs` of ``clip_paths`` (none for 0 pairs a clip)."""
    beds = {}
    if render_dirs:
        beds["silver"] = silver_pairs(render_dirs, per_video=per_video)
    if clip_paths and pairs_per_clip:
        beds["real"] = real_flow_pairs(clip_paths, pairs_per_clip=pairs_per_clip)
    return beds


def _method(name: str, weights):
    if name == LEARNED_FLOW and weights is not None:
        return learned_flow(weights)
    try:
        return FLOW_METHODS[name]
    except KeyError:
        raise ValueError(f"unknown flow method {name!r}; choose one of {', '.join(FLOW_METHODS)}") from None


def evaluate(pairs, methods=DEFAULT_METHODS, *, weights=None, progress=None) -> dict[str, dict[str, list[float]]]:
    """``{method: {condition: [EPE of each pair]}}`` over ``(condition, gray0, gray1, flow)``
    pairs; ``weights``: the learned flow's checkpoint (default: the shipped one)."""
    fns = {m: _method(m, weights) for m in methods}
    errors: dict[str, dict[str, list[float]]] = {m: defaultdict(list) for m in methods}
    for condition, g0, g1, truth in pairs:
        check_gray_pair(g0, g1)
        g0, g1 = np.ascontiguousarray(g0), np.ascontiguousarray(g1)
        for m, fn in fns.items():
            errors[m][condition].append(end_point_error(from_hwc(fn(g0, g1)), truth))
        if progress is not None:
            progress()
    return {m: dict(e) for m, e in errors.items()}


def summarize(errors: dict[str, dict[str, list[float]]]) -> dict:
    """``{method: {condition: mean EPE}}``, plus ``pairs`` per condition (plain JSON)."""
    out = {m: {c: round(float(np.mean(v)), 4) for c, v in e.items()} for m, e in errors.items()}
    first = next(iter(errors.values()), {})
    out["pairs"] = {c: len(v) for c, v in first.items()}
    return out


def format_table(errors: dict[str, dict[str, list[float]]], *, markdown: bool = True, baseline: str = "dis") -> str:
    """Rows: methods; columns: conditions (mean EPE, px); last row: learned / ``baseline``."""
    conditions = list(next(iter(errors.values()), {}))
    means = {m: {c: float(np.mean(e[c])) for c in conditions} for m, e in errors.items()}
    rows = [[m, *(f"{means[m][c]:.3f}" for c in conditions)] for m in errors]
    if LEARNED_FLOW in means and baseline in means:
        rows.append([f"{LEARNED_FLOW} / {baseline}",
                     *(f"{means[LEARNED_FLOW][c] / means[baseline][c]:.2f}×" if means[baseline][c] else "–"
                       for c in conditions)])
    return tables.text_table(["EPE, px ↓", *conditions], rows, markdown=markdown)


def check_flow_checkpoint(path, held_out_dirs, *, per_video: int = 4) -> list:
    """Asset checks of a SilverFlow checkpoint: it loads with finite weights, and on the
    held-out videos given its mean EPE is below DIS's (a warning when not, or when no
    held-out video is rendered). :class:`pipeline.evaluation.checks.Outcome` list."""
    from pipeline.core.errors import SynthstabError
    from pipeline.estimation.flow_net import load_flow_model
    from pipeline.evaluation.checks import ERROR, WARN, Outcome

    try:
        load_flow_model(path)
    except SynthstabError as err:
        return [Outcome("loads", False, str(err), {"path": str(path)}, ERROR),
                Outcome("beats_dis", False, "no usable checkpoint", {}, WARN)]
    loads = Outcome("loads", True, "finite weights, known architecture", {"path": str(path)}, ERROR)
    dirs = list(held_out_dirs)
    if not dirs:
        return [loads, Outcome("beats_dis", False, "no held-out video rendered to score on", {}, WARN)]
    errors = evaluate(silver_pairs(dirs, per_video=per_video), (LEARNED_FLOW, "dis"), weights=path)
    means = summarize(errors)
    learned = float(np.mean([v for e in errors[LEARNED_FLOW].values() for v in e]))
    dis = float(np.mean([v for e in errors["dis"].values() for v in e]))
    meta = {"epe_px": means[LEARNED_FLOW], "dis_epe_px": means["dis"], "videos": len(dirs)}
    return [loads, Outcome("beats_dis", learned < dis,
                           f"held-out EPE {learned:.3f} px against DIS's {dis:.3f}", meta, WARN)]
