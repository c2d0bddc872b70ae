"""Checkpoints of the motion networks: the format, saving, loading and validation.

A checkpoint is a ``torch.save`` dict of tensors and plain Python values only (format
:data:`CHECKPOINT_FORMAT`), so it loads with ``torch.load(..., weights_only=True)``: a
pickle that would run code is refused. Every failure (missing, empty, truncated, foreign,
non-finite weights, a configuration this version cannot build, or one beyond the sizes it
would build: :func:`check_model_config`) is one :class:`~pipeline.core.errors.SynthstabError`
line. Written atomically (:func:`save_checkpoint`); :func:`export_weights` drops the optimizer
state for shipping.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pipeline.core import catalogue
from pipeline.core.errors import SynthstabError
from pipeline.estimation.checkpoint_files import (  # noqa: F401  (re-exported: the formats and safe I/O)
    CHECKPOINT_FORMAT,
    FLOW_CHECKPOINT_FORMAT,
    read_checkpoint,
    save_checkpoint,
)
from pipeline.estimation.model import AffineNet, FlowFitConfig, FlowFitNet, ModelConfig
from pipeline.estimation.network_input import head_outputs



def resolve_device(device: str) -> torch.device:
    """``"auto"`` -> CUDA if available, else CPU; anything else as given."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


# --------------------------------------------------------------------------- checkpoints

def plain_values(value: Any) -> Any:
    """Tuples -> lists, recursively (checkpoint metadata is plain Python only)."""
    if isinstance(value, dict):
        return {str(k): plain_values(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_values(v) for v in value]
    if isinstance(value, (np.integer, np.floating, np.bool_)):
        return value.item()
    return value


def _config_from(cls, values: dict[str, Any]):
    known = {f.name for f in fields(cls)}
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields {sorted(unknown)}")
    return cls(**values)


#: Bounds of every :class:`~pipeline.estimation.model.ModelConfig` field a checkpoint may
#: carry: ``field -> (lo, hi)``, for a tuple field the bound of each element. ``weights_only``
#: stops code, not size: the network is built from its configuration before any weight is
#: read, so a file asking for a 65536-pixel input or 10**6 channels would allocate gigabytes.
#: Generous around what we train (256 px, 16..128 channels, 5x5 / 3x3 kernels, a 4x4 pool,
#: 256 / 64 hidden, dropout 0.2); the largest network they allow has ~35 M parameters. The one
#: table: the checkpoint checks (:mod:`pipeline.evaluation.checks`) judge by it too, so a
#: checkpoint that passes them always loads.
AFFINE_BOUNDS: dict[str, tuple[float, float]] = {
    "in_channels": (2, 4), "input_size": (16, 512), "conv_channels": (1, 256), "kernel_sizes": (1, 9),
    "pool_size": (1, 8), "dropout": (0.0, 0.9), "hidden": (1, 1024), "out_features": (1, 4)}
AFFINE_DEFAULTS = plain_values(asdict(ModelConfig()))


def _short(value: Any) -> str:
    """``repr(value)`` for an error line: at most 60 characters (a 5000-digit int included)."""
    try:
        text = repr(value)
    except ValueError:  # int -> str refuses more than sys.get_int_max_str_digits() digits
        return "an integer of thousands of digits"
    return text if len(text) <= 60 else text[:57] + "..."


def _is_int_in(value: Any, lo: float, hi: float) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi


def affine_config_problems(values: dict[str, Any]) -> list[str]:
    """One line per AffineNet configuration field outside :data:`AFFINE_BOUNDS` (empty: all within).

    ``values`` is a full configuration (the dataclass defaults filled in, as
    :func:`check_model_config` does); a missing field is out of bounds.
    """
    problems = []
    for key, (lo, hi) in AFFINE_BOUNDS.items():
        value = values.get(key)
        if key == "dropout":
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                    and lo <= value <= hi):
                problems.append(f"{key} must be a number in [{lo}, {hi}], got {_short(value)}")
        elif isinstance(AFFINE_DEFAULTS[key], list):
            if not (isinstance(value, list) and len(value) == len(AFFINE_DEFAULTS[key])
                    and all(_is_int_in(v, lo, hi) for v in value)):
                problems.append(f"{key} must be {len(AFFINE_DEFAULTS[key])} integers in [{lo}, {hi}], "
                                f"got {_short(value)}")
        elif not _is_int_in(value, lo, hi):
            problems.append(f"{key} must be an integer in [{lo}, {hi}], got {_short(value)}")
    return problems


def _check_affine_config(values: dict[str, Any]) -> None:
    """ValueError naming the first AffineNet configuration field outside :data:`AFFINE_BOUNDS`."""
    problems = affine_config_problems(values)
    if problems:
        raise ValueError(problems[0])


def check_model_config(head: str, values: Any) -> dict[str, Any]:
    """A checkpoint's ``model_config``, dataclass defaults filled in, if every field is within
    bounds, else ValueError naming the field; checked before anything is allocated.

    FlowFitNet (head ``"fit"``) uses :func:`pipeline.estimation.flowfit_numpy.check_config`'s
    bounds (the numpy runtime's, so a checkpoint and its ``.npz`` export accept the same
    sizes); AffineNet :data:`AFFINE_BOUNDS`.
    """
    from pipeline.estimation.flowfit_numpy import check_config

    cls = FlowFitConfig if head == "fit" else ModelConfig
    if not isinstance(values, dict):
        raise ValueError(f"model_config must be a dict of {cls.__name__} fields, got {type(values).__name__}")
    unknown = set(values) - {f.name for f in fields(cls)}
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields {_short(sorted(map(str, unknown)))}")
    merged = {**plain_values(asdict(cls())), **plain_values(values)}
    for key, value in merged.items():  # an int too long to print would break the messages below
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, int) and v.bit_length() > 62:
                raise ValueError(f"{key} is out of range ({_short(v)})")
    if head == "fit":
        check_config(merged)
    else:
        _check_affine_config(merged)
    return merged


