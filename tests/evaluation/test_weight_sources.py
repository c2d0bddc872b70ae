"""Which weights the learned estimators load: trained (finished) under the storage root, else shipped."""

from __future__ import annotations

import os
import shutil

import pytest

from pipeline.core.layout import SHIPPED_WEIGHTS
from pipeline.evaluation import weight_sources as ws


def _ship(folder, *files):
    folder.mkdir(parents=True, exist_ok=True)
    for name in files:
        shutil.copy(SHIPPED_WEIGHTS / name, folder / name)
    return folder


def test_nothing_trained_uses_the_shipped_weights(tmp_path):
    choice = ws.choose("learned", trained_folder=tmp_path / "models" / "default")
    assert choice.source == ws.SHIPPED and choice.folder == SHIPPED_WEIGHTS and not choice.error
    assert "not trained" in choice.note
    assert choice.files == [SHIPPED_WEIGHTS / "f_fit.npz"]  # the numpy export, as the factory loads it
    row = ws.describe(choice)[0]
    assert row["source"] == "shipped" and row["path"].endswith("f_fit.npz")
    assert row["sha256"] == ws.sha256_prefix(SHIPPED_WEIGHTS / "f_fit.npz") and len(row["sha256"]) == ws.SHA_PREFIX


def test_a_finished_training_is_used(tmp_path):
    trained = _ship(tmp_path, "f_fit.pt", "f_fit.npz")
    os.utime(trained / "f_fit.pt", (1_000, 1_000))  # the export follows the checkpoint
    choice = ws.choose("learned", trained_folder=trained)
    assert (choice.source, choice.folder, choice.note) == (ws.TRAINED, trained, "")
    assert ws.describe(choice)[0]["path"] == str(trained / "f_fit.npz")


def test_a_training_under_way_is_passed_over(tmp_path):
    trained = _ship(tmp_path, "f_fit.pt", "f_fit.npz")
    os.utime(trained / "f_fit.npz", (1_000, 1_000))  # .pt written after the export: a new epoch
    choice = ws.choose("learned", trained_folder=trained)
    assert choice.source == ws.SHIPPED and "older than" in choice.note


def test_an_estimator_takes_all_its_checkpoints_from_one_place(tmp_path):
    trained = _ship(tmp_path, "f_tr.pt")  # f_rs not trained: the paper's pair stays shipped
    choice = ws.choose("learned-paper", trained_folder=trained)
    assert choice.source == ws.SHIPPED and "f_rs.pt" in choice.note
    assert choice.files == [SHIPPED_WEIGHTS / "f_tr.pt", SHIPPED_WEIGHTS / "f_rs.pt"]
    _ship(tmp_path, "f_rs.pt")
    assert ws.choose("learned-paper", trained_folder=trained).source == ws.TRAINED


def test_an_unfinished_torch_checkpoint_is_passed_over(tmp_path):
    torch = pytest.importorskip("torch")
    trained = _ship(tmp_path, "f_single.pt")
    ckpt = torch.load(trained / "f_single.pt", weights_only=True)
    ckpt["epoch"] = 4
    torch.save(ckpt, trained / "f_single.pt")
    choice = ws.choose("learned-single", trained_folder=trained)
    assert choice.source == ws.SHIPPED and "5 of 20 epochs" in choice.note


def test_the_declared_sources(tmp_path):
    trained = _ship(tmp_path / "t", "f_fit.pt", "f_fit.npz")
    os.utime(trained / "f_fit.pt", (1_000, 1_000))
    assert ws.choose("learned", trained_folder=trained, source=ws.SHIPPED).folder == SHIPPED_WEIGHTS
    assert ws.choose("learned", trained_folder=trained, source=ws.TRAINED).source == ws.TRAINED
    missing = ws.choose("learned", trained_folder=tmp_path / "none", source=ws.TRAINED)
    assert missing.error and "not trained" in missing.error
    explicit = ws.choose("learned", trained_folder=trained, folder=tmp_path / "mine")
    assert (explicit.source, explicit.folder) == (ws.FOLDER, tmp_path / "mine")
    with pytest.raises(ValueError, match="weights source"):
        ws.choose("learned", trained_folder=trained, source="latest")
    with pytest.raises(ValueError, match="not a learned"):
        ws.choose("klt", trained_folder=trained)


def test_the_training_schedule_is_read_from_the_checkpoints(tmp_path):
    import torch

    assert ws.training_schedule("learned-paper", SHIPPED_WEIGHTS) == "default"
    assert ws.training_schedule("learned-paper", tmp_path) is None  # nothing there
    folder = _ship(tmp_path / "mixed", "f_tr.pt", "f_rs.pt")
    ckpt = torch.load(folder / "f_rs.pt", map_location="cpu", weights_only=True)
    ckpt["train_config"]["epochs"] = 2
    ckpt["train_config"]["lr_drop_epoch"] = 1
    ckpt["train_config"]["max_pairs"] = 35 * 399
    ckpt["train_config"]["val_fraction"] = 0.05
    torch.save(ckpt, folder / "f_rs.pt")   # now f_rs is paper-cpu's, f_tr still default's
    assert ws.training_schedule("learned-paper", folder) == "mixed"
    assert ws.training_schedule("learned-noflow", folder) is None   # files missing
