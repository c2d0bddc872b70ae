"""The paper's five claims: verdicts on handmade tables, and the report section that shows them."""

import json
import math

import pytest

from pipeline.core.layout import Layout
from pipeline.evaluation import affine_benchmark
from pipeline.reporting import claims, paper_values, reports

NAN = float("nan")
IDS = ["features", "best_average", "more_data", "no_flow", "single"]


def by_id(result):
    return {c["id"]: c for c in result["claims"]}


def affine_bed(title, conditions, errors):
    """A Table 5 bed as :func:`pipeline.reporting.score_tables.affine_tables` returns it: ``errors[method] = per-condition px``."""
    rows = []
    for method, values in errors.items():
        row = {"method": method, **dict(zip(conditions, values))}
        finite = [v for v in values if not math.isnan(v)]
        row["mean"] = sum(finite) / len(finite) if finite else NAN
        rows.append(row)
    return {"bed": title, "title": title, "columns": ["method", *conditions, "mean"], "rows": rows}


# docs/benchmarks.md, the default profile's Table 5 (held-out synthetic adverse set and real frames)
SYNTHETIC_T5 = affine_bed("Synthetic held-out adverse test set (8 videos)", ["fog", "night", "rain", "snow"], {
    "klt": [1.50, 1.39, 1.42, 1.53], "orb-magsac": [1.00, 1.23, 4.71, 1.36], "sift-magsac": [1.16, 1.37, 9.07, 1.29],
    "learned": [0.40, 0.73, 0.74, 1.01], "learned-paper": [2.71, 1.77, 3.32, 5.51],
    "learned-single": [2.22, 1.58, 2.92, 3.91], "learned-noflow": [5.02, 4.15, 6.01, 7.01],
    "learned-vsac65": [1.13, 1.17, 2.22, 1.62]})
REAL_T5 = affine_bed("Real frames + known similarity (9 clips)", ["fog", "lowlight", "noise", "none", "rain"], {
    "klt": [0.03, 0.05, 0.03, 0.03, 0.20], "sift-lmeds": [0.03, 0.70, 0.08, 0.02, 0.04],
    "learned": [0.14, 0.56, 0.31, 0.12, 0.13], "learned-paper": [5.59, 6.38, 4.80, 4.75, 4.51],
    "learned-single": [5.71, 5.39, 4.81, 4.76, 4.59], "learned-noflow": [11.09, 12.11, 11.48, 11.46, 10.81],
    "learned-vsac65": [4.05, 4.06, 3.79, 3.70, 3.71]})


def test_default_profile_table5_refutes_three_claims_and_reproduces_no_flow():
    result = claims.paper_claims({"table5": [SYNTHETIC_T5, REAL_T5]}, profile="default")
    c = by_id(result)
    assert list(c) == IDS
    assert {k: v["status"] for k, v in c.items()} == {
        "features": "refuted", "best_average": "not measured", "more_data": "refuted", "no_flow": "reproduced",
        "single": "refuted"}
    # claim 1 names both beds, the adverse conditions only (not "none"), and the best feature method
    features = c["features"]
    assert [m["values"]["conditions"] for m in features["measurements"]] == [
        ["fog", "night", "rain", "snow"], ["fog", "lowlight", "noise", "rain"]]
    synthetic = features["measurements"][0]["values"]
    assert synthetic["best_feature"] == "klt" and synthetic["learned-paper"] == pytest.approx(3.3275)
    assert "Synthetic held-out adverse test set" in features["verdict"] and "Real frames" in features["verdict"]
    assert "FlowFitNet" in features["ours"] and "not judged" in features["ours"]
    # what is missing says how to get it; the paper's numbers cite its tables
    assert c["best_average"]["verdict"] == f"not measured (run {claims.COMMANDS['real']})"
    assert "Table 5" in features["paper"] and "6.14" in features["paper"] and "9.85" in features["paper"]
    assert "0.690 vs 0.695" in c["more_data"]["paper"]
    assert all(x["paper_source"].startswith("paper Table") for x in result["claims"])
    # the scale says what profile the numbers come from, and that it is not the paper's
    assert result["scale"]["profile"] == "default" and "3 %" in result["scale"]["data"]
    assert "SYNTHSTAB_PROFILE=paper" in c["more_data"]["scale"]
    assert any("DIS" in d and "FlowNet2" in d for d in result["deviations"])


