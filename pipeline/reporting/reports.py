"""The report: paper tables, dataset statistics, trajectory plots and frame strips.

Everything the report notebooks show is computed here (pure, unit-tested); the notebooks
under ``notebooks/`` only call these functions, and :func:`run_notebook` executes one with
papermill and exports it to HTML with nbconvert.

Inputs (all files other assets write):

- metric rows (``metrics/real_scores.json`` of the ``metric_tables`` asset, or a CSV with
  the same columns): one row per clip x method with ``clip, condition, method, valid,
  stability, distortion, cropping, residual_shake_px``;
- the same rows for the held-out synthetic set (``metrics/synthetic_scores.json`` of the
  ``synthetic_metric_tables`` asset, next to the real ones), with ``path_error_px`` (the
  camera-path error against the true motion, :mod:`pipeline.evaluation.runner`);
- affine accuracy (``metrics/affine_accuracy.json``, :func:`pipeline.evaluation.affine_benchmark.run`);
- one clip's shake-vs-crop curve with vid.stab's point (``metrics/crop_curve.json``, written by
  ``synthstab crop-curve CLIP --json``: :func:`pipeline.evaluation.crop_curve.write_json`);
- a synthetic data root (``synthetic/<profile>/<key>/recipe.json``, ``frames.mp4``, ...);
- the stabilized folder (``stabilized/<clip>/<method>.transforms.csv`` and ``.mp4``) and
  the real clip index (``real_videos/index.json``).

Methods and conditions are always read from the data: new estimator variants appear in
every table without code changes.

Tables are numbered as in the paper: Table 1 dataset statistics, Table 2 metrics by
condition, Table 3 the Selfie Video dataset (no data here), Table 4 the ablations, Table 5
affine accuracy. Beside each table of ours, the paper's published values are a separate
block (:mod:`pipeline.reporting.paper_values`, each row citing its table and row); they are
never mixed into our rows. Score rows read from strict JSON have ``null`` for a score that
could not be computed; every table treats it as missing, like NaN.

Modules: :mod:`~pipeline.reporting.score_tables` (Tables 2, 4, 5), :mod:`~pipeline.reporting.datasets`
(Table 1), :mod:`~pipeline.reporting.figures` (plots and frame strips),
:mod:`~pipeline.reporting.claims` (the paper's five claims); this module gathers them into
:func:`report_tables`, renders HTML tables and runs the notebook.
"""

from __future__ import annotations

import html
import math
import os
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from pipeline.core import tables
from pipeline.core.layout import Layout
from pipeline.reporting import claims, paper_values
from pipeline.reporting.datasets import clip_collection, dataset_statistics
from pipeline.reporting.score_tables import (PAPER_CONDITIONS, SYNTHETIC_METRICS, ablation_table, affine_tables,
                                             conditions_in, load_affine, load_scores, methods_in, table2,
                                             table_conditions)

# --- rendering ----------------------------------------------------------------------------


def _fmt(value, digits: int = 3) -> str:
    """A table cell's text (:func:`pipeline.core.tables.format_cell`: None and NaN are "–")."""
    return tables.format_cell(value, digits)


