"""Report tables, plots and the report asset, on small handmade inputs."""

import csv
import json
import math

import dagster as dg
import numpy as np
import pytest

from pipeline.core.layout import REPORT_NOTEBOOK, Layout
from pipeline.evaluation import affine_benchmark
from pipeline.reporting import datasets, figures, reports, score_tables
from pipeline.silver.recipe import sample_recipe


def strict_loads(text: str):
    """``json.loads`` that refuses NaN and Infinity (as browsers and jq do)."""
    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(text, parse_constant=refuse)


def _row(clip, condition, method, stability, *, valid=True, distortion=0.99, cropping=0.85, shake=1.0):
    return {"clip": clip, "condition": condition, "method": method, "valid": valid, "stability": stability,
            "distortion": distortion, "cropping": cropping, "residual_shake_px": shake}


# Two conditions with different clip counts (so the paper's average of condition means
# differs from the mean over clips), a method the code has never heard of, a failure.
ROWS = [
    _row("a", "fog", "klt", 0.6), _row("a", "fog", "learned-vsac65", 0.8), _row("a", "fog", "zz-new", 0.5),
    _row("b", "normal", "klt", 0.8), _row("b", "normal", "learned-vsac65", 0.9),
    _row("b", "normal", "zz-new", float("nan"), valid=False),
    _row("c", "normal", "klt", 1.0), _row("c", "normal", "learned-vsac65", 0.7), _row("c", "normal", "zz-new", 0.7),
]


def test_methods_and_conditions_come_from_the_data():
    assert score_tables.methods_in(ROWS) == ["klt", "learned-vsac65", "zz-new"]
    assert score_tables.conditions_in(ROWS) == ["fog", "normal"]


def test_table2_average_is_the_mean_of_condition_means():
    rows = {r["method"]: r for r in score_tables.condition_table(ROWS, "stability")}
    assert rows["klt"]["fog"] == pytest.approx(0.6)
    assert rows["klt"]["normal"] == pytest.approx(0.9)
    assert rows["klt"]["average"] == pytest.approx(0.75)  # not (0.6 + 0.8 + 1.0) / 3
    # Failures: excluded from metric means, counted in the success rate.
    assert rows["zz-new"]["normal"] == pytest.approx(0.7)
    success = {r["method"]: r for r in score_tables.condition_table(ROWS, "success_rate")}
    assert success["zz-new"]["normal"] == pytest.approx(0.5) and success["zz-new"]["average"] == pytest.approx(0.75)
    assert set(score_tables.table2(ROWS)) == set(score_tables.METRICS)
    with pytest.raises(ValueError, match="unknown metric"):
        score_tables.condition_table(ROWS, "speed")


def test_condition_without_valid_videos_is_nan_and_skipped_in_average():
    rows = ROWS + [_row("d", "snow", "klt", float("nan"), valid=False)]
    klt = {r["method"]: r for r in score_tables.condition_table(rows, "stability")}["klt"]
    assert math.isnan(klt["snow"]) and klt["average"] == pytest.approx(0.75)
    # zz-new has no snow clip at all: also NaN.
    assert math.isnan({r["method"]: r for r in score_tables.condition_table(rows, "stability")}["zz-new"]["snow"])


def test_ablation_table_has_every_method_paper_ones_first():
    table = score_tables.ablation_table(ROWS)
    assert [r["method"] for r in table] == ["learned-vsac65", "klt", "zz-new"]
    by = {r["method"]: r for r in table}
    assert by["learned-vsac65"]["variant"] == "more data (VSNC35 + VSAC65)"
    assert by["zz-new"]["variant"] == "zz-new" and by["zz-new"]["videos"] == 3
    t1 = {r["method"]: r["average"] for r in score_tables.condition_table(ROWS, "cropping")}
    assert by["klt"]["cropping"] == pytest.approx(t1["klt"])


