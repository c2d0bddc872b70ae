"""Hostile checkpoint configurations: ``weights_only=True`` stops code, not size.

Was (issue 15, item 4): ``model_config["iterations"] = 10**9`` in ``f_fit.pt`` hung
``--motion learned``; ``input_size = 65536`` tried to allocate 7.6 GB. Every field of both
networks' configurations is bounded before anything is built; a violation is one
:class:`SynthstabError` line naming the field.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import torch

from pipeline.core.errors import SynthstabError
from pipeline.core.layout import SHIPPED_WEIGHTS
from pipeline.estimation import checkpoints
from pipeline.estimation.checkpoints import AFFINE_BOUNDS, check_model_config, load_model
from pipeline.estimation.flowfit_numpy import BOUNDS as FLOWFIT_BOUNDS
from pipeline.estimation.model import AffineNet, FlowFitNet

SHIPPED = sorted(p for p in Path(SHIPPED_WEIGHTS).glob("*.pt") if p.stem != "f_flow")  # the motion heads


@pytest.fixture(scope="module")
def originals() -> dict[str, dict]:
    """The shipped FlowFitNet and f_tr checkpoints as dicts, to tamper with."""
    return {name: torch.load(SHIPPED_WEIGHTS / f"{name}.pt", weights_only=True) for name in ("f_fit", "f_tr")}


def _tampered(tmp_path: Path, ckpt: dict, **config) -> Path:
    bad = {**ckpt, "model_config": {**ckpt["model_config"], **config}}
    for key in [k for k, v in config.items() if v is ...]:  # ... removes a field
        del bad["model_config"][key]
    path = tmp_path / "tampered.pt"
    torch.save(bad, path)
    return path


def test_every_shipped_checkpoint_still_loads():
    assert len(SHIPPED) >= 2, SHIPPED
    for path in SHIPPED:
        model, head, _ = load_model(path)
        assert isinstance(model, FlowFitNet if head == "fit" else AffineNet), path
    from pipeline.estimation.flow_net import SilverFlowNet, load_flow_model  # and the flow network

    assert isinstance(load_flow_model(Path(SHIPPED_WEIGHTS) / "f_flow.pt")[0], SilverFlowNet)


@pytest.mark.parametrize("field, value", [
    ("iterations", 10**9),           # was: a hang
    ("input_size", 65536),           # was: 7.6 GB
    ("iterations", -1),
    ("iterations", 2.0),
    ("iterations", True),
    ("channels", [8, 16, 10**6, 16]),
    ("channels", [8, 16, 16]),
    ("cell", 8),
    ("huber_px", float("nan")),
    ("huber_px", 1e30),
    ("ridge", float("inf")),
    ("input_size", 10**40),
])
def test_flowfit_config_out_of_bounds_is_one_line_naming_the_field(tmp_path, originals, field, value):
    path = _tampered(tmp_path, originals["f_fit"], **{field: value})
    start = time.perf_counter()
    with pytest.raises(SynthstabError) as info:
        load_model(path)
    message = str(info.value)
    assert time.perf_counter() - start < 5.0  # refused before anything is allocated or iterated
    assert "\n" not in message and len(message) < 300, message
    assert field in message and "bad model_config" in message and path.name in message, message


@pytest.mark.parametrize("field, value", [
    ("input_size", 65536),
    ("input_size", 8),
    ("conv_channels", [16, 32, 64, 10**6]),
    ("conv_channels", [16, 32, 64]),
    ("kernel_sizes", [5, 3, 3, 99]),
    ("pool_size", 4096),
    ("pool_size", 0),
    ("hidden", [10**7, 64]),
    ("hidden", "256,64"),
    ("dropout", float("nan")),
    ("dropout", 1.0),
    ("out_features", 10**6),
    ("in_channels", 10**6),
])
def test_affinenet_config_out_of_bounds_is_one_line_naming_the_field(tmp_path, originals, field, value):
    path = _tampered(tmp_path, originals["f_tr"], **{field: value})
    with pytest.raises(SynthstabError) as info:
        load_model(path)
    message = str(info.value)
    assert "\n" not in message and len(message) < 300, message
    assert field in message and "bad model_config" in message, message


def test_unknown_missing_and_non_dict_configs(tmp_path, originals):
    with pytest.raises(SynthstabError, match="unknown ModelConfig fields.*bogus"):
        load_model(_tampered(tmp_path, originals["f_tr"], bogus=1))
    # a field left out takes the dataclass default (then the weights decide whether it fits)
    assert check_model_config("tr", {"dropout": 0.1})["input_size"] == 256
    for config in (None, [1, 2], "big"):
        path = tmp_path / "odd.pt"
        torch.save({**originals["f_tr"], "model_config": config}, path)
        with pytest.raises(SynthstabError, match="model_config must be a dict"):
            load_model(path)


def test_bounds_cover_every_field_and_what_we_train():
    from dataclasses import asdict, fields

    from pipeline.estimation.model import FlowFitConfig, ModelConfig

    assert set(AFFINE_BOUNDS) == {f.name for f in fields(ModelConfig)}
    assert {"input_size", "cell", "iterations", "channel", "huber_px", "ridge"} <= set(FLOWFIT_BOUNDS)
    for head, cls in (("tr", ModelConfig), ("fit", FlowFitConfig)):  # the defaults we train are inside
        assert check_model_config(head, checkpoints.plain_values(asdict(cls()))) is not None
    # the tiny test networks too
    check_model_config("tr", {"input_size": 32, "conv_channels": [8, 8, 16, 16], "hidden": [32, 16]})
