"""The paper's five claims, each reproduced or refuted with our numbers (the report's last verdict).

:func:`paper_claims` reads the tables of :func:`pipeline.reporting.reports.report_tables`
(ours: Table 2 by condition, Table 4 ablations, Table 5 affine accuracy, on the real clips
and on the held-out synthetic set) and the paper's published values
(:mod:`pipeline.reporting.paper_values`), and states for each claim:

1. *learned affine beats feature methods under adverse conditions* (paper Table 5 and the
   SIFT column of Table 4);
2. *best average stabilization across conditions* (paper Table 2, "Average");
3. *more synthetic data does not help* (paper Table 4, "More Data"; Section "Ablation Study");
4. *removing optical flow hurts* (paper Table 4, "No Optical Flow");
5. *a single 4-output network is worse* (paper Table 4, "Single Network").

Verdict rules (the same for every claim): each *measurement* (one table on one test bed)
either agrees with the paper or not, by the claim's rule below with fixed tolerances
(:data:`SCORE_TOL` on the stabilization scores, :data:`ERROR_TOL` relative on pixel errors;
a difference within them is a tie). A claim is **reproduced** when every measurement we
have agrees, **refuted** when at least one disagrees (it is named), and **not measured**
when we have none: then the verdict names the command that produces the missing data.
Measurements that could not be made are listed with their commands either way.

Applied to the paper's own published numbers, every rule gives "reproduced"
(tests/reporting/test_claims.py), so a refutation is a difference in the data, not in the
reading.

Pure and plain data: tables in (with ``None`` or NaN for a missing value, as read back from
the report's strict JSON), dicts out. No import of the reports module (it imports this one);
the metrics' best-value rules are :data:`pipeline.reporting.score_tables.BEST_RULE`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence

import numpy as np

from pipeline.core import catalogue
from pipeline.core.conditions import NORMAL
from pipeline.reporting import paper_values
from pipeline.reporting.score_tables import BEST_RULE, condition_name

#: Stabilization scores (Tables 2 and 4, in [0, 1]) closer than this are a tie.
SCORE_TOL = 0.01
#: Pixel errors (Table 5) within this fraction of each other are a tie.
ERROR_TOL = 0.05
REPRODUCED, REFUTED, NOT_MEASURED = "reproduced", "refuted", "not measured"
#: The paper's Table 2 metrics and which value is best: higher, or closer to 1 (distortion).
BEST = {metric: BEST_RULE[metric] for metric in paper_values.TABLE2_METRICS}

COMPLETE = "learned-paper"          # the paper's complete model: f_tr + f_rs, envelope smoothing
MORE_DATA, NO_FLOW, SINGLE = "learned-vsac65", "learned-noflow", "learned-single"
#: The learned estimator of ours (FlowFitNet), shown beside the paper's networks, never judged.
OURS = catalogue.DEFAULT_ESTIMATOR
#: Feature-based estimators: the paper's Table 5 baselines (ORB / SIFT x RANSAC / MAGSAC /
#: LMEDS) and KLT (Shi-Tomasi corners tracked by Lucas-Kanade: also key points).
FEATURES = tuple(e.name for e in catalogue.ESTIMATORS.values() if e.family in ("feature", "klt"))

#: Stabilization methods whose motion is a feature method and whose smoothing is the paper's
#: (the paper's Table 4 "SIFT" column: SIFT motion, the paper's smoothing): ``sift-affine``,
#: ``klt`` and bare feature-estimator names.
FEATURE_METHODS = tuple(dict.fromkeys(
    [m.name for m in catalogue.METHODS.values() if m.motion in FEATURES and m.smoothing == catalogue.DEFAULT_SMOOTHER]
    + list(FEATURES)))

#: Commands that produce missing measurements (Makefile targets and scripts of this repo).
COMMANDS = {
    "table5": "make report AFFINE=1, after make synthetic for the held-out bed",
    "table5_features": "make report AFFINE=1 with affine_accuracy's default methods, every estimator",
    "real": "./scripts/materialize_real.sh, then make report",
    "real_adverse": "./scripts/materialize_real.sh on a clip folder whose manifest.csv has fog, night, rain or "
                    "snow clips, then make report",
    "synthetic": "make evaluate, after make synthetic",
    "paper_scale": "SYNTHSTAB_PROFILE=paper make synthetic train evaluate",
}


# --- small helpers -------------------------------------------------------------------------


def _num(value) -> float | None:
    """A finite float, or None (None, NaN, inf, booleans, text); NumPy scalars are numbers."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def is_normal(condition: str) -> bool:
    """Whether a table column is good weather: the vocabulary's ``normal``, or a name stored
    before it (``none``, ``clean``; :func:`pipeline.reporting.score_tables.condition_name`).
    Every other condition column is adverse here, sensor noise and the paper's own Table 5
    columns included."""
    return condition_name(condition) == NORMAL


