"""Hostile ground-truth XML and model checkpoints: one-line errors, no code run, no hang.

Complements ``test_ground_truth.py::test_bad_xml_raises_one_clear_error`` (malformed,
schema, billion laughs, external entity) and ``test_training.py`` (missing, foreign).
"""

from __future__ import annotations

import dataclasses
import os
import pickle

import numpy as np
import pytest
import torch

from pipeline.core.errors import SynthstabError
from pipeline.estimation.checkpoints import load_model
from pipeline.estimation.learned import LearnedEstimator
from pipeline.estimation.model import ModelConfig
from pipeline.evaluation.sample import make_shaky_frames
from pipeline.silver import ground_truth as gt
from pipeline.training.config import SCHEDULES
from pipeline.training.data import PairDataset, video_pairs_from_frames
from pipeline.training.loop import train_head

torch.set_num_threads(1)

# ----------------------------------------------------------------------------- XML


def _record() -> gt.FrameRecord:
    k = np.array([[100.0, 0.0, 80.0], [0.0, 100.0, 45.0], [0.0, 0.0, 1.0]])
    return gt.FrameRecord(index=3, time=0.125, fps=24.0, width=160, height=90, K=k, pose=np.eye(4),
                          uids=np.array([7, 8]), born=np.array([1, 2]), uv=np.ones((2, 2)), depth=np.ones(2),
                          xyz=np.ones((2, 3)))


GOOD = gt.frame_to_xml(_record()).decode()
BODY = GOOD.split("?>", 1)[1]  # without the XML declaration, to prepend a DOCTYPE


@pytest.mark.parametrize("text, needle", [
    # entity and DTD tricks
    ('<?xml version="1.0"?><!DOCTYPE f [<!ENTITY % p SYSTEM "file:///etc/passwd"> %p;]>' + BODY, "unsafe"),
    ('<?xml version="1.0"?><!DOCTYPE frame SYSTEM "http://127.0.0.1:9/x.dtd">' + BODY, "unsafe"),
    ('<?xml version="1.0"?><!DOCTYPE frame [<!ELEMENT frame ANY>]>' + BODY, "unsafe"),
    # not XML at all, or broken
    ("hello", "malformed"),
    (GOOD.replace("<camera", "<camera\x00"), "malformed"),
    (GOOD[:-20], "malformed"),
    # wrong schema / version / root
    (GOOD.replace("synthstab-gt/1", "synthstab-gt/0"), "schema"),
    ('<frame schema="synthstab-gt/1"/>', "index"),
    ("<frame>" + "<a>" * 20000 + "</a>" * 20000 + "</frame>", "schema"),  # deep nesting: no crash
    # missing fields
    (GOOD.replace(' fps="24.0"', ""), "fps"),
    (GOOD.replace("<pose>", "<posed>").replace("</pose>", "</posed>"), "pose"),
    (GOOD.replace(' born="1"', ""), "born"),
    # non-finite and out-of-range numbers
    (GOOD.replace(' fx="100.0"', ' fx="inf"'), "finite"),
    (GOOD.replace(' fx="100.0"', ' fx="1e999"'), "finite"),
    (GOOD.replace(' time="0.125"', ' time="NaN"'), "finite"),
    (GOOD.replace("<pose>1.0", "<pose>nan"), "finite"),
    (GOOD.replace(' fx="100.0"', ' fx="0.0"'), "focal"),
    (GOOD.replace(' depth="1.0"', ' depth="-1.0"', 1), "depth"),
    (GOOD.replace(' born="1"', ' born="9"'), "born"),
    (GOOD.replace(' width="160"', ' width="-160"'), "width"),
    (GOOD.replace(' uid="7"', ' uid="' + "9" * 30 + '"'), "range"),     # was OverflowError
    (GOOD.replace(' index="3"', ' index="' + "9" * 5000 + '"'), "index"),  # int() digit limit
])
def test_hostile_xml_is_one_clear_error(tmp_path, text, needle):
    path = tmp_path / "frame_000003.xml"
    path.write_text(text)
    with pytest.raises(gt.GroundTruthError) as info:
        gt.read_frame_xml(path)
    msg = str(info.value)
    assert isinstance(info.value, ValueError) and isinstance(info.value, SynthstabError)
    assert "\n" not in msg and needle in msg and path.name in msg, msg
    assert len(msg) < 300, msg  # a 5000-digit attribute is not echoed whole


def test_good_xml_still_reads_exactly():
    back = gt.frame_from_xml(GOOD.encode())
    np.testing.assert_array_equal(back.uids, [7, 8])
    assert back.index == 3 and back.K[0, 0] == 100.0


def test_billion_laughs_refused_quickly(tmp_path):
    import time

    levels = "".join(f'<!ENTITY l{i} "{"".join(f"&l{i - 1};" for _ in range(10))}">' for i in range(1, 10))
    bomb = f'<?xml version="1.0"?><!DOCTYPE frame [<!ENTITY l0 "lol">{levels}]><frame>&l9;</frame>'
    t0 = time.perf_counter()
    with pytest.raises(gt.GroundTruthError, match="unsafe"):
        gt.frame_from_xml(bomb)
    assert time.perf_counter() - t0 < 1.0  # refused before any expansion


# ----------------------------------------------------------------------------- checkpoints