def paper_tables():
    """The paper's own published numbers as our tables (Table 2 blocks, Table 4 rows, Table 5 bed)."""
    ours = "Ours (the paper's complete model)"
    table2 = {metric: [{**{k: v for k, v in r.items() if k != "source"},
                        "method": "paper" if r["method"] == ours else r["method"]} for r in rows]
              for metric, rows in paper_values.table2().items()}
    table4 = [{"method": r["method"], **{m: r[m] for m in paper_values.TABLE2_METRICS}} for r in paper_values.table4()]
    t5 = [r for r in paper_values.table5() if r["estimator"]]
    bed = {"bed": "paper", "title": "CA-Unsupervised", "columns": ["method", *paper_values.TABLE5_COLUMNS, "mean"],
           "rows": [{"method": r["estimator"], **{c: r[c] for c in paper_values.TABLE5_COLUMNS}, "mean": r["average"]}
                    for r in t5]}
    return {"table2": table2, "table4": table4, "table5": [bed], "conditions": list(paper_values.TABLE2_CONDITIONS),
            "collection": {"label": "VSAC105Real"}}


def test_the_rules_reproduce_every_claim_on_the_papers_own_numbers():
    result = claims.paper_claims(paper_tables(), profile="paper")
    c = by_id(result)
    assert {k: v["status"] for k, v in c.items()} == dict.fromkeys(IDS, "reproduced")
    assert c["best_average"]["verdict"] == "reproduced"
    # measured on what there is; the held-out synthetic set is listed as missing with its command
    assert [m["table"] for m in c["best_average"]["measurements"]] == ["Table 2"]
    assert any(m["command"] == claims.COMMANDS["synthetic"] for m in c["best_average"]["missing"])
    assert "VSAC105Real" in c["best_average"]["ours"]
    assert "Not the paper's scale" not in result["scale"]["text"] and "65 epochs" in result["scale"]["training"]


def test_nothing_measured_names_a_command_for_every_claim():
    result = claims.paper_claims({})
    for c in result["claims"]:
        assert c["status"] == "not measured" and c["verdict"].startswith("not measured (run ")
        assert c["ours"] == "–" and c["missing"] and all(m["command"] for m in c["missing"])
    assert by_id(result)["features"]["verdict"] == f"not measured (run {claims.COMMANDS['table5']})"
    assert result["scale"]["profile"] is None and "not known" in result["scale"]["text"]


def test_a_missing_estimator_asks_for_its_training():
    bed = affine_bed("Synthetic", ["fog"], {"klt": [1.0], "learned-vsac65": [0.5]})
    c = by_id(claims.paper_claims({"table5": [bed]}))
    assert c["features"]["verdict"] == "not measured (run make train MODELS=f_tr,f_rs, then make report AFFINE=1)"
    assert c["more_data"]["status"] == "not measured"
    # no feature baseline on the bed: the default methods of affine_accuracy have them
    bed = affine_bed("Synthetic", ["fog"], {"learned-paper": [1.0]})
    assert by_id(claims.paper_claims({"table5": [bed]}))["features"]["verdict"] == (
        f"not measured (run {claims.COMMANDS['table5_features']})")
    # only clean pairs: nothing adverse to judge claim 1 on
    bed = affine_bed("Real", ["none"], {"learned-paper": [1.0], "klt": [2.0]})
    assert by_id(claims.paper_claims({"table5": [bed]}))["features"]["status"] == "not measured"


