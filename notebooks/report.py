# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # synthstab report
#
# Kerim et al., *Leveraging Synthetic Data to Learn Video Stabilization Under Adverse
# Conditions*, reproduced on this project's data. Every number and picture below is
# computed by `pipeline.reporting.reports` from files the Dagster assets wrote; this notebook only
# lays them out. Executed by papermill from the `report` asset (`make report`).
#
# Tables are numbered as in the paper (1 datasets, 2 metrics by condition, 3 Selfie Video,
# 4 ablations, 5 affine accuracy). Beside each table of ours, the paper's published values
# are a separate block, every row citing the table and row it was copied from.
#
# Arrows: ↑ higher is better, ↓ lower is better, → 1 closer to 1 is better; the best value
# of each column is in bold.

# %% tags=["parameters"]
# Paths only (papermill overrides them); the defaults are the data layout's
# (pipeline.core.layout) under SYNTHSTAB_DATA. A missing file skips its section.
from pipeline.core.layout import Layout
from pipeline.reporting.reports import notebook_parameters
from pipeline.silver.datasets import active_profile

_defaults = notebook_parameters(Layout.at(), active_profile().name)
scores_path = _defaults["scores_path"]
affine_path = _defaults["affine_path"]
synthetic_root = _defaults["synthetic_root"]
stabilized_root = _defaults["stabilized_root"]
real_index_path = _defaults["real_index_path"]
tables_path = _defaults["tables_path"]
synthetic_scores_path = _defaults["synthetic_scores_path"]
crop_curve_path = _defaults["crop_curve_path"]
models_path = _defaults["models_path"]

# %%
import sys  # noqa: E402

from IPython.display import HTML, Image, Markdown, display  # noqa: E402

from pipeline.core.atomic import atomic_write_json  # noqa: E402
from pipeline.reporting import claims, figures, paper_values, reports, score_tables  # noqa: E402

print(f"kernel: {sys.executable}")
tables = reports.report_tables(scores_path, affine_path, synthetic_root, real_index_path,
                               synthetic_scores_path or None, crop_curve_path or None, models_path or None)
atomic_write_json(tables_path, tables)  # strict JSON: NaN is null
conditions = tables["table2_conditions"]
collection = tables["collection"]
label = collection["label"]
PAPER_COLS = ["method", *score_tables.PAPER_CONDITIONS, "average", "source"]


def paper_block(rows, columns, title, digits=3):
    display(Markdown(f"*{title}* (copied from the paper; each row cites its table and row)"))
    display(HTML(reports.html_table(rows, columns, digits=digits)))


display(Markdown(f"**Clips evaluated: {collection['clips']} {label}**"
                 + (f" from `{collection['folder']}`" if collection["folder"] else "")
                 + (". These are generated sample clips, not real footage: the numbers show that the "
                    "pipeline runs, not how it does on real weather." if collection["synthetic"] else ".")))

# %% [markdown]
# ## Empty tables and the commands that fill them

# %%
if tables["empty"]:
    display(HTML(reports.html_table(tables["empty"], ["table", "why", "command"])))
else:
    display(Markdown("*Every table has numbers of ours (Table 3 aside).*"))

# %% [markdown]
# ## Table 2 — metrics by condition and method
#
# Per metric, one row per method and one column per condition (the paper's five first; a
# condition without clips is –); *average* is the mean of the condition columns that have
# a value (the paper's). Metric means are over valid videos, success rate over all processed
# ones. Stability and residual shake are ours, from the per-pair motion of the output; the
# *chained* rows use the field's chained homographies, the definition behind the published
# numbers (docs/metrics.md). Below ours, as a separate block, the paper's values on its
# VSAC105Real dataset: other clips, other methods, so compare orders of magnitude, not digits.

# %%
if tables["table2"] is None:
    display(Markdown(f"*No metric table at `{scores_path}`: materialize `metric_tables` first "
                     f"({reports.FILL_COMMANDS['table2']}).*"))
else:
    for metric, rows in tables["table2"].items():
        display(Markdown(f"### {score_tables.METRICS[metric]} — ours, {label}"))
        display(HTML(reports.html_table(rows, ["method", *conditions, "average"],
                                        best={c: score_tables.BEST_RULE[metric] for c in [*conditions, "average"]})))
for metric, rows in tables["table2_paper"].items():
    display(Markdown(f"### {score_tables.METRICS[metric]} — published (paper Table 2, VSAC105Real)"))
    paper_block(rows, PAPER_COLS, "paper Table 2")

