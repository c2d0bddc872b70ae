"""Training: data, overfitting, checkpoints (weights_only round trip), deterministic resume."""

import dataclasses

import numpy as np
import pytest
import torch

from pipeline.core.errors import SynthstabError
from pipeline.estimation.checkpoints import load_model
from pipeline.estimation.model import ModelConfig
from pipeline.evaluation.sample import make_shaky_frames
from pipeline.training.config import SCHEDULES, TrainConfig
from pipeline.estimation.network_input import fit_flow, network_flow
from pipeline.training.data import (
    PairDataset,
    build_flow_cache,
    load_video_pairs,
    save_video_pairs,
    split_indices,
    video_pairs_from_frames,
)
from pipeline.training.loop import train_head
from pipeline.training.plots import plot_history

torch.set_num_threads(1)  # tiny tensors on a shared CPU: more threads only add contention

TINY = ModelConfig(input_size=64, conv_channels=(8, 8, 16, 16), kernel_sizes=(3, 3, 3, 3), hidden=(32, 16),
                   dropout=0.0)


@pytest.fixture(scope="module")
def pairs():
    clip = make_shaky_frames(width=160, height=90, n_frames=13, seed=5, shake_px=4.0)
    return video_pairs_from_frames(clip.frames, clip.pair_params, size=64, name="clip5")


def test_profiles_follow_the_paper():
    tr, rs = SCHEDULES["paper"]["tr"], SCHEDULES["paper"]["rs"]
    assert (tr.epochs, tr.batch_size, tr.lr, tr.betas, tr.eps) == (65, 40, 1e-4, (0.9, 0.999), 1e-8)
    assert tr.lr_at(9) == 1e-4 and tr.lr_at(10) == 1e-5
    assert rs.epochs == 2 and rs.lr_at(1) == 1e-4
    assert set(SCHEDULES) == {"paper", "paper-cpu", "default", "tiny"}
    assert all(set(p) == {"tr", "rs", "all", "fit"} for p in SCHEDULES.values())


def test_dataset_items_skip_and_cache(pairs, tmp_path):
    params = pairs.params.copy()
    params[3] = np.nan  # a pair without ground truth
    vp = dataclasses.replace(pairs, params=params)
    ds = PairDataset([vp])
    assert len(ds) == len(params) - 1 and ds.n_skipped == 1 and 3 not in ds.index[:, 1]
    x, y = ds[0]
    assert x.shape == (4, 64, 64) and x.dtype == torch.float32 and y.shape == (4,)
    assert pairs.flows.dtype == np.float16 and pairs.flows.shape == (12, 2, 64, 64)
    # memory-mapped per-video cache gives the same items
    save_video_pairs(tmp_path / "v", vp)
    cached = PairDataset([tmp_path / "v"])
    assert isinstance(cached.videos[0].grays, np.memmap)
    torch.testing.assert_close(cached[5][0], ds[5][0])
    nf = PairDataset([load_video_pairs(tmp_path / "v", use_flow=False)], use_flow=False)
    assert nf[0][0].shape == (2, 64, 64) and nf.in_channels == 2


def test_cached_flows_are_the_estimators_flows(pairs, tmp_path):
    # the cache computes each frame's flow image once; the flows must be what the estimator
    # computes pair by pair at inference, rounded to float16
    g = pairs.grays
    for i in (0, len(g) - 2):
        np.testing.assert_array_equal(pairs.flows[i], network_flow(g[i], g[i + 1]).astype(np.float16))
    clip = make_shaky_frames(width=160, height=90, n_frames=5, seed=5, shake_px=4.0)
    full = video_pairs_from_frames(clip.frames, clip.pair_params, flowfit=True)
    np.testing.assert_array_equal(full.flows[1], fit_flow(full.grays[1], full.grays[2]).astype(np.float16))
    summary = build_flow_cache(clip.frames, clip.pair_params, tmp_path / "cache")
    flows = np.load(tmp_path / "cache" / "flows.npy").astype(np.float64)
    assert summary["mean_flow_px"] == pytest.approx(np.hypot(flows[:, 0], flows[:, 1]).mean(), rel=1e-6)
    assert summary["pairs"] == 4 and load_video_pairs(tmp_path / "cache").flows.dtype == np.float16


def test_split_is_a_per_video_tail_and_max_pairs_subsamples(pairs):
    ds = PairDataset([pairs, dataclasses.replace(pairs, name="again")])
    train, val = split_indices(ds, TrainConfig(val_fraction=0.25))
    assert len(train) + len(val) == 24 and len(val) == 6
    assert set(ds.index[val, 1]) == {9, 10, 11}  # the last quarter of each video
    train, val = split_indices(ds, TrainConfig(val_fraction=0.25, max_pairs=8))
    assert len(train) + len(val) == 8 and not set(train) & set(val)


def test_tiny_overfit_loss_falls(pairs, tmp_path):
    ds = PairDataset([pairs])
    config = TrainConfig(epochs=80, batch_size=8, lr=3e-3, max_pairs=8, val_fraction=0.0, device="cpu")
    result = train_head("tr", ds, config, model_config=TINY, checkpoint_path=tmp_path / "o.pt", progress=False)
    losses = [r["train_loss"] for r in result.history]
    assert len(losses) == 80 and result.n_train == 8
    assert np.mean(losses[-5:]) < 0.1 * np.mean(losses[:3]), losses[::10]


