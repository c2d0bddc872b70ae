"""Affine-estimation accuracy (the paper's Table 5, on our data): mean corner error in pixels.

Two test beds, both with an exactly known motion per pair:

- **synthetic**: the held-out ``adverse_test`` videos (fog / rain / snow / night) rendered by
  Silver, ground truth from the hypothetical objects (``gt_motion.npz``);
- **real + known warp**: frames of the real clips, each paired with a copy moved by a random
  similarity (typical hand-held shake), the pair degraded by the shared screen-space
  overlays (:mod:`pipeline.core.degrade`: normal, fog, rain, snow, night, and sensor noise
  alone), so the true motion is the warp itself.

Error of a pair: the mean L2 distance, in pixels of the frame, between the four image
corners moved by the estimated and by the true similarity (a failed estimate is scored as
the identity, and counted). Run with ``synthstab affine-benchmark``.
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np

from pipeline.core import degrade, motion, tables
from pipeline.core.conditions import CONDITIONS, EXTRA_CONDITIONS, canonical_condition
from pipeline.core.layout import SyntheticVideo
from pipeline.estimation.factory import make_estimator
from pipeline.estimation.refine import corner_distance_px


def random_similarity(rng: np.random.Generator) -> np.ndarray:
    """A hand-held-like pair motion (motion-convention units)."""
    return np.array([rng.normal(0, 0.02), rng.normal(0, 0.02), rng.normal(0, np.deg2rad(1.0)),
                     np.exp(rng.normal(0, 0.01))])


#: Conditions of the real test bed: the vocabulary's five, then sensor noise alone.
REAL_CONDITIONS = (*CONDITIONS, "noise")
#: Every condition a pair can be degraded with, in the order that seeds its degradation
#: (REAL_CONDITIONS first: their pairs are the same whichever others are asked for).
_SEED_ORDER = (*CONDITIONS, *EXTRA_CONDITIONS)


def real_pairs(clip_paths, *, pairs_per_clip: int = 6, conditions=REAL_CONDITIONS, seed: int = 0):
    """Yield ``(condition, frame_a, frame_b, true_params)`` from real clips + known warps.

    Every 20th frame of a clip (up to ``pairs_per_clip``) is paired with a copy moved by a
    :func:`random_similarity`; the pair is degraded as a two-frame clip
    (:func:`pipeline.core.degrade.degrade` at the clip's frame rate), so the weather moves
    between the two frames by its own motion while the scene moves by the known warp.
    ``conditions`` are names of the vocabulary (aliases such as ``none`` or ``lowlight`` are
    read); each pair's degradation is seeded by the pair and the condition, not by the list.
    """
    from pipeline.core.video_io import iter_frames, probe_video

    conditions = [canonical_condition(c) for c in conditions]
    rng = np.random.default_rng(seed)
    for path in clip_paths:
        fps = probe_video(path).fps or 30.0
        frames = [f for i, f in enumerate(iter_frames(path)) if i % 20 == 0][:pairs_per_clip]
        for frame in frames:
            h, w = frame.shape[:2]
            true = random_similarity(rng)
            moved = cv2.warpAffine(frame, motion.params_to_matrix(true, w, h), (w, h), flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_REFLECT)
            pair = np.stack([frame, moved])
            pair_seed = int(rng.integers(1 << 31))
            for cond in conditions:
                crng = np.random.default_rng([pair_seed, _SEED_ORDER.index(cond)])
                a, b = degrade.degrade(pair, cond, crng, fps=fps)
                yield cond, a, b, true


def synthetic_pairs(video_dirs, *, max_pairs_per_video: int | None = None):
    """Yield ``(condition, frame_a, frame_b, true_params)`` from rendered Silver videos."""
    from pipeline.silver.generate import first_frames
    from pipeline.silver.recipe import SceneRecipe

    for vdir in video_dirs:
        files = SyntheticVideo(Path(vdir))
        recipe = SceneRecipe.from_json(files.recipe.read_text())
        with np.load(files.gt_motion) as gt:
            params = gt["params"]
        frames = first_frames(files.frames, recipe.n_frames)
        idx = np.flatnonzero(np.all(np.isfinite(params), axis=1))
        if max_pairs_per_video:
            idx = idx[np.linspace(0, len(idx) - 1, min(max_pairs_per_video, len(idx))).astype(int)]
        for i in idx:
            yield recipe.condition, frames[i], frames[i + 1], params[i]


def evaluate(pairs, methods, *, weights=None) -> dict[str, dict[str, list[float]]]:
    """``errors[method][condition]`` = list of corner errors (px)."""
    estimators = {}
    for m in methods:
        estimators[m] = make_estimator(m, weights=weights)
    errors: dict[str, dict[str, list[float]]] = {m: defaultdict(list) for m in methods}
    failures: dict[str, int] = defaultdict(int)
    for cond, a, b, true in pairs:
        h, w = a.shape[:2]
        for m, est in estimators.items():
            getattr(est, "new_clip", lambda: None)()  # each pair is a clip of its own (its codec check too)
            res = est.estimate(est.prepare(a), est.prepare(b))
            failures[m] += 0 if res.ok else 1
            errors[m][cond].append(corner_distance_px(res.params, np.asarray(true, dtype=np.float64), w, h))
    return errors


def format_table(errors: dict[str, dict[str, list[float]]], *, markdown: bool = True) -> str:
    conditions = sorted({c for per in errors.values() for c in per})
    head = ["method", *conditions, "mean"]
    rows = []
    for m, per in errors.items():
        means = [float(np.mean(per[c])) if per.get(c) else float("nan") for c in conditions]
        allv = [v for c in conditions for v in per.get(c, [])]
        rows.append([m, *[tables.format_cell(v, 2) for v in means],
                     tables.format_cell(float(np.mean(allv)) if allv else None, 2)])
    return tables.text_table(head, rows, markdown=markdown)


def summarize(errors: dict[str, dict[str, list[float]]]) -> dict:
    """Machine-readable form of :func:`evaluate`'s errors (what :func:`format_table` prints).

    Returns
    -------
    dict
        ``{"conditions": [...], "methods": {method: {"per_condition": {cond: mean px},
        "pairs": {cond: count}, "mean": mean px over all pairs}}}``; a condition without
        pairs has mean ``None``.
    """
    conditions = sorted({c for per in errors.values() for c in per})
    methods = {}
    for m, per in errors.items():
        allv = [v for c in conditions for v in per.get(c, [])]
        methods[m] = {"per_condition": {c: float(np.mean(per[c])) if per.get(c) else None for c in conditions},
                      "pairs": {c: len(per.get(c, [])) for c in conditions},
                      "mean": float(np.mean(allv)) if allv else None}
    return {"conditions": conditions, "methods": methods}


def _test_beds(synthetic_dirs, real_clips, methods, weights, pairs_per_clip, max_pairs_per_video):
    """Yield ``(name, heading, n_sources, errors)`` per test bed present, synthetic first."""
    if synthetic_dirs:
        errs = evaluate(synthetic_pairs(synthetic_dirs, max_pairs_per_video=max_pairs_per_video), methods,
                        weights=weights)
        yield ("synthetic", f"Synthetic held-out adverse test set ({len(synthetic_dirs)} videos)",
               len(synthetic_dirs), errs)
    if real_clips:
        errs = evaluate(real_pairs(real_clips, pairs_per_clip=pairs_per_clip), methods, weights=weights)
        yield "real", f"Real frames + known similarity ({len(real_clips)} clips)", len(real_clips), errs


def run(*, synthetic_dirs=(), real_clips=(), methods, weights=None, markdown=True, pairs_per_clip=6,
        max_pairs_per_video=40, json_path=None) -> dict:
    """Print the tables (``synthstab affine-benchmark``) and return them machine-readable.

    Returns
    -------
    dict
        ``{bed: {"title", "sources", **summarize(errors)}}`` for ``bed`` in
        ``"synthetic"``, ``"real"`` (those evaluated); also written to ``json_path``
        (atomically) when given.
    """
    results = {}
    for name, title, n_sources, errs in _test_beds(synthetic_dirs, real_clips, methods, weights, pairs_per_clip,
                                                   max_pairs_per_video):
        print(f"## {title}: mean corner error, px\n")
        # The blank line after the synthetic table only separates it from the real one.
        print(format_table(errs, markdown=markdown) + ("\n" if name == "synthetic" else ""))
        results[name] = {"title": title, "sources": n_sources, **summarize(errs)}
    sys.stdout.flush()
    if json_path is not None:
        write_json(json_path, results)
    return results


def accuracy(*, synthetic_dirs=(), real_clips=(), methods, weights=None, pairs_per_clip=6,
             max_pairs_per_video=40) -> dict:
    """The same results as :func:`run` without printing (for assets)."""
    return {name: {"title": title, "sources": n_sources, **summarize(errs)}
            for name, title, n_sources, errs in _test_beds(synthetic_dirs, real_clips, methods, weights,
                                                           pairs_per_clip, max_pairs_per_video)}


def write_json(path, results: dict):
    """Write :func:`run` / :func:`accuracy` results as JSON, atomically; returns the path."""
    from pipeline.core.atomic import atomic_write_json

    return atomic_write_json(path, results)