# %% [markdown]
# ## Table 4 — ablations and every other method
#
# One row per method in the metric table, condition-averaged as Table 2's *average*. The
# paper's ablations come first, under labels that say what each is made of: the motion
# source, the smoothing, the Silver data its networks were trained on, and the paper's
# column it stands for. Methods the paper does not have follow under their own names.

# %%
t4_cols = ["method", "variant", "motion", "smoothing", "trained_on", "paper_column", "videos"]
if tables["table4"] is None:
    display(Markdown(f"*No metric table ({reports.FILL_COMMANDS['table4']}).*"))
else:
    metric_cols = list(score_tables.METRICS)
    display(Markdown(f"### Ours, {label}"))
    display(HTML(reports.html_table(tables["table4"], [*t4_cols, *metric_cols], headers=score_tables.METRICS,
                                    best={m: score_tables.BEST_RULE[m] for m in metric_cols})))
display(Markdown("### Published (paper Table 4, VSAC105Real averages)"))
paper_block(tables["table4_paper"], ["variant", "what", "method", *score_tables.PAPER_METRICS, "source"],
            "paper Table 4")

# %% [markdown]
# ## Held-out synthetic test set — metrics and camera-path error by condition
#
# The same metrics on the held-out synthetic videos (`adverse_test`), plus the camera-path
# error: the RMS distance (input px) at the frame corners between the corrections a method
# applied and those the same stabilizer applies given the true motion (`pipeline.evaluation.runner`).
# External baselines (vid.stab) expose no corrections: their path error is blank.

# %%
if tables["synthetic_table2"] is None:
    display(Markdown(f"*No synthetic metric table ({reports.FILL_COMMANDS['synthetic']}).*"))
else:
    syn_conditions = tables["synthetic_conditions"]
    for metric in ["path_error_px", *score_tables.METRICS]:
        display(Markdown(f"### {score_tables.SYNTHETIC_METRICS[metric]}"))
        display(HTML(reports.html_table(tables["synthetic_table2"][metric], ["method", *syn_conditions, "average"],
                                        best={c: score_tables.BEST_RULE[metric]
                                              for c in [*syn_conditions, "average"]})))
    display(Markdown("### All methods, condition-averaged"))
    syn_cols = list(score_tables.SYNTHETIC_METRICS)
    display(HTML(reports.html_table(tables["synthetic_table4"], [*t4_cols, *syn_cols],
                                    headers=score_tables.SYNTHETIC_METRICS,
                                    best={m: score_tables.BEST_RULE[m] for m in syn_cols})))

# %% [markdown]
# ## Table 5 — affine-estimation accuracy
#
# Ours: mean corner error (px) between the estimated and the true similarity per frame pair,
# on our test beds. The paper's: l2 error (px) of annotated points on the CA-Unsupervised
# dataset (regular texture RE, low texture LT, low light LL, small / large foregrounds SF /
# LF): another dataset and another error, shown as a separate block.

# %%
if tables["table5"] is None:
    display(Markdown(f"*No affine-accuracy results at `{affine_path}` ({reports.FILL_COMMANDS['table5']}).*"))
else:
    for bed in tables["table5"]:
        display(Markdown(f"### Ours: {bed['title']}"))
        display(HTML(reports.html_table(bed["rows"], bed["columns"], digits=2,
                                        best={c: "min" for c in bed["columns"][1:]})))
display(Markdown("### Published (paper Table 5, CA-Unsupervised, l2 px)"))
paper_block(tables["table5_paper"], ["method", "estimator", *paper_values.TABLE5_COLUMNS, "average", "source"],
            "paper Table 5", digits=2)

# %% [markdown]
# ## The paper's claims
#
# Five claims of the paper, each beside the paper's numbers and ours (from the tables above:
# Table 2 and Table 4 on the clips and on the held-out synthetic set, Table 5 on both of its
# test beds). A claim is *reproduced* when every measurement we have agrees with it by the
# rule in the notes, *refuted* when one does not (named in the verdict), and *not measured*
# when we have none; then the verdict names the command that makes the data. The rules give
# "reproduced" on the paper's own numbers. Our numbers come from the scale stated first
# (the Silver profile and the training schedule the weights were trained with): at the
# `default` profile the paper's networks see a few percent of its data, at `paper` all of it.