def _mean(values) -> float | None:
    vals = [v for v in (_num(x) for x in values) if v is not None]
    return sum(vals) / len(vals) if vals else None


def names_of(estimator: str) -> list[str]:
    """The row names an estimator's runs can have in the score tables: the catalogue method that
    runs it with the paper's smoothing (``paper`` for ``learned-paper``), then the bare name."""
    methods = [m.name for m in catalogue.METHODS.values()
               if m.motion == estimator and m.smoothing == catalogue.DEFAULT_SMOOTHER and not m.external]
    return list(dict.fromkeys([*methods, estimator]))


def _find(rows: Mapping[str, Mapping], estimator: str) -> str | None:
    return next((n for n in names_of(estimator) if n in rows), None)


def _train_command(estimators: str | Sequence[str], then: str) -> str:
    """``make train`` of the checkpoints of ``estimators``, then ``then``."""
    estimators = [estimators] if isinstance(estimators, str) else list(estimators)
    models = ",".join(c for e in estimators for c in catalogue.ESTIMATORS[e].checkpoints)
    return f"make train MODELS={models}, then {then}"


def _px(v: float | None) -> str:
    return "–" if v is None else f"{v:.2f} px"


def _sc(v: float | None) -> str:
    return "–" if v is None else f"{v:.3f}"


def _bed_label(tables: Mapping) -> str:
    return (tables.get("collection") or {}).get("label") or "clips"


def _measurement(table: str, bed: str, text: str, agrees: bool, values: Mapping) -> dict:
    return {"table": table, "bed": bed, "text": text, "agrees": bool(agrees), "values": dict(values)}


def _missing(what: str, command: str) -> dict:
    return {"what": what, "command": command}


# --- the test beds -------------------------------------------------------------------------


def _stabilization_beds(tables: Mapping) -> list[tuple[str, dict | None, list | None, str, str, str]]:
    """``(bed name, Table 2 blocks, Table 4 rows, fill command, the step after training, the
    command that adds adverse clips)``: the real clips, then the held-out synthetic set."""
    return [(_bed_label(tables), tables.get("table2"), tables.get("table4"), COMMANDS["real"],
             "./scripts/materialize_real.sh and make report", COMMANDS["real_adverse"]),
            ("held-out synthetic set", tables.get("synthetic_table2"), tables.get("synthetic_table4"),
             COMMANDS["synthetic"], "make evaluate", COMMANDS["synthetic"])]


def _affine_rows(tables: Mapping, missing: list[dict]) -> list[tuple[Mapping, str, dict]]:
    """``(bed, title, rows by method)`` of each Table 5 test bed; without any, the command that
    makes them is added to ``missing``."""
    beds = list(tables.get("table5") or [])
    if not beds:
        missing.append(_missing("Table 5 (affine accuracy)", COMMANDS["table5"]))
    return [(bed, bed.get("title", bed.get("bed", "")), {r["method"]: r for r in bed.get("rows", [])})
            for bed in beds]


def _affine_conditions(bed: Mapping) -> list[str]:
    return [c for c in bed.get("columns", [])[1:] if c != "mean"]


# --- claim 1: learned affine beats feature methods under adverse conditions ----------------