def test_ties_within_the_tolerance_favour_more_data_and_refute_no_flow():
    c = 0.700
    tie = c + claims.SCORE_TOL / 2
    rows = [{"method": "paper", "stability": c}, {"method": "more-data", "stability": tie},
            {"method": "no-flow", "stability": tie}, {"method": "learned-single", "stability": c - 0.1}]
    result = by_id(claims.paper_claims({"table4": rows}))
    assert result["more_data"]["status"] == "reproduced"  # not better beyond the tolerance: does not help
    assert result["no_flow"]["status"] == "refuted"       # not worse beyond it: does not hurt
    assert result["single"]["status"] == "reproduced"     # a bare estimator name is found as well
    helps = [*rows[:1], {"method": "more-data", "stability": c + 2 * claims.SCORE_TOL}]
    assert by_id(claims.paper_claims({"table4": helps}))["more_data"]["status"] == "refuted"


def _block(values):
    """One Table 2 block: ``values[method] = (fog, normal)``; average = their mean."""
    return [{"method": m, "fog": f, "normal": n, "average": (f + n) / 2} for m, (f, n) in values.items()]


def test_best_average_is_refuted_by_a_better_competitor_not_by_an_ablation():
    blocks = {m: _block({"paper": (0.6, 0.8), "klt": (0.5, 0.7), "more-data": (0.9, 0.9)})
              for m in ("stability", "cropping", "success_rate")}
    blocks["distortion"] = _block({"paper": (0.95, 0.97), "klt": (0.9, 0.9)})
    tables = {"table2": blocks, "conditions": ["fog", "normal"], "collection": {"label": "real clips"}}
    c = by_id(claims.paper_claims(tables))["best_average"]
    assert c["status"] == "reproduced"  # more-data is judged in claim 3, not here
    assert "best on 4 of 4" in c["ours"]
    blocks["stability"] = _block({"paper": (0.6, 0.8), "klt": (0.7, 0.9)})
    c = by_id(claims.paper_claims(tables))["best_average"]
    assert c["status"] == "refuted" and c["verdict"] == "refuted (Table 2, real clips)"
    assert c["measurements"][0]["values"]["stability"]["best_other"] == "klt"
    # distortion: closest to 1 wins (1.05 is better than 0.9)
    blocks["stability"] = _block({"paper": (0.6, 0.8), "klt": (0.5, 0.7)})
    blocks["distortion"] = _block({"paper": (0.9, 0.9), "klt": (1.05, 1.05)})
    assert by_id(claims.paper_claims(tables))["best_average"]["status"] == "refuted"
    # only normal clips: the claim is about adverse conditions too
    normal_only = {m: [{"method": r["method"], "normal": r["normal"], "average": r["normal"]} for r in b]
                   for m, b in blocks.items()}
    c = by_id(claims.paper_claims({"table2": normal_only}))["best_average"]
    assert c["status"] == "not measured" and "manifest.csv" in c["verdict"]


def test_training_schedules_in_the_scale_match_the_training_profiles():
    from pipeline.training.config import SCHEDULES

    def lr(x):
        return f"{x:.0e}".replace("e-0", "e-")  # 1e-3

    default, paper = SCHEDULES["default"]["tr"], SCHEDULES["paper"]
    assert all(SCHEDULES["default"][h] == default for h in ("rs", "all"))
    text = claims.TRAINING["default"]
    assert f"{default.epochs} epochs" in text and f"epoch {default.lr_drop_epoch}" in text
    assert f"Adam {lr(default.lr)} dropping to {lr(default.lr_after_drop)}" in text
    assert f"{default.max_pairs} pairs" in text and f"batch {default.batch_size}" in text
    text = claims.TRAINING["paper"]
    assert f"Adam {lr(paper['tr'].lr)}" in text and f"with {lr(paper['tr'].lr_after_drop)}" in text
    assert f"f_tr {paper['tr'].epochs} epochs" in text and f"after epoch {paper['tr'].lr_drop_epoch}" in text
    assert f"f_rs {paper['rs'].epochs} epochs" in text and f"batch {paper['tr'].batch_size}" in text