def build_model(head: str, config: ModelConfig | FlowFitConfig) -> nn.Module:
    """The network of ``head``: :class:`FlowFitNet` for ``"fit"``, else :class:`AffineNet`."""
    want = FlowFitConfig if head == "fit" else ModelConfig
    if not isinstance(config, want):
        raise ValueError(f"head {head!r} needs a {want.__name__}, got {type(config).__name__}")
    return FlowFitNet(config) if head == "fit" else AffineNet(config)


def _model_from(ckpt: dict[str, Any], path: Path) -> nn.Module:
    head = ckpt.get("head")
    try:
        values = check_model_config(head, ckpt.get("model_config"))
    except ValueError as exc:  # before any allocation: a hostile size would take GBs or hang
        raise SynthstabError(f"model checkpoint {path} has a bad model_config: {exc}") from None
    try:
        config = _config_from(FlowFitConfig if head == "fit" else ModelConfig, values)
        model = build_model(head, config)
        model.load_state_dict(ckpt["model"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SynthstabError(f"model checkpoint {path} does not match this version of synthstab: {msg}") from None
    return model


def load_model(path: str | os.PathLike, *, map_location: Any = "cpu") -> tuple[nn.Module, str, dict[str, Any]]:
    """A trained network from a checkpoint of :func:`train_head`.

    Returns
    -------
    model : :class:`AffineNet` (:class:`FlowFitNet` for head ``"fit"``) in eval mode.
    head : ``"tr"``, ``"rs"``, ``"all"`` or ``"fit"``.
    meta : the checkpoint without weights and optimizer state (epoch, history, configs, data).

    Raises :class:`pipeline.core.errors.SynthstabError` (one line) for a missing, unreadable or
    incompatible file.
    """
    path = Path(path)
    ckpt = read_checkpoint(path, map_location)
    head = ckpt.get("head")
    if head not in catalogue.HEADS:
        raise SynthstabError(f"model checkpoint {path} has an unknown head {head!r}")
    model = _model_from(ckpt, path)
    expected_out = head_outputs(head)
    if head != "fit" and model.config.out_features != expected_out:
        raise SynthstabError(f"model checkpoint {path}: head {head!r} needs {expected_out} outputs, "
                             f"the network has {model.config.out_features}")
    model.eval()
    meta = {k: v for k, v in ckpt.items() if k not in ("model", "optimizer")}
    return model, head, meta


def export_weights(checkpoint: str | os.PathLike, destination: str | os.PathLike, *,
                   expected_format: str = CHECKPOINT_FORMAT) -> Path:
    """A training checkpoint without its optimizer (and generator) state: what ships in
    ``assets/models``. It loads like the full checkpoint; it cannot resume training.
    """
    ckpt = read_checkpoint(checkpoint, expected_format=expected_format)
    slim = {k: v for k, v in ckpt.items() if k not in ("optimizer", "rng")}
    slim["exported_from"] = str(Path(checkpoint).name)
    destination = Path(destination)
    destination.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(slim, destination)
    return destination


def export_inference(checkpoint: str | os.PathLike, destination: str | os.PathLike) -> Path:
    """FlowFitNet's weights as a numpy ``.npz`` (:mod:`pipeline.estimation.flowfit_numpy`):
    what the default estimator loads, without torch."""
    from pipeline.estimation.flowfit_numpy import FlowFitWeights, save_inference_weights

    model, head, meta = load_model(checkpoint)
    if head != "fit":
        raise SynthstabError(f"{checkpoint} is a {head!r} network; only FlowFitNet (head 'fit') runs in numpy")
    params = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in model.state_dict().items()}
    return save_inference_weights(destination, FlowFitWeights(plain_values(meta["model_config"]), params))


def ship_weights(profile: str, names, destination: str | os.PathLike | None = None) -> list[Path]:
    """Export trained checkpoints of ``profile`` (storage root) into ``destination`` (default
    ``assets/models``): each without its optimizer state, FlowFitNet's also as numpy weights."""
    from pipeline.core import catalogue
    from pipeline.core.layout import SHIPPED_WEIGHTS, Layout, inference_weights

    folder = Path(destination) if destination else SHIPPED_WEIGHTS
    written = []
    for name in names:
        source = Layout.at().checkpoint(profile, name)
        if name == catalogue.FLOW_CHECKPOINT:
            written.append(export_weights(source, folder / f"{name}.pt", expected_format=FLOW_CHECKPOINT_FORMAT))
            continue
        spec = catalogue.CHECKPOINTS[name]
        written.append(export_weights(source, folder / spec.file))
        if spec.head == "fit":
            written.append(export_inference(source, inference_weights(folder / spec.file)))
    return written


if __name__ == "__main__":  # python -m pipeline.estimation.checkpoints ship PROFILE NAME[,NAME...]
    import sys

    if len(sys.argv) != 4 or sys.argv[1] != "ship":
        print("usage: python -m pipeline.estimation.checkpoints ship PROFILE NAME[,NAME...]", file=sys.stderr)
        sys.exit(2)
    for path in ship_weights(sys.argv[2], [n for n in sys.argv[3].split(",") if n]):
        print(path)