def _claim_features(tables: Mapping) -> tuple[list[dict], list[dict]]:
    measurements, missing = [], []
    for bed, title, rows in _affine_rows(tables, missing):
        if COMPLETE not in rows:
            missing.append(_missing(f"Table 5, {title}: {COMPLETE}",
                                    _train_command(COMPLETE, "make report AFFINE=1")))
            continue
        adverse = [c for c in _affine_conditions(bed)
                   if not is_normal(c) and _num(rows[COMPLETE].get(c)) is not None]
        if not adverse:
            missing.append(_missing(f"Table 5, {title}: adverse pairs", COMMANDS["table5"]))
            continue
        learned = _mean(rows[COMPLETE][c] for c in adverse)
        features = {m: _mean(rows[m][c] for c in adverse) for m in FEATURES
                    if m in rows and all(_num(rows[m].get(c)) is not None for c in adverse)}
        if not features:
            missing.append(_missing(f"Table 5, {title}: feature baselines", COMMANDS["table5_features"]))
            continue
        best = min(features, key=features.get)
        agrees = learned <= features[best] * (1 - ERROR_TOL)
        text = (f"{title}, {', '.join(adverse)}: f_tr + f_rs {_px(learned)} vs the best feature method "
                f"{best} {_px(features[best])}")
        ours = _mean(rows[OURS].get(c) for c in adverse) if OURS in rows else None
        if ours is not None:
            text += f" (our FlowFitNet `{OURS}`: {_px(ours)}, not judged)"
        measurements.append(_measurement("Table 5", title, text, agrees,
                                         {"conditions": adverse, COMPLETE: learned, "best_feature": best,
                                          "best_feature_px": features[best], OURS: ours}))
    for bed, blocks, _, command, then, add_adverse in _stabilization_beds(tables):
        rows = {r["method"]: r for r in (blocks or {}).get("stability") or []}
        if not rows:
            missing.append(_missing(f"Table 2 ({bed})", command))
            continue
        complete = _find(rows, COMPLETE)
        if complete is None:
            missing.append(_missing(f"Table 2 ({bed}): the complete model", _train_command(COMPLETE, then)))
            continue
        adverse = [c for c, v in rows[complete].items()
                   if c not in ("method", "average") and not is_normal(c) and _num(v) is not None]
        if not adverse:
            missing.append(_missing(f"Table 2 ({bed}): adverse clips", add_adverse))
            continue
        learned = _mean(rows[complete][c] for c in adverse)
        features = {m: _mean(rows[m][c] for c in adverse) for m in FEATURE_METHODS
                    if m in rows and all(_num(rows[m].get(c)) is not None for c in adverse)}
        if not features:
            missing.append(_missing(f"Table 2 ({bed}): sift-affine or klt", command))
            continue
        best = max(features, key=features.get)
        agrees = learned > features[best] + SCORE_TOL
        text = (f"Table 2, {bed}, stability over {', '.join(adverse)}: complete model {_sc(learned)} vs the best "
                f"feature method {best} {_sc(features[best])}")
        measurements.append(_measurement("Table 2", bed, text, agrees,
                                         {"conditions": adverse, "complete": learned, "best_feature": best,
                                          "best_feature_stability": features[best]}))
    return measurements, missing


def _paper_features() -> str:
    t5 = {r["estimator"] or r["method"]: r for r in paper_values.table5()}
    ours = t5[COMPLETE]
    feats = {k: r for k, r in t5.items() if k in FEATURES}
    best = min(feats, key=lambda k: feats[k]["average"])
    parts = [f"Table 5 average: f_tr + f_rs {ours['average']:.2f} px vs the best feature method "
             f"{feats[best]['method']} {feats[best]['average']:.2f} px"]
    for col, name in (("LL", "low light"), ("LT", "low texture")):
        b = min(feats, key=lambda k: feats[k][col])
        parts.append(f"{name} {ours[col]:.2f} vs {feats[b][col]:.2f} ({feats[b]['method']})")
    t4 = {r["variant"]: r for r in paper_values.table4()}
    parts.append(f"Table 4 stability: complete model {t4['Complete Model']['stability']:.3f} vs SIFT "
                 f"{t4['SIFT']['stability']:.3f}")
    return "; ".join(parts)