def _row(clip, condition, method, stability):
    return {"clip": clip, "condition": condition, "method": method, "valid": True, "stability": stability,
            "distortion": 0.99, "cropping": 0.85, "residual_shake_px": 1.0}


def strict_dump_and_load(data, path):
    """Written as the report writes it (NaN is null), read back refusing NaN."""
    from pipeline.core.atomic import atomic_write_json

    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")

    atomic_write_json(path, data)
    return json.loads(path.read_text(), parse_constant=refuse)


def test_report_tables_carry_the_claims_through_strict_json(tmp_path):
    metrics = tmp_path / "metrics"
    metrics.mkdir()
    rows = [_row(clip, cond, m, s) for clip, cond in (("a", "fog"), ("b", "normal"))
            for m, s in (("paper", 0.7), ("learned-vsac65", 0.8), ("klt", 0.6), ("no-flow", 0.5))]
    (metrics / "real_scores.json").write_text(json.dumps(rows))
    errors = {"klt": {"fog": [1.0]}, "learned-paper": {"fog": [2.0]}, "learned-vsac65": {"fog": [1.0]}}
    affine_benchmark.write_json(metrics / "affine_accuracy.json",
                                {"synthetic": {"title": "Synthetic (1 video)", "sources": 1,
                                               **affine_benchmark.summarize(errors)}})
    root = tmp_path / "synthetic" / "default"
    root.mkdir(parents=True)
    tables = reports.report_tables(metrics / "real_scores.json", metrics / "affine_accuracy.json", root)
    c = by_id(tables["claims"])
    assert c["features"]["status"] == "refuted" and c["more_data"]["status"] == "refuted"
    assert c["no_flow"]["status"] == "reproduced"  # Table 4 only: no-flow was not in Table 5
    assert any("learned-noflow" in m["what"] for m in c["no_flow"]["missing"])
    assert tables["claims"]["scale"]["profile"] == "default"
    assert "synthetic/default" in tables["claims"]["scale"]["text"]
    assert "The paper's claims" in reports.preview_markdown(tables)
    loaded = strict_dump_and_load(tables, Layout(tmp_path).report_tables)
    # the claims computed again from the read-back tables (nulls for NaN) are the same
    again = claims.paper_claims(loaded, profile="default", profile_known_from=tables["claims"]["scale"]["known_from"])
    assert strict_dump_and_load(again, tmp_path / "again.json") == loaded["claims"]
    html = reports.html_table(claims.claims_rows(loaded["claims"]), claims.CLAIM_COLUMNS)
    assert "refuted" in html and "None" not in html
    assert reports.profile_of(tmp_path / "synthetic" / "nope") is None and reports.profile_of(None) is None


@pytest.mark.slow
def test_report_shows_the_claims_with_and_without_inputs(tmp_path):
    from tests.reporting.test_reports import run_report

    layout = Layout(tmp_path / "data")
    params = {k: str(v) for k, v in reports.notebook_parameters(layout, "default").items()}
    _, html = run_report(params, tmp_path / "without")
    text = html.read_text()
    section = text[text.index("The paper's claims"):text.index("Table 1 — datasets")]
    assert section.count("not measured (run ") >= 5 and "make report AFFINE=1" in section
    assert "Rules and missing measurements" in section and "FlowNet2" in section
    affine_benchmark.write_json(layout.metrics("affine_accuracy"),
                                {"synthetic": {"title": "Synthetic (1 video)", "sources": 1,
                                               **affine_benchmark.summarize({"klt": {"fog": [1.0]},
                                                                             "learned-paper": {"fog": [2.0]}})}})
    _, html = run_report(params, tmp_path / "with")
    text = html.read_text()
    section = text[text.index("The paper's claims"):text.index("Table 1 — datasets")]
    assert "refuted (Table 5, Synthetic (1 video))" in section and "f_tr + f_rs 2.00 px" in section
    assert "Silver profile <code>default</code>" in section or "Silver profile `default`" in section


