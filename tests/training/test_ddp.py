"""Multi-process training: torchrun, two CPU processes, gloo, tiny synthetic datasets.

``scripts/train_ddp.py`` only launches :func:`pipeline.training.loop.train_head` on every
rank; the torchrun runs (slow: most of their time is starting torch in three processes)
check what the distributed path of that loop adds: a loadable checkpoint, resuming on every
rank (bit-identical to an uninterrupted run on CPU) and head ``fit``. Without torchrun the
launcher is one plain ``train_head`` call (checked in-process).
"""

import dataclasses
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from pipeline.core.errors import SynthstabError
from pipeline.estimation.checkpoints import load_model
from pipeline.estimation.model import FlowFitNet, ModelConfig
from pipeline.evaluation.sample import make_shaky_frames
from pipeline.training.config import SCHEDULES
from pipeline.training.data import PairDataset, save_video_pairs, video_pairs_from_frames
from pipeline.training.loop import train_head

REPO = Path(__file__).resolve().parents[2]
TORCHRUN = Path(sys.executable).with_name("torchrun")

torchrun = pytest.mark.skipif(not TORCHRUN.exists() or not torch.distributed.is_available(),
                              reason="torchrun not available")

TINY_AFFINE = ["--conv-channels", "8", "8", "16", "16", "--hidden", "32", "16"]


def _caches(root: Path, *, full_frame: bool) -> list[str]:
    """Two clips' flow caches, laid out like ``flow_cache_synthetic``'s (``<video>/flow_cache[_full]``)."""
    dirs = []
    for seed in (5, 6):
        clip = make_shaky_frames(width=160, height=90, n_frames=13, seed=seed, shake_px=4.0)
        pairs = video_pairs_from_frames(clip.frames, clip.pair_params, size=32 if full_frame else 64,
                                        full_frame=full_frame)
        folder = root / f"clip{seed}" / ("flow_cache_full" if full_frame else "flow_cache")
        dirs.append(str(save_video_pairs(folder, pairs)))
    return dirs


def _torchrun(*args: str, profile: str = "tiny") -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "CUDA_VISIBLE_DEVICES": ""}  # gloo on CPU, even on a GPU box
    cmd = [str(TORCHRUN), "--standalone", "--nproc_per_node", "2", str(REPO / "scripts" / "train_ddp.py"),
           "--profile", profile, "--batch-size", "8", *args]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def crop_caches(tmp_path_factory):
    return _caches(tmp_path_factory.mktemp("synthetic"), full_frame=False)


@pytest.fixture(scope="module")
def two_epochs(crop_caches, tmp_path_factory):
    """An uninterrupted two-epoch run of head ``tr``: (checkpoint, torchrun's stdout)."""
    out = tmp_path_factory.mktemp("models") / "f_tr.pt"
    proc = _torchrun("--data", *crop_caches, "--head", "tr", "--epochs", "2", *TINY_AFFINE, "--out", str(out))
    return out, proc.stdout


def _weights_equal(a, b):
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.mark.slow  # a Dagster run, a cluster or subprocesses
@torchrun
def test_two_process_training_writes_a_loadable_checkpoint(two_epochs):
    out, stdout = two_epochs
    assert "epoch 1:" in stdout and "2 processes" in stdout
    model, head, ckpt = load_model(out)
    assert head == "tr" and ckpt["world_size"] == 2 and len(ckpt["history"]) == 2
    assert ckpt["n_train"] + ckpt["n_val"] == 16  # the tiny profile's max_pairs, split like train_head
    assert ckpt["train_config"]["batch_size"] == 8  # the global batch
    assert ckpt["data"]["videos"] == ["clip5", "clip6"]  # named by the video, not by the cache folder
    x = torch.zeros(1, 4, 64, 64)
    assert model(x).shape == (1, 2)


@pytest.mark.slow
@torchrun
def test_a_resumed_run_continues_from_its_last_epoch(crop_caches, two_epochs, tmp_path):
    out = tmp_path / "f_tr.pt"
    args = ("--data", *crop_caches, "--head", "tr", *TINY_AFFINE, "--out", str(out))
    _torchrun(*args, "--epochs", "1")
    first = torch.load(out, weights_only=True)
    assert first["epoch"] == 0
    proc = _torchrun(*args, "--epochs", "2")
    assert "resumed from a checkpoint of 1 epochs" in proc.stdout
    assert "epoch 1:" in proc.stdout and "epoch 0:" not in proc.stdout
    model, _, ckpt = load_model(out)
    assert [r["epoch"] for r in ckpt["history"]] == [0, 1] and ckpt["history"][0] == first["history"][0]
    uninterrupted, _, full = load_model(two_epochs[0])
    assert _weights_equal(model, uninterrupted)  # every rank restored weights, optimizer and its shard order
    assert ckpt["history"][1]["train_loss"] == full["history"][1]["train_loss"]


@pytest.mark.slow
@torchrun
def test_two_process_training_of_flowfitnet_on_full_frames(tmp_path):
    caches = _caches(tmp_path / "synthetic", full_frame=True)
    out = tmp_path / "f_fit.pt"
    # the default profile's FlowFitNet recipe (corner loss, mirrored pairs), one epoch of a tiny network
    proc = _torchrun("--data", *caches, "--head", "fit", "--epochs", "1", "--conv-channels", "4", "8", "8", "8",
                     "--iterations", "1", "--out", str(out), profile="default")
    assert "epoch 0:" in proc.stdout and "2 processes" in proc.stdout
    model, head, ckpt = load_model(out)
    assert head == "fit" and isinstance(model, FlowFitNet) and ckpt["world_size"] == 2
    assert ckpt["train_config"]["loss"] == "corner" and ckpt["train_config"]["hflip"]
    assert ckpt["data"]["shape"] == [32, 56]  # full frames, shorter side 32
    assert ckpt["history"][0]["val_loss"] is not None
    with torch.no_grad():
        assert model(torch.zeros(1, 4, 32, 56)).shape == (1, 4)


def _launcher():
    spec = importlib.util.spec_from_file_location("train_ddp", REPO / "scripts" / "train_ddp.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_launcher_without_torchrun_is_train_head(crop_caches, tmp_path, monkeypatch):
    """One process (no torchrun): the same weights as calling train_head; wrong cache folders are refused."""
    monkeypatch.delenv("RANK", raising=False)
    torch.set_num_threads(1)
    launcher = _launcher()
    out = tmp_path / "f_rs.pt"
    assert launcher.main(["--data", *crop_caches, "--head", "rs", "--profile", "tiny", "--epochs", "1",
                          "--device", "cpu", *TINY_AFFINE, "--out", str(out)]) == 0
    model, head, ckpt = load_model(out)
    assert head == "rs" and ckpt["world_size"] == 1
    config = dataclasses.replace(SCHEDULES["tiny"]["rs"], epochs=1)
    direct = train_head("rs", PairDataset(crop_caches), config, checkpoint_path=tmp_path / "direct.pt",
                        model_config=ModelConfig(input_size=64, conv_channels=(8, 8, 16, 16), hidden=(32, 16)),
                        progress=False)
    assert _weights_equal(model, direct.model)
    with pytest.raises(SynthstabError, match="full-frame caches"):
        launcher.main(["--data", *crop_caches, "--head", "fit", "--out", str(tmp_path / "f_fit.pt")])