# %%
verdicts = tables.get("claims") or claims.paper_claims(tables)
display(Markdown(f"**Scale of our numbers.** {verdicts['scale']['text']}."))
display(HTML(reports.html_table(claims.claims_rows(verdicts), claims.CLAIM_COLUMNS)))
notes = []
for i, c in enumerate(verdicts["claims"], 1):
    note = f"{i}. **{c['claim']}** — rule: {c['rule']}"
    if c["missing"]:
        note += " Not measured here: " + "; ".join(f"{m['what']} (`{m['command']}`)" for m in c["missing"]) + "."
    notes.append(note)
display(Markdown("**Rules and missing measurements**\n\n" + "\n".join(notes)))
display(Markdown("**How our measurements differ from the paper's**\n\n"
                 + "\n".join(f"- {d}" for d in verdicts["deviations"])))

# %% [markdown]
# ## Table 1 — datasets
#
# Ours: the synthetic datasets found under the synthetic data root (frames from their
# recipes) and the evaluated clips. The paper's: its Table 1, and its synthetic training sets.

# %%
if not tables["table1"]:
    display(Markdown(f"*No datasets under `{synthetic_root}` ({reports.FILL_COMMANDS['table1']}).*"))
else:
    display(HTML(reports.html_table(tables["table1"], ["dataset", "videos", "rendered", "with_gt", "avg_frames",
                                                       "total_frames", "conditions", "size"], digits=1)))
display(Markdown("### Published (paper Table 1)"))
paper_block(tables["table1_paper"], ["dataset", "videos", "avg_frames", "total_frames", "source"], "paper Table 1")
paper_block(tables["synthetic_datasets_paper"], ["dataset", "videos", "avg_frames", "conditions", "source"],
            "the paper's synthetic training sets")

# %% [markdown]
# ## Table 3 — Selfie Video dataset

# %%
display(Markdown(f"**No data here.** {tables['table3_note']}"))
paper_block(tables["table3_paper"], ["method", *score_tables.PAPER_METRICS, "source"], "paper Table 3")

# %% [markdown]
# ## Residual shake against crop — one clip, vid.stab's point on it
#
# Our stabilizer at several fixed crop ratios (the line), at `--crop auto` (the star) and
# FFmpeg's vid.stab (the square), every output scored against the same source with the same
# metric: lower is steadier, further right keeps more of the frame. The shaded band is the bar:
# some point of ours at least as steady as vid.stab, cropping at most 0.02 more than it.

# %%
curve = tables["crop_curve"]
if curve is None:
    why = tables["crop_curve_error"] or f"no curve at `{crop_curve_path}`"
    display(Markdown(f"*{why}: `{reports.FILL_COMMANDS['crop_curve']}`.*"))
else:
    frames = f", first {curve['frames']} frames" if curve.get("frames") else ""
    display(Markdown(f"### {curve['clip']} ({curve['motion']}{frames})"))
    display(Image(data=figures.crop_curve_png(curve)))
    display(HTML(reports.html_table(curve["rows"], reports.CROP_CURVE_COLUMNS, headers=reports.CROP_CURVE_HEADERS)))
    verdict = curve.get("passes_below")
    display(Markdown("*No vid.stab point (ffmpeg without vid.stab, or `--no-vidstab`).*" if verdict is None else
                     f"*Steadier than vid.stab at a cropping within {curve.get('margin', 0.02)} of its own: "
                     f"**{'yes' if verdict else 'no'}**.*"))

# %% [markdown]
# ## Trajectories and frames
#
# For a few clips (one per condition first): the raw camera path per parameter, its upper
# and lower envelopes, their average and the smoothed path that was followed (envelopes
# are the smoother's own, so only the paper's smoothing has them); then frames at evenly
# spaced times: the input, our cropped output, our full-frame output and vid.stab's.

# %%
views = figures.clip_views(score_tables.load_scores(scores_path), stabilized_root, real_index_path) \
    if tables["table2"] is not None else []
if not views:
    display(Markdown(f"*No stabilized clips with transforms under `{stabilized_root}`.*"))
for view in views:
    display(Markdown(f"### {view['clip']} ({view['condition']}, {view['method']})"))
    path = figures.read_transforms_csv(view["transforms"])
    layers = figures.transforms_layers(path)
    display(Image(data=figures.figure_png(figures.trajectory_figure(layers, f"{view['clip']} — {view['method']}"))))
    if view["input"] and view["output"]:
        display(Image(data=figures.image_png(figures.frame_strip(view["input"], view["output"], more=view["others"],
                                                                 output_label=view["method"]))))
