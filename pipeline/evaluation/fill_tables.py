"""The full-frame fill benchmark's fills, summary and tables (:mod:`pipeline.evaluation.fill_quality`
measures; :mod:`pipeline.evaluation.silver_fill` measures the same on held-out Silver).

Rows are the per-clip dicts the benchmarks write; the summary is their mean and worst per
condition, and the tables print it beside the naive fills, with the verdict against the
bars below.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.core.tables import MISSING

OURS, ORACLE = "ours", "oracle"
NAIVE = ("black", "keep", "inpaint", "replicate")
FILLS = (OURS, ORACLE, *NAIVE)
#: Column titles of the fills in the tables.
LABELS = {OURS: "ours", ORACLE: "ours, exact motion", "black": "black", "keep": "keep (vid.stab)",
          "inpaint": "inpaint (Telea)", "replicate": "replicate"}
#: Our fill should beat every naive fill by this much (dB) and score this much on clean frames.
MARGIN_DB, CLEAN_FLOOR_DB = 3.0, 32.0


def _finite(values) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(float(v))]


def summarise(rows: list[dict]) -> dict:
    """``{condition: {"scenes", "filled_fraction", "fills": {name: {metric: mean, metric_worst}},
    "own": {...}, "truth_flicker": ..., "driver_max_diff"}}``; worst = lowest PSNR / SSIM, highest flicker."""
    out: dict = {}
    for cond in dict.fromkeys(r["condition"] for r in rows):
        rs = [r for r in rows if r["condition"] == cond]

        def agg(values, worst_is_max: bool) -> tuple[float | None, float | None]:
            v = _finite(values)
            if not v:
                return None, None
            return float(np.mean(v)), float(max(v) if worst_is_max else min(v))

        cell = {"scenes": len(rs)}
        cell["filled_fraction"], cell["filled_fraction_worst"] = agg([r["filled_fraction"] for r in rs], True)
        cell["beyond_fraction"], _ = agg([r.get("beyond_fraction") for r in rs], True)
        fills = {}
        for name in rs[0]["fills"]:
            f = {}
            for metric in ("psnr", "psnr_beyond", "ssim", "flicker"):
                f[metric], f[f"{metric}_worst"] = agg([r["fills"][name][metric] for r in rs], metric == "flicker")
            fills[name] = f
        cell["fills"] = fills
        own = {}
        for metric in ("psnr", "flicker"):
            own[metric], own[f"{metric}_worst"] = agg([r["own"][metric] for r in rs], metric == "flicker")
        cell["own"] = own
        cell["truth_flicker"], cell["truth_flicker_worst"] = agg([r["truth_flicker"] for r in rs], True)
        cell["previous_truth_psnr"], cell["previous_truth_psnr_worst"] = agg(
            [r.get("previous_truth_psnr") for r in rs], False)
        cell["unscored_fraction"] = float(max(r["unscored_fraction"] for r in rs))
        diffs = _finite(r["driver"]["max_diff"] for r in rs)
        cell["driver_max_diff"] = max(diffs) if diffs else None
        dbs = _finite(r["driver"]["output_psnr_db"] for r in rs)
        cell["driver_output_psnr_db"] = min(dbs) if dbs else None
        cell["interpolated"] = float(np.mean([r["fill"]["interpolated"] for r in rs]))
        cell["sources"] = float(np.mean([r["fill"]["sources"] for r in rs]))
        out[cond] = cell
    return out


def number(value, digits: int) -> str:
    """A value with ``digits`` decimals; None and NaN are the tables' missing mark."""
    if value is None:
        return MISSING
    v = float(value)
    if math.isinf(v):
        return "inf"
    return f"{v:.{digits}f}" if math.isfinite(v) else MISSING


def _cell(mean, worst, digits: int) -> str:
    text = number(mean, digits)
    return f"{text} ({number(worst, digits)})" if mean is not None and worst is not None else text


def _render(title: str, header: list[str], rows: list[list[str]], markdown: bool) -> str:
    if markdown:
        lines = [f"**{title}**", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])
    widths = [max(len(h), *(len(r[k]) for r in rows)) if rows else len(h) for k, h in enumerate(header)]
    lines = [title, "  ".join(h.ljust(wd) for h, wd in zip(header, widths)).rstrip()]
    return "\n".join(lines + ["  ".join(v.ljust(wd) for v, wd in zip(r, widths)).rstrip() for r in rows])