# --- claim 2: best average stabilization across conditions ----------------------------------

#: Rows judged in claims 3-5, not competitors of the complete model in claim 2.
_NETWORK_ABLATIONS = {n for e in (MORE_DATA, NO_FLOW, SINGLE) for n in names_of(e)}


def _is_better(value: float, than: float, rule: str) -> bool:
    """Whether ``value`` is better than ``than`` beyond :data:`SCORE_TOL`."""
    if rule == "one":
        return abs(value - 1.0) < abs(than - 1.0) - SCORE_TOL
    return value > than + SCORE_TOL


def _claim_best(tables: Mapping) -> tuple[list[dict], list[dict]]:
    measurements, missing = [], []
    for bed, blocks, _, command, then, add_adverse in _stabilization_beds(tables):
        table = "Table 2"
        if not blocks:
            missing.append(_missing(f"{table} ({bed})", command))
            continue
        by_metric = {m: {r["method"]: r for r in blocks.get(m) or []} for m in BEST}
        stability = by_metric["stability"]
        complete = _find(stability, COMPLETE)
        if complete is None:
            missing.append(_missing(f"{table} ({bed}): the complete model",
                                    _train_command(COMPLETE, then)))
            continue
        conditions = [c for c, v in stability[complete].items()
                      if c not in ("method", "average") and _num(v) is not None]
        adverse = [c for c in conditions if not is_normal(c)]
        if not adverse:
            missing.append(_missing(f"{table} ({bed}): adverse clips",
                                    add_adverse))
            continue
        competitors = [m for m in stability if m != complete and m not in _NETWORK_ABLATIONS]
        if not competitors:
            missing.append(_missing(f"{table} ({bed}): other methods", command))
            continue
        parts, oks, values = [], [], {}
        for metric, rule in BEST.items():
            rows = by_metric[metric]
            mine = _num((rows.get(complete) or {}).get("average"))
            others = {m: v for m in competitors if (v := _num((rows.get(m) or {}).get("average"))) is not None}
            if mine is None or not others:
                continue
            best = min(others, key=(lambda m: abs(others[m] - 1.0)) if rule == "one" else (lambda m: -others[m]))
            ok = not _is_better(others[best], mine, rule)
            oks.append(ok)
            values[metric] = {"complete": mine, "best_other": best, "best_other_value": others[best], "best": ok}
            parts.append(f"{metric} {_sc(mine)} vs {best} {_sc(others[best])}")
        if not oks:
            missing.append(_missing(f"{table} ({bed}): averages", command))
            continue
        text = (f"{table}, {bed} ({len(conditions)} conditions, {', '.join(adverse)} adverse): complete model "
                f"best on {sum(oks)} of {len(oks)} metrics; " + ", ".join(parts))
        measurements.append(_measurement(table, bed, text, all(oks), {"complete": complete, **values}))
    return measurements, missing


def _paper_best() -> str:
    t2 = paper_values.table2()
    ours_name = "Ours (the paper's complete model)"
    parts = []
    for metric, rule in BEST.items():
        rows = {r["method"]: r["average"] for r in t2[metric]}
        mine = rows.pop(ours_name)
        best = min(rows, key=(lambda m: abs(rows[m] - 1.0)) if rule == "one" else (lambda m: -rows[m]))
        parts.append(f"{metric} {mine:.3f} vs {best.split(' (')[0]} {rows[best]:.3f}")
    return "Table 2 averages (VSAC105Real): complete model best on all four; " + ", ".join(parts)


# --- claims 3-5: the ablations of the paper's networks -------------------------------------