def test_claim_one_also_reads_table2_stability_on_the_adverse_clips_against_sift_and_klt():
    blocks = {"stability": _block({"paper": (0.62, 0.7), "sift-affine": (0.5, 0.9), "klt": (0.55, 0.95),
                                   "grundmann-l1": (0.9, 0.9)})}  # another smoothing: not the paper's SIFT column
    tables = {"table2": blocks, "collection": {"label": "real clips"}}
    c = by_id(claims.paper_claims(tables))["features"]
    assert c["status"] == "reproduced"  # fog only: normal clips do not count
    (m,) = c["measurements"]
    assert m["values"]["conditions"] == ["fog"] and m["values"]["best_feature"] == "klt"
    assert "complete model 0.620 vs the best feature method klt 0.550" in c["ours"]
    blocks["stability"] = _block({"paper": (0.6, 0.7), "klt": (0.595, 0.9)})  # a tie is no win
    assert by_id(claims.paper_claims(tables))["features"]["verdict"] == "refuted (Table 2, real clips)"


def test_the_scale_prefers_the_profile_the_affine_results_record(tmp_path):
    bed = {"title": "Synthetic", "conditions": ["fog"], "methods": {}}
    assert reports.claims_profile({"synthetic": {**bed, "profile": "paper"}}, tmp_path / "synthetic" / "default") == (
        "paper", "recorded in metrics/affine_accuracy.json")
    profile, known = reports.claims_profile({"synthetic": bed}, tmp_path / "synthetic" / "default")
    assert profile == "default" and "synthetic/default" in known
    mixed = {"synthetic": {**bed, "profile": "paper"}, "real": {**bed, "profile": "default"}}
    assert reports.claims_profile(mixed, None) == (None, "")


def test_the_scale_names_the_schedule_the_paper_networks_were_trained_with():
    bed = {"title": "Synthetic", "conditions": ["fog"], "methods": {}, "profile": "paper"}
    recorded = {"synthetic": {**bed, "schedules": {"learned-paper": "paper-cpu", "learned": "paper-cpu"}},
                "real": {**bed, "schedules": {"learned-paper": "paper-cpu"}}}
    assert reports.claims_schedule(recorded) == "paper-cpu"
    assert reports.claims_schedule({"synthetic": bed}) is None
    scale = claims.scale_of("paper", schedule="paper-cpu")
    assert "paper-cpu" in scale["training"] and "3 epochs instead of 65" in scale["training"]
    assert claims.scale_of("paper")["training"] == claims.TRAINING["paper"]
    assert claims.paper_claims({}, profile="paper", schedule="paper-cpu")["scale"]["training"] == scale["training"]


def test_without_affine_results_the_schedule_comes_from_the_finished_checkpoints(tmp_path):
    # The evaluation loads models/<profile>/ when its checkpoints are finished: the scale must
    # name their schedule, not assume the profile's own (paper-cpu is not the paper's).
    import shutil

    import torch

    from pipeline.core.layout import SHIPPED_WEIGHTS

    bed = {"synthetic": {"title": "Synthetic", "conditions": ["fog"], "methods": {}}}
    folder = tmp_path / "models" / "paper"
    assert reports.claims_schedule(bed, folder) is None  # no folder
    folder.mkdir(parents=True)
    for name in ("f_tr.pt", "f_rs.pt"):
        shutil.copy(SHIPPED_WEIGHTS / name, folder / name)
    assert reports.claims_schedule(bed, folder) == "default"  # the shipped ones' schedule
    assert reports.claims_schedule(None, folder) == "default"
    ckpt = torch.load(folder / "f_rs.pt", map_location="cpu", weights_only=True)
    ckpt["epoch"] = 0  # one of its 20 epochs: still training, the evaluation used other weights
    torch.save(ckpt, folder / "f_rs.pt")
    assert reports.claims_schedule(bed, folder) is None