def verdicts(summary: dict) -> list[str]:
    """One line per condition: our margin over the best naive fill, and the bars we hold ourselves to."""
    lines = []
    for cond, cell in summary.items():
        ours = cell["fills"].get(OURS, {}).get("psnr")
        naive = {n: cell["fills"][n]["psnr"] for n in NAIVE
                 if n in cell["fills"] and cell["fills"][n]["psnr"] is not None}
        if ours is None or not naive:
            lines.append(f"{cond}: no measured pixels")
            continue
        best = max(naive, key=naive.get)
        margin = ours - naive[best]
        text = (f"{cond}: ours {ours:.2f} dB, {margin:+.2f} dB over the best naive fill ({best}); "
                f"{'at least' if margin >= MARGIN_DB else 'NOT'} {MARGIN_DB:g} dB better than every naive fill")
        if cond == "normal":
            text += f"; {'at least' if ours >= CLEAN_FLOOR_DB else 'BELOW'} {CLEAN_FLOOR_DB:g} dB on clean frames"
        if cell.get("previous_truth_psnr") is not None:
            text += f"; a perfect copy of the previous frame would score {cell['previous_truth_psnr']:.2f} dB"
        flick, own = cell["fills"][OURS]["flicker"], cell["own"]["flicker"]
        if flick is not None and own is not None:
            text += (f"; flicker {flick:.2f} vs {own:.2f} on the frame's own pixels "
                     f"(truth {number(cell['truth_flicker'], 2)})")
        lines.append(text)
    return lines


def format_tables(results: dict, *, markdown: bool = False) -> str:
    """PSNR, SSIM and flicker tables (one row per condition: mean over scenes, worst in
    brackets), the verdict lines and the run's self-checks."""
    summary = results["summary"]
    fills = [f for f in FILLS if any(f in c["fills"] for c in summary.values())]
    scenes = len(results.get("scenes", [])) or max((c["scenes"] for c in summary.values()), default=0)
    cfg = results.get("config", {})
    where = (f"{scenes} scene(s), {cfg.get('frames', '?')} frames at {cfg.get('width', '?')}x{cfg.get('height', '?')}, "
             f"motion {cfg.get('motion', '?')}")
    parts = []
    header = ["condition", "filled", *[LABELS[f] for f in fills], "own pixels", "previous truth"]
    rows = [[cond, number(c["filled_fraction"], 3),
             *[_cell(c["fills"][f]["psnr"], c["fills"][f]["psnr_worst"], 2) for f in fills],
             _cell(c["own"]["psnr"], c["own"]["psnr_worst"], 2),
             _cell(c.get("previous_truth_psnr"), c.get("previous_truth_psnr_worst"), 2)]
            for cond, c in summary.items()]
    parts.append(_render(f"Luma PSNR of the filled pixels, dB (mean over scenes, worst in brackets; {where}); "
                         "own pixels = ours where not filled; previous truth = the previous frame's truth, "
                         "exactly motion-compensated (a perfect copy from the nearest neighbour)",
                         header, rows, markdown))
    header = ["condition", "wholly filled", *[LABELS[f] for f in fills]]
    rows = [[cond, number(c.get("beyond_fraction"), 3),
             *[_cell(c["fills"][f].get("psnr_beyond"), c["fills"][f].get("psnr_beyond_worst"), 2) for f in fills]]
            for cond, c in summary.items()]
    parts.append(_render("Luma PSNR of the wholly filled pixels only (filled weight 1: beyond the current frame's "
                         "edge), dB (mean, worst)", header, rows, markdown))
    header = ["condition", *[LABELS[f] for f in fills]]
    rows = [[cond, *[_cell(c["fills"][f]["ssim"], c["fills"][f]["ssim_worst"], 3) for f in fills]]
            for cond, c in summary.items()]
    parts.append(_render("SSIM of the filled pixels (mean, worst)", header, rows, markdown))
    header = ["condition", *[LABELS[f] for f in fills], "own pixels", "truth"]
    rows = [[cond, *[_cell(c["fills"][f]["flicker"], c["fills"][f]["flicker_worst"], 2) for f in fills],
             _cell(c["own"]["flicker"], c["own"]["flicker_worst"], 2),
             _cell(c["truth_flicker"], c["truth_flicker_worst"], 2)] for cond, c in summary.items()]
    parts.append(_render("Flicker: mean |change| of a pixel from the previous output, motion-compensated, "
                         "grey levels (mean, worst); own pixels = ours where not filled, truth = the world at "
                         "the filled pixels", header, rows, markdown))
    lines = verdicts(summary)
    checks = []
    for cond, c in summary.items():
        checks.append(f"{cond}: interpolated {c['interpolated']:.4f} of the frame, {c['sources']:.1f} sources per "
                      f"frame, fill stats vs the run's max diff {number(c['driver_max_diff'], 6)}, the run's encoded "
                      f"output vs ours on the filled pixels {number(c['driver_output_psnr_db'], 1)} dB, unscored "
                      f"{c['unscored_fraction']:.4f}")
    bullet = "- " if markdown else "  "
    parts.append("\n".join(["Verdict:", *[bullet + ln for ln in lines]]))
    parts.append("\n".join(["Checks:", *[bullet + ln for ln in checks]]))
    return "\n\n".join(parts)