def _ablation(tables: Mapping, variant: str, expect: str) -> tuple[list[dict], list[dict]]:
    """``variant`` against the complete model on every bed. ``expect``: ``"not better"`` (more
    data does not help) or ``"worse"`` (removing flow, a single network)."""
    measurements, missing = [], []
    label = catalogue.label(variant)
    for bed, _, rows, command, then, _ in _stabilization_beds(tables):
        table = "Table 4"
        if not rows:
            missing.append(_missing(f"{table} ({bed})", command))
            continue
        by = {r["method"]: r for r in rows}
        complete, other = _find(by, COMPLETE), _find(by, variant)
        lacking = [e for e, n in ((COMPLETE, complete), (variant, other)) if n is None]
        if lacking:
            missing.append(_missing(f"{table} ({bed}): {', '.join(lacking)}",
                                    _train_command(lacking, then)))
            continue
        c, v = _num(by[complete].get("stability")), _num(by[other].get("stability"))
        if c is None or v is None:
            missing.append(_missing(f"{table} ({bed}): stability", command))
            continue
        agrees = v <= c + SCORE_TOL if expect == "not better" else v < c - SCORE_TOL
        text = f"{table}, {bed}: stability {label} {_sc(v)} vs complete model {_sc(c)}"
        measurements.append(_measurement(table, bed, text, agrees, {"variant": v, "complete": c,
                                                                     "metric": "stability"}))
    for _, title, by in _affine_rows(tables, missing):
        lacking = [e for e in (COMPLETE, variant) if _num((by.get(e) or {}).get("mean")) is None]
        if lacking:
            missing.append(_missing(f"Table 5, {title}: {', '.join(lacking)}",
                                    _train_command(lacking, "make report AFFINE=1")))
            continue
        c, v = _num(by[COMPLETE]["mean"]), _num(by[variant]["mean"])
        agrees = v >= c * (1 - ERROR_TOL) if expect == "not better" else v > c * (1 + ERROR_TOL)
        text = f"Table 5, {title}: mean error {label} {_px(v)} vs f_tr + f_rs {_px(c)}"
        measurements.append(_measurement("Table 5", title, text, agrees, {"variant": v, "complete": c,
                                                                           "metric": "mean corner error px"}))
    return measurements, missing


def _paper_ablation(column: str) -> str:
    t4 = {r["variant"]: r for r in paper_values.table4()}
    v, c = t4[column], t4["Complete Model"]
    return (f"Table 4 (VSAC105Real averages), {column} vs Complete Model: "
            + ", ".join(f"{m} {v[m]:.3f} vs {c[m]:.3f}" for m in paper_values.TABLE2_METRICS))


# --- scale and deviations -------------------------------------------------------------------

#: The networks' training schedules in words, by schedule name
#: (:data:`pipeline.training.config.SCHEDULES`; tests/reporting/test_claims.py checks the numbers against it).
TRAINING = {
    "paper": "the paper's schedule: Adam 1e-4, batch 40, f_tr 65 epochs with 1e-5 after epoch 10, f_rs 2 epochs",
    "default": "CPU-sized: 20 epochs per head, Adam 1e-3 dropping to 1e-4 at epoch 15, batch 40, "
               "at most 1000 pairs (the paper: f_tr 65 epochs at 1e-4 then 1e-5, f_rs 2)",
    "tiny": "a smoke-test schedule: 2 epochs on at most 16 pairs",
    "paper-cpu": "the paper's data on a 2-core CPU (about 2 h for all eight checkpoints): f_tr and the single "
                 "network 3 epochs instead of 65, f_rs its 2, Adam 1e-3 dropping to 1e-4 for the last epoch "
                 "(the paper: 1e-4, then 1e-5 after epoch 10), batch 40, the more-data ablation capped at "
                 "VSNC35's number of pairs",
}
PAPER_FRAMES = 35 * 400  # VSNC35Synth: 35 videos of ~400 frames (paper, Section "Synthetic Data")