def test_load_scores_json_and_csv(tmp_path):
    (tmp_path / "s.json").write_text(json.dumps(ROWS))
    assert score_tables.load_scores(tmp_path / "s.json")[0]["method"] == "klt"
    with (tmp_path / "s.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(ROWS[0]))
        writer.writeheader()
        writer.writerows(ROWS)
    rows = score_tables.load_scores(tmp_path / "s.csv")
    assert rows[0]["valid"] is True and rows[0]["stability"] == pytest.approx(0.6)
    assert score_tables.condition_table(rows, "stability")[0]["average"] == pytest.approx(0.75)
    with pytest.raises(FileNotFoundError, match="no metric table"):
        score_tables.load_scores(tmp_path / "missing.json")


def test_affine_tables_from_the_benchmark_summary():
    errors = {"klt": {"fog": [1.0, 3.0], "rain": [2.0]}, "learned": {"fog": [4.0]}}
    results = {"synthetic": {"title": "Synthetic (2 videos)", "sources": 2, **affine_benchmark.summarize(errors)}}
    (bed,) = score_tables.affine_tables(json.loads(json.dumps(results)))  # survives a JSON round trip
    assert bed["columns"] == ["method", "fog", "rain", "mean"]
    klt, learned = bed["rows"]
    assert klt["fog"] == pytest.approx(2.0) and klt["mean"] == pytest.approx(2.0)
    assert learned["fog"] == pytest.approx(4.0) and math.isnan(learned["rain"])
    # The same numbers format_table prints for the CLI.
    assert "| klt | 2.00 | 2.00 | 2.00 |" in affine_benchmark.format_table(errors)


def _write_recipe(folder, key, condition, n_frames):
    recipe = sample_recipe(7, name=key, condition=condition, n_frames=n_frames, width=160, height=96, complexity=0.2)
    (folder / key).mkdir(parents=True)
    (folder / key / "recipe.json").write_text(recipe.to_json())
    return folder / key


def test_dataset_statistics(tmp_path):
    root = tmp_path / "synthetic"
    _write_recipe(root, "vsnc35-000", "normal", 10)
    (_write_recipe(root, "vsnc35-001", "normal", 20) / "frames.mp4").write_bytes(b"")
    _write_recipe(root, "adverse_test-000", "fog", 30)
    _write_recipe(root, "adverse_test-001", "night", 30)
    index = tmp_path / "index.json"
    index.write_text(json.dumps([{"key": "x", "condition": "rain", "frames": 100, "width": 320, "height": 180},
                                 {"key": "y", "condition": "fog", "frames": 50, "width": 320, "height": 180}]))
    rows = {r["dataset"]: r for r in datasets.dataset_statistics(root, index)}
    assert list(rows) == ["VSNC35Synth", "adverse test (held out)", "real clips"]
    assert rows["VSNC35Synth"]["videos"] == 2 and rows["VSNC35Synth"]["rendered"] == 1
    assert rows["VSNC35Synth"]["avg_frames"] == 15 and rows["VSNC35Synth"]["total_frames"] == 30
    assert rows["adverse test (held out)"]["conditions"] == "fog 1, night 1"
    assert rows["real clips"]["total_frames"] == 150 and rows["real clips"]["size"] == "320x180"
    assert datasets.dataset_statistics(tmp_path / "nothing") == []


def test_trajectory_figure_plots_the_plans_own_layers(tmp_path):
    _stabilized_clip(tmp_path, "a")  # klt + the paper's envelopes: the plan holds them
    layers = figures.transforms_layers(figures.read_transforms_csv(tmp_path / "stabilized" / "a" / "klt.transforms.csv"))
    assert set(layers) == {"raw", "upper", "lower", "average", "smooth"}
    fig = figures.trajectory_figure(layers, "t")
    assert figures.figure_png(fig)[:4] == b"\x89PNG"


def test_affine_tables_read_results_stored_with_the_old_condition_names():
    errors = {"klt": {"none": [1.0], "lowlight": [3.0], "noise": [2.0]}}
    results = {"real": {"title": "Real", "sources": 1, **affine_benchmark.summarize(errors)}}
    (bed,) = reports.affine_tables(json.loads(json.dumps(results)))
    assert bed["columns"] == ["method", "night", "noise", "normal", "mean"]
    (klt,) = bed["rows"]
    assert (klt["normal"], klt["night"], klt["noise"]) == (1.0, 3.0, 2.0)


def test_pick_clips_covers_conditions_first_and_pick_method():
    assert figures.pick_clips(ROWS, 2) == ["a", "b"]
    assert figures.pick_clips(ROWS, 5) == ["a", "b", "c"]
    assert figures.pick_method(["orb-ransac", "klt", "learned"]) == "learned"
    assert figures.pick_method(["vidstab", "grundmann-l1", "sift-ransac"]) == "sift-ransac"
    assert figures.pick_method(["vidstab"]) is None


def test_html_table_escapes_and_marks_best():
    rows = [{"method": "<a>", "distortion": 0.9}, {"method": "b", "distortion": 1.02}]
    out = reports.html_table(rows, ["method", "distortion"], best={"distortion": "one"})
    assert "&lt;a&gt;" in out and "<b>1.020</b>" in out


# --- the report asset, end to end ---------------------------------------------------------


def _stabilized_clip(storage, clip):
    from pipeline.evaluation.sample import write_shaky_clip
    from pipeline.stabilizer.driver import stabilize_video, write_transforms_csv

    folder = storage / "stabilized" / clip
    folder.mkdir(parents=True)
    write_shaky_clip(folder / "input.mp4", width=128, height=80, n_frames=16, seed=2)
    result = stabilize_video(folder / "input.mp4", folder / "klt.mp4", motion_method="klt")
    write_transforms_csv(folder / "klt.transforms.csv", result)


@pytest.mark.slow
def test_report_asset_materializes(tmp_path):
    from pipeline.definitions import build_definitions

    storage = tmp_path / "data"
    (storage / "metrics").mkdir(parents=True)
    (storage / "metrics" / "real_scores.json").write_text(json.dumps(ROWS))
    errors = {"klt": {"fog": [1.0]}, "learned-noflow": {"fog": [2.5]}}
    affine_benchmark.write_json(storage / "metrics" / "affine_accuracy.json",
                                {"synthetic": {"title": "Synthetic (1 video)", "sources": 1,
                                               **affine_benchmark.summarize(errors)}})
    _write_recipe(storage / "synthetic" / "tiny", "vsnc35-000", "normal", 10)
    _stabilized_clip(storage, "a")

    local = build_definitions(video_folder=tmp_path / "no_videos", storage_root=storage, profile="tiny")
    assets = {k.to_user_string(): a for a in local.assets for k in a.keys}
    result = dg.materialize([assets["report"]], resources={"storage": local.resources["storage"]},
                            instance=dg.DagsterInstance.ephemeral())
    assert result.success
    meta = result.asset_materializations_for_node("report")[0].metadata
    html_path = storage / "reports" / "report.html"
    assert meta["html"].value == str(html_path) and html_path.is_file()
    assert "zz-new" in meta["preview"].value and "VSNC35Synth" in meta["preview"].value
    html = html_path.read_text()
    for needle in ("Table 1", "Table 2", "Table 3", "Table 4", "Table 5", "learned-noflow",
                   "more data (VSNC35 + VSAC65)", "VSNC35Synth", "data:image/png;base64", "paper Table 2",
                   "No data here", "Empty tables", "make evaluate"):
        assert needle in html, needle
    assert reports.offline_html(html) == html  # no script or style sheet from the network (the browser test looks)
    tables = strict_loads((storage / "reports" / "report_tables.json").read_text())
    assert tables["methods"] == ["klt", "learned-vsac65", "zz-new"]
    # The kernel ran this interpreter (the venv's), whatever kernelspecs the machine has.
    import sys

    import nbformat

    nb = nbformat.read(storage / "reports" / "report.ipynb", as_version=4)
    printed = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert f"kernel: {sys.executable}" in printed


def test_affine_accuracy_asset_on_a_handmade_held_out_video(tmp_path):
    from pipeline.definitions import build_definitions
    from pipeline.evaluation.sample import write_shaky_clip

    storage = tmp_path / "data"
    vdir = _write_recipe(storage / "synthetic" / "tiny", "adverse_test-000", "fog", 12)
    clip = write_shaky_clip(vdir / "frames.mp4", width=160, height=96, n_frames=12, seed=4)
    np.savez(vdir / "gt_motion.npz", params=clip.pair_params)  # the exact motion of the rendered shake

    local = build_definitions(video_folder=tmp_path / "no_videos", storage_root=storage, profile="tiny")
    assets = {k.to_user_string(): a for a in local.assets for k in a.keys}
    config = {"ops": {"affine_accuracy": {"config": {"methods": ["klt", "no-such-method"], "real_clips": False}}}}
    result = dg.materialize([assets["affine_accuracy"]], resources={"storage": local.resources["storage"]},
                            run_config=config, instance=dg.DagsterInstance.ephemeral())
    assert result.success
    meta = result.asset_materializations_for_node("affine_accuracy")[0].metadata
    assert meta["synthetic_videos"].value == 1 and "no-such-method" in meta["skipped"].value
    data = score_tables.load_affine(storage / "metrics" / "affine_accuracy.json")
    assert data["synthetic"]["conditions"] == ["fog"]
    klt = data["synthetic"]["methods"]["klt"]
    assert klt["pairs"]["fog"] == 11 and klt["mean"] < 2.0  # KLT recovers a known shake within ~px


# ---------------------------------------------------------------- paper numbering, published values, strict JSON


def test_table2_has_the_papers_five_conditions_and_its_published_block(tmp_path):
    scores = tmp_path / "real_scores.json"
    scores.write_text(json.dumps(ROWS))
    tables = reports.report_tables(scores)
    assert tables["table2_conditions"] == ["fog", "night", "normal", "rain", "snow"]
    klt = {r["method"]: r for r in tables["table2"]["stability"]}["klt"]
    assert math.isnan(klt["snow"]) and klt["average"] == pytest.approx(0.75)  # mean of the conditions with clips
    assert set(tables["table2"]) >= {"stability", "distortion", "cropping", "success_rate", "stability_chained"}
    paper = tables["table2_paper"]
    assert set(paper) == {"stability", "distortion", "cropping", "success_rate"}
    ours = {r["method"]: r for r in paper["stability"]}["Ours (the paper's complete model)"]
    assert ours["average"] == 0.695 and ours["fog"] == 0.606
    assert all(r["source"].startswith("paper Table 2") for rows in paper.values() for r in rows)
    missing = [e for e in tables["empty"] if e["table"].startswith("Table 2 columns")]
    assert missing and "night, rain, snow" in missing[0]["table"]
    assert any(e["table"].startswith("Table 3") for e in tables["empty"]) and tables["table3"] is None


def test_published_tables_cite_their_table_and_row():
    from pipeline.reporting import paper_values

    assert {r["variant"]: r["stability"] for r in paper_values.table4()}["Complete Model"] == 0.695
    assert {r["method"]: r["average"] for r in paper_values.table5()}["Ours (the paper's f_tr + f_rs)"] == 6.14
    assert {r["dataset"]: r["total_frames"] for r in paper_values.table1()}["VSAC105Real"] == 77_477
    assert {r["method"]: r["distortion"] for r in paper_values.table3()}["Ours (the paper's complete model)"] == 0.933
    for n, rows in (("1", paper_values.table1()), ("3", paper_values.table3()), ("4", paper_values.table4()),
                    ("5", paper_values.table5())):
        assert all(r["source"].startswith(f"paper Table {n}") for r in rows)
    # every Table 4 column names one of our catalogue's methods
    from pipeline.core import catalogue
    assert all(r["method"] in catalogue.METHODS for r in paper_values.table4())


def test_ablation_rows_say_what_was_trained_on_what():
    rows = [_row("a", "fog", m, 0.5) for m in ("more-data", "l1-smoothing", "paper", "klt", "vidstab")]
    table = {r["method"]: r for r in score_tables.ablation_table(rows)}
    assert table["more-data"]["trained_on"] == "VSNC35Synth + VSAC65Synth"
    assert table["more-data"]["paper_column"] == "More Data"
    assert "FlowFitNet" in table["l1-smoothing"]["motion"] and table["l1-smoothing"]["smoothing"] == "l1"
    assert table["l1-smoothing"]["paper_column"] == "l1 Directed Smoothing"
    assert table["paper"]["trained_on"] == "VSNC35Synth" and table["paper"]["paper_column"] == "Complete Model"
    assert table["klt"]["trained_on"] == "–" and table["klt"]["paper_column"] == ""
    assert table["vidstab"]["smoothing"] == "its own"


def run_report(params, root):
    """The report notebook run with ``params``, written where a storage ``root`` keeps it."""
    out = Layout(root)
    return reports.run_notebook(REPORT_NOTEBOOK, params, ipynb_path=out.report_notebook, html_path=out.report_html)


def strict_dump_and_load(data, path):
    from pipeline.core.atomic import atomic_write_json

    atomic_write_json(path, data)
    return strict_loads(path.read_text())


def test_report_tables_json_is_strict_and_reads_nulls_back(tmp_path):
    rows = ROWS + [_row("d", "snow", "klt", float("nan"), valid=False, shake=float("inf"))]
    scores = tmp_path / "real_scores.json"
    strict_dump_and_load(rows, scores)  # as the assets write it: NaN and inf are null
    tables = reports.report_tables(scores, real_index=None)
    loaded = strict_dump_and_load(tables, Layout(tmp_path).report_tables)
    assert loaded["table2"]["stability"][0]["night"] is None
    # rows read back with nulls give the same tables as rows with NaN
    again = reports.report_tables(scores)
    assert strict_dump_and_load(again, tmp_path / "again.json") == loaded
    html = reports.html_table(loaded["table2"]["stability"], ["method", "night", "average"])
    assert "None" not in html and "–" in html


def _index(tmp_path, paths):
    index = tmp_path / "index.json"
    index.write_text(json.dumps([{"key": f"c{i}", "path": str(p), "condition": "normal", "width": 8, "height": 8,
                                  "frames": 10} for i, p in enumerate(paths)]))
    return index


def test_demo_clips_are_labelled_synthetic_sample_clips(tmp_path):
    from pipeline.core.layout import SAMPLE_VIDEOS

    sample = _index(tmp_path, sorted(SAMPLE_VIDEOS.glob("*.mp4")))
    assert datasets.clip_collection(sample)["label"] == datasets.SAMPLE_LABEL
    rows = datasets.dataset_statistics(None, sample)
    assert rows[-1]["dataset"] == "synthetic sample clips"
    real_dir = tmp_path / "real"
    real_dir.mkdir()
    (real_dir / "manifest.csv").write_text("file,condition,source\nx.mp4,rain,some archive\ny.mp4,normal,"
                                           "synthstab sample --seed 3\n")
    assert datasets.clip_collection(_index(tmp_path, [real_dir / "x.mp4"]))["label"] == datasets.REAL_LABEL
    assert datasets.is_sample_clip(real_dir / "y.mp4")
    mixed = datasets.clip_collection(_index(tmp_path, [real_dir / "x.mp4", real_dir / "y.mp4"]))
    assert mixed["label"] == "clips (1 real, 1 synthetic sample)" and mixed["synthetic"] == 1
    assert datasets.clip_collection(None)["label"] == "clips"


def test_empty_report_names_every_empty_table_and_its_command(tmp_path):
    from pipeline.core.layout import SAMPLE_VIDEOS

    index = _index(tmp_path, sorted(SAMPLE_VIDEOS.glob("*.mp4")))
    tables = reports.report_tables(None, real_index=index)
    assert tables["collection"]["label"] == "synthetic sample clips"
    empty = {e["table"]: e["command"] for e in tables["empty"]}
    assert set(empty) == {"Table 2 (metrics by condition)", "Table 4 (ablations)", "Table 5 (affine accuracy)",
                          "Table 1 (datasets), synthetic rows", "Held-out synthetic set", "Table 3 (Selfie Video)",
                          "Shake-vs-crop curve"}
    assert "make report AFFINE=1" in empty["Table 5 (affine accuracy)"]
    assert "synthstab crop-curve" in empty["Shake-vs-crop curve"] and "--json" in empty["Shake-vs-crop curve"]
    assert "make demo" in empty["Table 2 (metrics by condition)"]
    assert [r["kind"] for r in tables["table1"]] == ["clips"]
    assert "Empty tables" in reports.preview_markdown(tables)


# ---------------------------------------------------------------- missing values render as "–"


@pytest.mark.parametrize("value, text", [
    (None, "–"), (float("nan"), "–"), (float("inf"), "–"), (np.float32("nan"), "–"), (np.float64(0.5), "0.500"),
    (0.25, "0.250"), (3, "3"), (np.int64(7), "7"), (True, "yes"), (np.bool_(False), "no"), ("klt", "klt"),
])
def test_missing_values_are_an_en_dash_in_every_table(value, text):
    from pipeline.core import tables

    assert tables.format_cell(value) == text and reports._fmt(value) == text
    assert f"| {text} |" in tables.markdown_table([{"v": value}], ["v"])
    assert f"<td>{text}</td>" in reports.html_table([{"v": value}], ["v"])


def test_size_of_an_unreadable_clip_is_a_dash_not_none_x_none(tmp_path):
    # The real_videos index lists a clip that could not be read with width / height / frames null.
    index = tmp_path / "index.json"
    index.write_text(json.dumps([{"key": "x", "condition": "rain", "frames": 100, "width": 320, "height": 180},
                                 {"key": "bad", "condition": "fog", "frames": None, "width": None, "height": None,
                                  "error": "cannot read"}]))
    row = datasets.dataset_statistics(None, index)[0]
    assert row["size"] == "320x180, –" and row["videos"] == 2
    assert row["total_frames"] == 100 and row["avg_frames"] == 100  # the unreadable clip is no 0-frame clip
    index.write_text(json.dumps([{"key": "bad", "condition": "fog", "frames": None, "width": None, "height": None}]))
    row = datasets.dataset_statistics(None, index)[0]
    assert row["size"] == "–" and row["avg_frames"] is None
    html = reports.html_table([row], ["dataset", "avg_frames", "size"])
    assert "None" not in html and "<td>–</td>" in html


# ---------------------------------------------------------------- the shake-vs-crop curve


NAN = float("nan")


def _point(method, crop, used, shake, cropping, stability):
    return {"method": method, "crop": crop, "crop_used": used, "shake_px": shake, "cropping": cropping,
            "stability": stability, "valid": True}


# handmade points as crop_curve.crop_curve returns them (no clip is stabilized here)
CURVE_ROWS = [_point("ours", 1.0, 1.0, 3.0, 0.99, 0.7), _point("ours", 0.9, 0.9, 1.0, 0.9, 0.9),
              _point("ours", "auto", 0.93, 1.4, 0.93, 0.85), _point("vidstab", NAN, NAN, 1.2, 0.91, NAN)]


def _write_curve(path):
    from pipeline.evaluation import crop_curve

    return crop_curve.write_json(path, CURVE_ROWS, clip="04.mp4", motion="learned", frames=150)


def test_crop_curve_json_is_strict_and_reads_back(tmp_path):
    from pipeline.evaluation import crop_curve

    path = _write_curve(tmp_path / "crop_curve.json")
    raw = strict_loads(path.read_text())
    assert raw["rows"][3]["crop"] is None and raw["passes_below"] is True and raw["frames"] == 150
    back = crop_curve.read_json(path)
    assert back["clip"] == "04.mp4" and back["rows"][2]["crop"] == "auto"
    assert math.isnan(back["rows"][3]["crop"]) and math.isnan(back["rows"][3]["stability"])
    assert crop_curve.passes_below(back["rows"]) is True
    assert "| vidstab |  |  | 1.200 | 0.910 | yes |" in crop_curve.format_rows(back["rows"])
    (tmp_path / "other.json").write_text(json.dumps({"rows": []}))
    with pytest.raises(ValueError, match="not a crop curve"):
        crop_curve.read_json(tmp_path / "other.json")


def test_report_tables_carry_the_crop_curve_beside_the_scores(tmp_path):
    scores = tmp_path / "metrics" / "real_scores.json"
    scores.parent.mkdir()
    scores.write_text(json.dumps(ROWS))
    tables = reports.report_tables(scores)
    assert tables["crop_curve"] is None and any(e["table"] == "Shake-vs-crop curve" for e in tables["empty"])
    _write_curve(reports.crop_curve_beside(scores))  # metrics/crop_curve.json, where the layout puts it
    tables = reports.report_tables(scores)
    assert tables["crop_curve"]["clip"] == "04.mp4" and len(tables["crop_curve"]["rows"]) == 4
    assert not any(e["table"] == "Shake-vs-crop curve" for e in tables["empty"])
    strict_dump_and_load(tables, Layout(tmp_path).report_tables)  # NaN points are null in the report JSON
    assert figures.crop_curve_png(tables["crop_curve"])[:8] == b"\x89PNG\r\n\x1a\n"
    html = reports.html_table(tables["crop_curve"]["rows"], reports.CROP_CURVE_COLUMNS)
    assert "auto" in html and "<td>–</td>" in html and "nan" not in html.lower()
    # a broken file empties the section and says why; the report still renders
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    tables = reports.report_tables(scores, crop_curve_path=broken)
    assert tables["crop_curve"] is None and "cannot read the crop curve" in tables["crop_curve_error"]
    assert any("cannot read" in e["why"] for e in tables["empty"] if e["table"] == "Shake-vs-crop curve")


def test_notebook_parameters_name_the_crop_curve(tmp_path):
    params = reports.notebook_parameters(Layout(tmp_path), "tiny")
    assert params["crop_curve_path"] == str(tmp_path / "metrics" / "crop_curve.json")


@pytest.mark.slow
def test_report_plots_the_crop_curve_when_there_and_names_its_command_when_not(tmp_path):
    layout = Layout(tmp_path / "data")
    params = {k: str(v) for k, v in reports.notebook_parameters(layout, "tiny").items()}
    _, html = run_report(params, tmp_path / "without")
    text = html.read_text()
    assert "Residual shake against crop" in text and "synthstab crop-curve CLIP.mp4 --json" in text
    _write_curve(layout.metrics("crop_curve"))
    _, html = run_report(params, tmp_path / "with")
    text = html.read_text()
    section = text[text.index("Residual shake against crop"):text.index("Trajectories and frames")]
    assert "04.mp4" in section and "data:image/png;base64" in section and "vidstab" in section
    assert "Steadier than vid.stab" in section