def _weights_equal(a, b):
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_checkpoint_round_trip(pairs, tmp_path):
    ds = PairDataset([pairs])
    path = tmp_path / "rs.pt"
    result = train_head("rs", ds, SCHEDULES["tiny"]["rs"], model_config=TINY, checkpoint_path=path,
                        data={"videos": ["clip5"], "flow": "dis"}, progress=False)
    raw = torch.load(path, map_location="cpu", weights_only=True)
    assert {"model", "optimizer", "epoch", "history", "model_config", "train_config", "data", "head"} <= set(raw)
    assert raw["epoch"] == 1 and raw["head"] == "rs" and raw["data"]["flow"] == "dis"
    model, head, meta = load_model(path)
    assert head == "rs" and "model" not in meta and len(meta["history"]) == 2
    assert _weights_equal(model, result.model)
    x = torch.stack([ds[i][0] for i in range(4)])
    with torch.no_grad():
        torch.testing.assert_close(model(x), result.model(x), rtol=0, atol=0)
    png = plot_history(meta["history"], title="rs")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_resume_after_interruption_matches_an_uninterrupted_run(pairs, tmp_path):
    ds = PairDataset([pairs])
    config = TrainConfig(epochs=2, batch_size=4, lr=1e-3, max_pairs=10, val_fraction=0.2, device="cpu", seed=7)
    mc = dataclasses.replace(TINY, dropout=0.3)  # dropout draws random numbers: they must replay too
    full = train_head("tr", ds, config, model_config=mc, checkpoint_path=tmp_path / "full.pt", progress=False)

    class Interrupt(Exception):
        pass

    def stop_after_first(record):
        if record["epoch"] == 0:
            raise Interrupt

    path = tmp_path / "cut.pt"
    with pytest.raises(Interrupt):
        train_head("tr", ds, config, model_config=mc, checkpoint_path=path, progress=False, on_epoch=stop_after_first)
    assert torch.load(path, weights_only=True)["epoch"] == 0
    resumed = train_head("tr", ds, config, model_config=mc, checkpoint_path=path, progress=False)
    assert resumed.resumed_from == 1 and resumed.epochs_run == 1
    assert [r["epoch"] for r in resumed.history] == [0, 1]
    assert _weights_equal(resumed.model, full.model)
    assert resumed.history[1]["train_loss"] == full.history[1]["train_loss"]
    again = train_head("tr", ds, config, model_config=mc, checkpoint_path=path, progress=False)
    assert again.epochs_run == 0 and _weights_equal(again.model, full.model)
    with pytest.raises(SynthstabError, match="different training configuration"):
        train_head("tr", ds, dataclasses.replace(config, lr=5e-4), model_config=mc, checkpoint_path=path,
                   progress=False)
    with pytest.raises(SynthstabError, match="different head"):
        train_head("rs", ds, config, model_config=mc, checkpoint_path=path, progress=False)


def test_load_model_errors_are_one_line(pairs, tmp_path):
    with pytest.raises(SynthstabError, match="not found"):
        load_model(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"definitely not a checkpoint")
    with pytest.raises(SynthstabError, match="cannot read") as err:
        load_model(bad)
    assert "\n" not in str(err.value)
    torch.save({"weights": torch.zeros(3)}, tmp_path / "foreign.pt")
    with pytest.raises(SynthstabError, match="not a synthstab model checkpoint"):
        load_model(tmp_path / "foreign.pt")
    path = tmp_path / "tr.pt"
    train_head("tr", PairDataset([pairs]), dataclasses.replace(SCHEDULES["tiny"]["tr"], epochs=1), model_config=TINY,
               checkpoint_path=path, progress=False)
    ckpt = torch.load(path, weights_only=True)
    ckpt["model_config"]["conv_channels"] = [4, 4, 4, 4]
    torch.save(ckpt, path)
    with pytest.raises(SynthstabError, match="does not match") as err:
        load_model(path)
    assert "\n" not in str(err.value)


def test_train_head_checks_the_model_against_the_data(pairs, tmp_path):
    ds = PairDataset([pairs], use_flow=False)
    with pytest.raises(ValueError, match="in_channels"):
        train_head("tr", ds, SCHEDULES["tiny"]["tr"], model_config=TINY, checkpoint_path=tmp_path / "x.pt")
    with pytest.raises(ValueError, match="out_features"):
        train_head("all", PairDataset([pairs]), SCHEDULES["tiny"]["all"], model_config=TINY,
                   checkpoint_path=tmp_path / "x.pt")


def test_exported_weights_load_and_match(tmp_path):
    from pipeline.estimation.checkpoints import export_weights

    videos = [video_pairs_from_frames(make_shaky_frames(width=96, height=64, n_frames=6, seed=4).frames,
                                      make_shaky_frames(width=96, height=64, n_frames=6, seed=4).pair_params,
                                      size=32)]
    dataset = PairDataset(videos)
    cfg = SCHEDULES["tiny"]["tr"]
    mc = ModelConfig(input_size=32)
    ckpt = tmp_path / "f_tr.pt"
    train_head("tr", dataset, cfg, model_config=mc, checkpoint_path=ckpt, progress=False)
    slim = export_weights(ckpt, tmp_path / "ship" / "f_tr.pt")
    assert slim.stat().st_size < ckpt.stat().st_size
    a, head, _ = load_model(ckpt)
    b, head_b, meta = load_model(slim)
    x = dataset[0][0][None]
    assert head == head_b == "tr" and meta["exported_from"] == "f_tr.pt"
    assert torch.equal(a(x), b(x))