def scale_of(profile: str | None, known_from: str = "", schedule: str | None = None) -> dict:
    """What scale our numbers come from: the Silver ``profile`` (``default``, ``paper``,
    ``tiny``; ``None`` when not known from the inputs), its data against the paper's, and the
    networks' training ``schedule`` (as recorded from the paper's networks' checkpoints;
    ``None``: the profile's own).

    Returns ``{"profile", "known_from", "data", "training", "text"}``.
    """
    from pipeline.silver.datasets import PROFILES  # plain data

    p = PROFILES.get(profile) if profile else None
    if p is None:
        text = ("Silver profile not known from the inputs (the metric files do not record it); the shipped "
                "weights (assets/models) are default-profile ones")
        return {"profile": profile, "known_from": known_from, "data": "", "training": "", "text": text}
    n = p.n_videos
    frames = n["vsnc35"] * p.n_frames
    data = (f"VSNC35Synth-like {n['vsnc35']} videos x ~{p.n_frames} frames (~{frames} frames, "
            f"{100 * frames / PAPER_FRAMES:.0f} % of the paper's 35 x ~400), VSAC65Synth-like {n['vsac65']} videos, "
            f"held-out test {n['adverse_test']} videos")
    training = TRAINING.get(schedule or p.name, "")
    if schedule and schedule != p.name:
        training = f"`{schedule}`: {training}" if training else f"`{schedule}`"
    text = (f"Silver profile `{p.name}`" + (f" ({known_from})" if known_from else "") + f": {data}; training "
            f"{training}. The learned estimators load the weights trained under models/{p.name}/ when finished, "
            "else the shipped default-profile ones (assets/models; the evaluation assets' metadata says which)")
    if p.name != "paper":
        text += f". Not the paper's scale; that is `{COMMANDS['paper_scale']}`"
    return {"profile": p.name, "known_from": known_from, "data": data, "training": training, "text": text}


def deviations(tables: Mapping) -> list[str]:
    """How our measurements differ from the paper's, whatever the scale."""
    return [
        "Optical flow: OpenCV DIS on derained frames, not FlowNet2.",
        f"Table 2 / 4 test bed: {_bed_label(tables)} and the held-out synthetic set, not VSAC105Real (105 real "
        "videos, 21 per condition); our competitors are KLT, SIFT, L1 (Grundmann-style), vid.stab and our "
        "FlowFitNet, not the paper's FuSta, StabNet, DIFRINT and Yu et al.",
        "Table 5 test bed: mean corner error against an exactly known similarity on held-out synthetic pairs and on "
        "real frames moved by a known warp, not the l2 error of annotated points on CA-Unsupervised.",
        "Stability is our per-pair definition (docs/metrics.md), not the field's chained one.",
        f"Tolerances: stabilization scores within {SCORE_TOL} and pixel errors within {100 * ERROR_TOL:.0f} % "
        "are ties.",
    ]


# --- the claims -----------------------------------------------------------------------------

CLAIMS = (
    {"id": "features", "claim": "The learned affine estimator (f_tr + f_rs) beats feature methods under adverse "
                                "conditions",
     "paper_source": "paper Table 5; Table 4 column \"SIFT\"; Section \"Ablation Study\"",
     "rule": "On each Table 5 test bed, the mean over the adverse conditions (every condition but normal) of "
             f"{COMPLETE}'s error is below the best feature method's ({', '.join(FEATURES)}) by more than "
             f"{100 * ERROR_TOL:.0f} %; on each Table 2 bed, the complete model's stability averaged over the "
             f"adverse conditions is above that of every feature method with the paper's smoothing "
             f"({', '.join(n for n in FEATURE_METHODS if n in catalogue.METHODS)}) by more than {SCORE_TOL}."},
    {"id": "best_average", "claim": "The complete model has the best average stabilization across conditions",
     "paper_source": "paper Table 2, column \"Average\"; Section \"Results\"",
     "rule": "On each test bed with adverse clips, the complete model's Table 2 average is the best (within "
             f"{SCORE_TOL}) on stability, distortion (closest to 1), cropping and success rate, against every "
             "other method we ran except the ablations of the paper's networks."},
    {"id": "more_data", "claim": "More synthetic data (VSAC65Synth) does not help",
     "paper_source": "paper Table 4, column \"More Data\"; Section \"Ablation Study\"",
     "rule": f"On every test bed, {MORE_DATA} is not better than the complete model: Table 4 stability at most "
             f"{SCORE_TOL} higher, Table 5 mean error at most {100 * ERROR_TOL:.0f} % lower."},
    {"id": "no_flow", "claim": "Removing the optical flow from the networks' input hurts",
     "paper_source": "paper Table 4, column \"No Optical Flow\"; Section \"Ablation Study\"",
     "rule": f"On every test bed, {NO_FLOW} is worse than the complete model: Table 4 stability more than "
             f"{SCORE_TOL} lower, Table 5 mean error more than {100 * ERROR_TOL:.0f} % higher."},
    {"id": "single", "claim": "A single network with four outputs is worse than f_tr + f_rs",
     "paper_source": "paper Table 4, column \"Single Network\"; Section \"Ablation Study\"",
     "rule": f"On every test bed, {SINGLE} is worse than the complete model: Table 4 stability more than "
             f"{SCORE_TOL} lower, Table 5 mean error more than {100 * ERROR_TOL:.0f} % higher."},
)


