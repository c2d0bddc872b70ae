"""The flow-accuracy beds: exact flow for real frames moved by a known warp, tables per condition."""

import cv2
import numpy as np
import pytest

from pipeline.evaluation import flow_accuracy
from pipeline.evaluation.sample import write_shaky_clip


@pytest.fixture(scope="module")
def real_pairs(tmp_path_factory):
    clip = tmp_path_factory.mktemp("flowacc") / "clip.mp4"
    write_shaky_clip(clip, width=192, height=108, n_frames=41, seed=3)
    return list(flow_accuracy.real_flow_pairs([clip], pairs_per_clip=2, conditions=("normal", "lens-drops")))


def test_real_pairs_carry_the_exact_flow_of_their_warp(real_pairs):
    assert [c for c, *_ in real_pairs] == ["normal", "lens-drops"] * 2
    for condition, g0, g1, flow in real_pairs:
        assert g0.shape == g1.shape == (256, 455) and g0.dtype == np.uint8 and flow.shape == (2, 256, 455)
        assert 0.8 < np.isfinite(flow[0]).mean() < 1.0     # what leaves the frame has no flow
        if condition != "normal":
            continue
        # frame i+1 sampled at p + flow(p) is frame i (inside the frame, away from its edge)
        ys, xs = np.mgrid[0:256, 0:455].astype(np.float32)
        back = cv2.remap(g1, xs + np.nan_to_num(flow[0]), ys + np.nan_to_num(flow[1]), cv2.INTER_LINEAR)
        inner = np.isfinite(flow[0]) & (xs > 8) & (xs < 446) & (ys > 8) & (ys < 247)
        assert np.abs(back.astype(float) - g0)[inner].mean() < 2.0


def test_tables_score_each_method_per_condition(real_pairs):
    errors = flow_accuracy.evaluate(real_pairs, ("dis", "dis-ultrafast"))
    assert set(errors) == {"dis", "dis-ultrafast"} and set(errors["dis"]) == {"normal", "lens-drops"}
    assert np.mean(errors["dis"]["normal"]) < 0.5        # a textured pair, a small warp: DIS is right
    summary = flow_accuracy.summarize(errors)
    assert summary["pairs"] == {"normal": 2, "lens-drops": 2}
    table = flow_accuracy.format_table(errors)
    assert table.splitlines()[0].startswith("| EPE") and "lens-drops" in table.splitlines()[0]
    with pytest.raises(ValueError, match="unknown flow method"):
        flow_accuracy.evaluate(real_pairs, ("raft",))


def test_held_out_recipes_never_share_a_seed_with_training():
    from pipeline.silver import datasets

    profile = datasets.PROFILES["tiny"]
    held = flow_accuracy.held_out_recipes(profile)
    train = {datasets.recipe_for(k, profile).seed for d in ("vsnc35", "vsac65") for k in datasets.dataset_keys(d, profile)}
    assert {r.seed for r in held}.isdisjoint(train)
    assert [r.condition for r in held][-2:] == ["normal", "normal"]


def test_the_shipped_flow_network_recovers_a_known_warp(real_pairs):
    """assets/models/f_flow.pt, through the flow method registry: sub-pixel on a clean pair,
    and no worse than DIS under drops on the lens (measured 0.6 and 0.83x DIS on the real clips)."""
    errors = flow_accuracy.evaluate(real_pairs, ("silverflow", "dis"))
    assert np.mean(errors["silverflow"]["normal"]) < 1.0
    assert np.mean(errors["silverflow"]["lens-drops"]) < 1.25 * np.mean(errors["dis"]["lens-drops"])


def test_the_command_refuses_bad_options_in_one_line(capsys, tmp_path):
    from pipeline.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["flow-accuracy", "--methods", "raft", "--no-synthetic"])
    assert exit_.value.code == 2 and "invalid choice: 'raft'" in capsys.readouterr().err
    assert main(["flow-accuracy", "--no-synthetic", "--pairs-per-clip", "0"]) == 2
    assert "nothing to evaluate" in capsys.readouterr().err
    assert main(["flow-accuracy", "--no-synthetic", "--per-video", "0"]) == 2