TINY = {"input_size": 64, "conv_channels": (8, 8, 16, 16), "kernel_sizes": (3, 3, 3, 3), "hidden": (32, 16),
        "dropout": 0.0}


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """A real 'tr' and 'rs' checkpoint of a tiny network (one epoch on a 6-frame clip)."""
    d = tmp_path_factory.mktemp("ckpt")
    clip = make_shaky_frames(width=96, height=64, n_frames=6, seed=4)
    vp = video_pairs_from_frames(clip.frames, clip.pair_params, size=64)
    cfg = dataclasses.replace(SCHEDULES["tiny"]["tr"], epochs=1)
    paths = {}
    for head in ("tr", "rs"):
        paths[head] = d / f"f_{head}.pt"
        train_head(head, PairDataset([vp]), cfg, model_config=ModelConfig(**TINY), checkpoint_path=paths[head],
                   progress=False)
    return paths


class _RunsCode:
    """A pickle that calls os.system when unpickled (what weights_only must refuse)."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _hostile_files(tmp_path, good):
    data = good.read_bytes()
    marker = tmp_path / "PWNED"
    files = {
        "code.pt": None, "raw_pickle.pt": None,
        "truncated.pt": data[: len(data) // 2],
        "random.pt": np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes(),
        "empty.pt": b"",
        "text.pt": b"not a checkpoint\n" * 10,
    }
    for name, content in files.items():
        if content is not None:
            (tmp_path / name).write_bytes(content)
    ckpt = torch.load(good, weights_only=True)
    torch.save({**ckpt, "evil": _RunsCode(marker)}, tmp_path / "code.pt")
    (tmp_path / "raw_pickle.pt").write_bytes(pickle.dumps(_RunsCode(marker)))
    nan = {**ckpt, "model": {k: torch.full_like(v, float("nan")) if v.is_floating_point() else v
                             for k, v in ckpt["model"].items()}}
    torch.save(nan, tmp_path / "nan.pt")
    return marker


@pytest.mark.parametrize("name, needle", [
    ("code.pt", "weights_only"), ("raw_pickle.pt", "not a checkpoint"), ("truncated.pt", "cannot read"),
    ("random.pt", "cannot read"), ("empty.pt", "empty"), ("text.pt", "cannot read"), ("nan.pt", "non-finite"),
])
def test_hostile_checkpoint_is_one_line_and_runs_nothing(checkpoints, tmp_path, name, needle):
    marker = _hostile_files(tmp_path, checkpoints["tr"])
    with pytest.raises(SynthstabError) as info:
        load_model(tmp_path / name)
    msg = str(info.value)
    assert "\n" not in msg and needle in msg and name in msg, msg
    assert not marker.exists()  # the pickled os.system never ran


def test_hostile_checkpoint_through_the_estimator(checkpoints, tmp_path):
    marker = _hostile_files(tmp_path, checkpoints["tr"])
    for bad in ("code.pt", "truncated.pt", "nan.pt"):
        with pytest.raises(SynthstabError) as info:
            LearnedEstimator(tmp_path / bad, checkpoints["rs"])
        assert "\n" not in str(info.value) and bad in str(info.value)
    assert not marker.exists()


def test_checkpoint_of_the_wrong_head(checkpoints):
    with pytest.raises(SynthstabError, match="'tr' and an 'rs'") as info:
        LearnedEstimator(checkpoints["rs"], checkpoints["tr"])  # swapped
    assert "\n" not in str(info.value)
    with pytest.raises(SynthstabError, match="'tr' and an 'rs'"):
        LearnedEstimator(checkpoints["tr"], checkpoints["tr"])
    ckpt = torch.load(checkpoints["tr"], weights_only=True)
    assert ckpt["head"] == "tr"


def test_checkpoint_whose_head_does_not_fit_its_network(checkpoints, tmp_path):
    ckpt = torch.load(checkpoints["tr"], weights_only=True)
    torch.save({**ckpt, "head": "all"}, tmp_path / "relabelled.pt")  # 'all' needs 4 outputs, it has 2
    torch.save({**ckpt, "head": "magic"}, tmp_path / "unknown.pt")
    for name in ("relabelled.pt", "unknown.pt"):
        with pytest.raises(SynthstabError) as info:
            load_model(tmp_path / name)
        assert "\n" not in str(info.value) and name in str(info.value)


def test_the_estimator_uses_the_flow_its_networks_were_trained_on(tmp_path):
    """A cache records its flow method; a checkpoint trained on it records it too; the
    estimator then computes that flow (DIS for checkpoints that record none)."""
    from pipeline.training.data import build_flow_cache, cache_flow_method

    clip = make_shaky_frames(width=96, height=64, n_frames=5, seed=5)
    cache = tmp_path / "cache"
    build_flow_cache(clip.frames, clip.pair_params, cache, flow_method="dis-fast")
    assert cache_flow_method(cache) == "dis-fast" and (cache / "params.npy").is_file()
    (cache / "flow_method.txt").unlink()
    assert cache_flow_method(cache) == "dis"   # a cache from before methods were recorded
    vp = video_pairs_from_frames(clip.frames, clip.pair_params, size=64, flow_method="dis-fast")
    cfg = dataclasses.replace(SCHEDULES["tiny"]["tr"], epochs=1)
    paths = {}
    for head, method in (("tr", "dis-fast"), ("rs", "dis-fast")):
        paths[head] = tmp_path / f"f_{head}.pt"
        train_head(head, PairDataset([vp]), cfg, model_config=ModelConfig(**TINY), checkpoint_path=paths[head],
                   data={"flow_method": method}, progress=False)
    assert LearnedEstimator(paths["tr"], paths["rs"]).flow_method == "dis-fast"
    assert LearnedEstimator(paths["tr"], paths["rs"], flow_method="dis").flow_method == "dis"