def verdict(measurements: Sequence[Mapping], missing: Sequence[Mapping]) -> tuple[str, str]:
    """``(status, verdict text)`` of one claim from its measurements (the module's rule)."""
    if not measurements:
        command = missing[0]["command"] if missing else COMMANDS["table5"]
        return NOT_MEASURED, f"{NOT_MEASURED} (run {command})"
    if all(m["agrees"] for m in measurements):
        return REPRODUCED, REPRODUCED
    against = [f"{m['table']}, {m['bed']}" for m in measurements if not m["agrees"]]
    return REFUTED, f"{REFUTED} ({'; '.join(against)})"


def paper_claims(tables: Mapping, *, profile: str | None = None, profile_known_from: str = "",
                 schedule: str | None = None) -> dict:
    """The five claims of the paper, each with the paper's numbers, ours and a verdict.

    Parameters
    ----------
    tables : :func:`pipeline.reporting.reports.report_tables` (or its strict-JSON read-back):
        ``table2``, ``table4``, ``table5``, ``synthetic_table2``, ``synthetic_table4``,
        ``conditions``, ``synthetic_conditions``, ``collection``; any may be missing.
    profile : the Silver profile the numbers came from (``None``: not known).
    profile_known_from : how the profile was known (shown in the scale).
    schedule : the training schedule of the paper's networks (``None``: the profile's own).

    Returns
    -------
    dict with ``claims`` (one dict per claim: ``id, claim, paper_source, paper, ours, verdict``
    (text), ``status`` (``reproduced`` / ``refuted`` / ``not measured``), ``rule``,
    ``measurements`` (``table, bed, text, agrees, values``), ``missing`` (``what, command``),
    ``scale`` (text)), ``scale`` (:func:`scale_of`), ``deviations`` and ``tolerances``.
    """
    scale = scale_of(profile, profile_known_from, schedule)
    found = {
        "features": (_paper_features(), _claim_features(tables)),
        "best_average": (_paper_best(), _claim_best(tables)),
        "more_data": (_paper_ablation("More Data"), _ablation(tables, MORE_DATA, "not better")),
        "no_flow": (_paper_ablation("No Optical Flow"), _ablation(tables, NO_FLOW, "worse")),
        "single": (_paper_ablation("Single Network"), _ablation(tables, SINGLE, "worse")),
    }
    out = []
    for spec in CLAIMS:
        paper, (measurements, missing) = found[spec["id"]]
        status, text = verdict(measurements, missing)
        ours = "; ".join(m["text"] for m in measurements) or "–"
        out.append({**spec, "paper": paper, "ours": ours, "status": status, "verdict": text,
                    "measurements": measurements, "missing": missing, "scale": scale["text"]})
    return {"claims": out, "scale": scale, "deviations": deviations(tables),
            "tolerances": {"score": SCORE_TOL, "error_relative": ERROR_TOL}}


#: Columns of the claims table in the report.
CLAIM_COLUMNS = ["claim", "paper", "ours", "verdict"]


def claims_rows(result: Mapping) -> list[dict]:
    """The report's table: one row per claim (``claim`` names the paper's table / section)."""
    return [{"claim": f"{c['claim']} ({c['paper_source']})", "paper": c["paper"], "ours": c["ours"],
             "verdict": c["verdict"], "status": c["status"]} for c in result.get("claims", [])]