def html_table(rows: Sequence[Mapping], columns: Sequence[str], *, headers: Mapping[str, str] | None = None,
               digits: int = 3, best: Mapping[str, str] | None = None) -> str:
    """An HTML table of ``rows``; ``best`` maps a column to ``"max"``, ``"min"`` or ``"one"``
    (closest to 1) and puts its best finite value in bold."""
    headers = headers or {}
    winners: dict[str, float] = {}
    for col, rule in (best or {}).items():
        vals = [float(r[col]) for r in rows if isinstance(r.get(col), (int, float)) and math.isfinite(float(r[col]))]
        if vals:
            key = {"max": lambda v: -v, "min": lambda v: v, "one": lambda v: abs(v - 1.0)}[rule]
            winners[col] = min(vals, key=key)
    head = "".join(f"<th>{html.escape(headers.get(c, c))}</th>" for c in columns)
    body = []
    for r in rows:
        cells = []
        for c in columns:
            text = html.escape(_fmt(r.get(c, ""), digits))
            v = r.get(c)
            if c in winners and isinstance(v, (int, float)) and not isinstance(v, bool) and float(v) == winners[c]:
                text = f"<b>{text}</b>"
            cells.append(f"<td>{text}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def synthetic_scores_beside(scores_path: str | os.PathLike | None) -> Path | None:
    """``synthetic_scores.json`` next to the real metric rows (where the assets write both)."""
    return Path(scores_path).with_name(Layout(Path()).metrics("synthetic_scores").name) if scores_path else None


def crop_curve_beside(scores_path: str | os.PathLike | None) -> Path | None:
    """``crop_curve.json`` next to the real metric rows (the storage layout's ``metrics/``)."""
    return Path(scores_path).with_name(Layout(Path()).metrics("crop_curve").name) if scores_path else None


def load_crop_curve(path: str | os.PathLike | None) -> dict | None:
    """The shake-vs-crop curve of :func:`pipeline.evaluation.crop_curve.write_json` (None when
    there is no such file; ValueError for a file that is not one)."""
    if not path or not Path(path).is_file():
        return None
    from pipeline.evaluation import crop_curve  # lazy: the estimators behind it are not needed for a table

    return crop_curve.read_json(path)


#: Columns of the crop curve's table in the report.
CROP_CURVE_COLUMNS = ["method", "crop", "crop_used", "shake_px", "cropping", "stability", "valid"]
CROP_CURVE_HEADERS = {"crop": "crop asked", "crop_used": "crop used", "shake_px": "Residual shake px ↓",
                      "cropping": "Cropping ↑", "stability": "Stability ↑"}


def notebook_parameters(layout: Layout, profile: str) -> dict[str, str]:
    """The report notebook's parameters (absolute paths) for a storage layout and Silver profile."""
    return {"scores_path": str(layout.metrics("real_scores")), "affine_path": str(layout.metrics("affine_accuracy")),
            "synthetic_root": str(layout.synthetic_root(profile)), "stabilized_root": str(layout.stabilized_root),
            "real_index_path": str(layout.real_index), "tables_path": str(layout.report_tables),
            "synthetic_scores_path": str(layout.metrics("synthetic_scores")),
            "crop_curve_path": str(layout.metrics("crop_curve")), "models_path": str(layout.models(profile))}


#: The command that fills each table of the report when its input is missing.
FILL_COMMANDS = {
    "table2": "make demo (the sample clips) or ./scripts/materialize_real.sh (every clip of "
              "SYNTHSTAB_REAL_VIDEOS), then make report",
    "table4": "make train, then ./scripts/materialize_real.sh and make report (the ablations need "
              "their trained networks; missing ones are skipped)",
    "table5": "make report AFFINE=1 (materializes affine_accuracy)",
    "table1": "make synthetic (the Silver datasets; the real clips come from the real_videos asset)",
    "synthetic": "make synthetic, then make evaluate",
    "table3": "none: the Selfie Video dataset is not part of this project's data",
    "crop_curve": "synthstab crop-curve CLIP.mp4 --json data/metrics/crop_curve.json (one clip at fixed crops, "
                  "--crop auto and vid.stab; minutes on a CPU), then make report",
}
SELFIE_NOTE = ("The paper's Table 3 scores the Selfie Video dataset (Yu et al. 2018). This project has no "
               "selfie footage, so there are no numbers of ours; the paper's values are shown for reference.")


def empty_tables(tables_dict: Mapping) -> list[dict]:
    """Which of the report's tables have no numbers of ours, why, and the command that fills them."""
    out = []

    def add(key: str, title: str, why: str) -> None:
        out.append({"table": title, "why": why, "command": FILL_COMMANDS[key]})

    if not tables_dict.get("table2"):
        add("table2", "Table 2 (metrics by condition)", "no metric rows (metrics/real_scores.json)")
    else:
        missing = [c for c in PAPER_CONDITIONS if c not in tables_dict.get("conditions", [])]
        if missing:
            out.append({"table": "Table 2 columns " + ", ".join(missing), "why": "no clip of that condition",
                        "command": "add clips of that condition to the clip folder (manifest.csv), then "
                                   + FILL_COMMANDS["table2"]})
    ablations = [r for r in tables_dict.get("table4") or [] if r.get("paper_column")]
    if not ablations:
        add("table4", "Table 4 (ablations)", "no ablation method in the metric rows")
    if not tables_dict.get("table5"):
        add("table5", "Table 5 (affine accuracy)", "no metrics/affine_accuracy.json")
    if not any(r.get("kind") == "silver" for r in tables_dict.get("table1") or []):
        add("table1", "Table 1 (datasets), synthetic rows", "no Silver dataset on disk")
    if not tables_dict.get("synthetic_table2"):
        add("synthetic", "Held-out synthetic set", "no metrics/synthetic_scores.json")
    if not tables_dict.get("crop_curve"):
        add("crop_curve", "Shake-vs-crop curve", tables_dict.get("crop_curve_error") or "no metrics/crop_curve.json")
    add("table3", "Table 3 (Selfie Video)", "no selfie data")
    return out


def profile_of(synthetic_root: str | os.PathLike | None) -> str | None:
    """The Silver profile of a synthetic data root (``synthetic/<profile>``), or ``None``."""
    from pipeline.silver.datasets import PROFILES

    name = Path(synthetic_root).name if synthetic_root else ""
    return name if name in PROFILES else None


def report_tables(scores_path: str | os.PathLike | None, affine_path: str | os.PathLike | None = None,
                  synthetic_root: str | os.PathLike | None = None,
                  real_index: str | os.PathLike | None = None,
                  synthetic_scores_path: str | os.PathLike | None = None,
                  crop_curve_path: str | os.PathLike | None = None,
                  models_path: str | os.PathLike | None = None) -> dict:
    """Every table of the report, machine-readable, numbered as in the paper (inputs that are
    missing give ``None``). Write it with ``atomic_write_json`` (strict JSON: NaN is null).

    ``synthetic_scores_path`` defaults to :func:`synthetic_scores_beside` ``(scores_path)``,
    ``crop_curve_path`` to :func:`crop_curve_beside` ``(scores_path)``. ``models_path``: the
    profile's trained checkpoints (``Layout.models``), whose schedule the claims' scale names
    when the affine results do not record one (:func:`claims_schedule`).

    Returns
    -------
    dict with keys

    - ``collection``: :func:`clip_collection` (what the evaluated clips are);
    - ``methods``, ``conditions`` (of the data), ``table2_conditions`` (the columns: the
      paper's five first);
    - ``table2``: metric -> rows (ours, :func:`table2`); ``table2_paper``: the paper's;
    - ``table4``: ablations and every other method (:func:`ablation_table`);
      ``table4_paper``: the paper's;
    - ``table5``: affine accuracy per test bed (:func:`affine_tables`); ``table5_paper``;
    - ``table1``: dataset statistics (:func:`dataset_statistics`); ``table1_paper``,
      ``synthetic_datasets_paper``;
    - ``table3``: ``None`` (no selfie data), ``table3_note``, ``table3_paper``;
    - ``synthetic_conditions``, ``synthetic_table2`` (camera-path error included) and
      ``synthetic_table4`` for the held-out synthetic set;
    - ``crop_curve``: one clip's shake-vs-crop curve (:func:`load_crop_curve`) or ``None``, and
      ``crop_curve_error`` (why a file that is there could not be read, else ``None``);
    - ``empty``: :func:`empty_tables`;
    - ``claims``: the paper's five claims, each with its verdict on these tables
      (:func:`pipeline.reporting.claims.paper_claims`; the scale's Silver profile is
      :func:`claims_profile`'s).
    """
    rows = load_scores(scores_path) if scores_path and Path(scores_path).is_file() else None
    affine = load_affine(affine_path) if affine_path and Path(affine_path).is_file() else None
    synthetic_path = Path(synthetic_scores_path) if synthetic_scores_path else synthetic_scores_beside(scores_path)
    synthetic = load_scores(synthetic_path) if synthetic_path and synthetic_path.is_file() else None
    curve, curve_error = None, None
    try:  # a broken curve file empties its section; the rest of the report still renders
        curve = load_crop_curve(crop_curve_path or crop_curve_beside(scores_path))
    except ValueError as err:
        curve_error = str(err)
    out = {
        "collection": clip_collection(real_index),
        "methods": methods_in(rows) if rows else [],
        "conditions": conditions_in(rows) if rows else [],
        "table2_conditions": table_conditions(rows) if rows else list(PAPER_CONDITIONS),
        "table2": table2(rows) if rows else None,
        "table2_paper": paper_values.table2(),
        "table4": ablation_table(rows) if rows else None,
        "table4_paper": paper_values.table4(),
        "table5": affine_tables(affine) if affine else None,
        "table5_paper": paper_values.table5(),
        "table1": dataset_statistics(synthetic_root, real_index),
        "table1_paper": paper_values.table1(),
        "synthetic_datasets_paper": paper_values.SYNTHETIC_DATASETS,
        "table3": None,
        "table3_note": SELFIE_NOTE,
        "table3_paper": paper_values.table3(),
        "synthetic_conditions": conditions_in(synthetic) if synthetic else [],
        "synthetic_table2": table2(synthetic, tuple(SYNTHETIC_METRICS), conditions_in(synthetic)) if synthetic else None,
        "synthetic_table4": ablation_table(synthetic, tuple(SYNTHETIC_METRICS)) if synthetic else None,
        "crop_curve": curve,
        "crop_curve_error": curve_error,
    }
    out["empty"] = empty_tables(out)
    profile, known_from = claims_profile(affine, synthetic_root)
    out["claims"] = claims.paper_claims(out, profile=profile, profile_known_from=known_from,
                                        schedule=claims_schedule(affine, models_path))
    return out


def claims_profile(affine: Mapping | None, synthetic_root: str | os.PathLike | None) -> tuple[str | None, str]:
    """``(profile, how it is known)`` for the claims' scale: the ``profile`` the affine-accuracy
    results record (every test bed the same), else the Silver profile of the report's synthetic
    data root (:func:`profile_of`), else ``(None, "")``."""
    recorded = _recorded_once(affine, lambda bed: bed.get("profile"))
    if recorded is not None:
        return recorded, "recorded in metrics/affine_accuracy.json"
    profile = profile_of(synthetic_root)
    if profile is None:
        return None, ""
    return profile, (f"from the report's synthetic data root synthetic/{profile}; the metric files do not "
                     "record their profile")


def claims_schedule(affine: Mapping | None, models_path: str | os.PathLike | None = None) -> str | None:
    """The training schedule of the paper's networks that the affine-accuracy results record
    (the same on every test bed), else the one their finished checkpoints under
    ``models_path`` were trained with (what the evaluation loads when they are finished),
    else ``None``."""
    recorded = _recorded_once(affine, lambda bed: (bed.get("schedules") or {}).get(claims.COMPLETE))
    if recorded is not None or not models_path or not Path(models_path).is_dir():
        return recorded
    from pipeline.evaluation import weight_sources  # reads checkpoints (torch)

    if weight_sources.unfinished(claims.COMPLETE, models_path) is not None:
        return None
    schedule = weight_sources.training_schedule(claims.COMPLETE, models_path)
    return None if schedule == "mixed" else schedule


def _recorded_once(affine: Mapping | None, pick) -> str | None:
    """The one value ``pick(bed)`` gives on every test bed of the affine-accuracy results that
    records one, else ``None`` (none recorded, or beds that disagree)."""
    recorded = {str(v) for v in (pick(bed) for bed in (affine or {}).values() if isinstance(bed, Mapping)) if v}
    return recorded.pop() if len(recorded) == 1 else None


def preview_markdown(tables_dict: Mapping) -> str:
    """A short Markdown preview of :func:`report_tables` (for asset metadata)."""
    parts = []
    label = (tables_dict.get("collection") or {}).get("label", "clips")
    if tables_dict.get("table4"):
        parts.append(f"**Methods on the {label} (condition-averaged)**\n\n" + tables.markdown_table(
            tables_dict["table4"], ["method", "variant", "trained_on", "videos", "stability", "distortion", "cropping",
                                    "success_rate"]))
    if tables_dict.get("table2"):
        conds = list(tables_dict.get("table2_conditions", []))
        parts.append(f"**Stability by condition ({label})**\n\n" + tables.markdown_table(
            tables_dict["table2"]["stability"], ["method", *conds, "average"]))
    if tables_dict.get("synthetic_table2"):
        conds = list(tables_dict.get("synthetic_conditions", []))
        parts.append("**Held-out synthetic set: camera-path error (px) by condition**\n\n" + tables.markdown_table(
            tables_dict["synthetic_table2"]["path_error_px"], ["method", *conds, "average"]))
    if tables_dict.get("table1"):
        parts.append("**Datasets**\n\n" + tables.markdown_table(
            tables_dict["table1"], ["dataset", "videos", "avg_frames", "total_frames", "conditions"]))
    if tables_dict.get("claims"):
        parts.append("**The paper's claims**\n\n" + tables.markdown_table(
            [{"claim": c["claim"], "verdict": c["verdict"]} for c in tables_dict["claims"]["claims"]],
            ["claim", "verdict"]))
    if tables_dict.get("empty"):
        parts.append("**Empty tables**\n\n" + tables.markdown_table(tables_dict["empty"], ["table", "why", "command"]))
    return "\n\n".join(parts) or "(no inputs found)"


# --- executing notebooks ------------------------------------------------------------------


def kernel_manager_class():
    """A jupyter kernel manager that always starts ``sys.executable`` (this interpreter).

    A ``python3`` kernelspec found first on the Jupyter path (a user's, the system's) could
    point at another Python without this project installed; pinning the interpreter makes
    the report run in the same environment as the pipeline, from any shell.
    """
    from jupyter_client import AsyncKernelManager
    from jupyter_client.kernelspec import KernelSpec

    class VenvKernelManager(AsyncKernelManager):
        @property
        def kernel_spec(self):
            return KernelSpec(argv=[sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
                              display_name=f"Python ({sys.prefix})", language="python")

    return VenvKernelManager


_REMOTE_SCRIPT = re.compile(r"<script\b[^>]*\bsrc=[\"']https?://[^>]*>\s*</script>", re.IGNORECASE)
_REMOTE_LINK = re.compile(r"<link\b[^>]*\bhref=[\"']https?://[^>]*>", re.IGNORECASE)


def offline_html(body: str) -> str:
    """The exported HTML without the scripts and style sheets nbconvert's template loads from
    the network (require.js and MathJax from a CDN): the report has no widgets and no
    mathematics, and it must open offline and fetch nothing."""
    return _REMOTE_LINK.sub("", _REMOTE_SCRIPT.sub("", body))


def run_notebook(notebook: str | os.PathLike, parameters: Mapping[str, object], *, ipynb_path: str | os.PathLike,
                 html_path: str | os.PathLike, timeout_s: int = 1800) -> tuple[Path, Path]:
    """Execute a jupytext ``.py`` notebook with papermill and export it to HTML.

    Parameters
    ----------
    notebook : a jupytext percent-format notebook with a cell tagged ``parameters``.
    parameters : injected by papermill (paths only, by convention; make them absolute:
        the kernel runs in this process's working directory, which papermill's ``cwd``
        would change for the whole process).
    ipynb_path, html_path : where the executed notebook and its HTML export go (folders created);
        the report's are ``Layout.report_notebook`` and ``Layout.report_html``.
    timeout_s : per-cell limit.

    Returns
    -------
    (ipynb path, html path), both written atomically. A failing cell raises
    ``papermill.PapermillExecutionError``; the executed notebook with the traceback is then
    kept beside ``ipynb_path`` as ``<its stem>.failed.ipynb`` for inspection.
    """
    import jupytext
    import nbformat
    import papermill
    from nbconvert import HTMLExporter

    from pipeline.core.atomic import atomic_write_text, temp_path

    notebook, ipynb, html = Path(notebook), Path(ipynb_path), Path(html_path)
    ipynb.parent.mkdir(parents=True, exist_ok=True)
    nb = jupytext.read(notebook)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    partial = temp_path(ipynb)
    try:
        executed = papermill.execute_notebook(
            nb, str(partial), parameters=dict(parameters), kernel_name="python3", language="python",
            progress_bar=False, execution_timeout=timeout_s,
            kernel_manager_class=kernel_manager_class())
    except BaseException:
        if partial.is_file():
            os.replace(partial, ipynb.with_name(f"{ipynb.stem}.failed{ipynb.suffix}"))
        raise
    os.replace(partial, ipynb)
    exporter = HTMLExporter(exclude_input=True, exclude_input_prompt=True, exclude_output_prompt=True)
    body, _ = exporter.from_notebook_node(nbformat.from_dict(executed))
    return ipynb, atomic_write_text(html, offline_html(body))
