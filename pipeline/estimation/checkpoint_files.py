"""Checkpoint files: the formats, the atomic save and the safe load, shared by every network.

:mod:`pipeline.estimation.checkpoints` builds the motion heads from them (and re-exports
these names); :mod:`pipeline.estimation.flow_net` loads SilverFlow with them. Nothing here
imports another estimation module, so the flow methods can load a network without the
motion heads' module (which reaches the flow methods through the network inputs).
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path
from typing import Any

import torch

from pipeline.core.atomic import atomic_path
from pipeline.core.errors import SynthstabError

CHECKPOINT_FORMAT = "synthstab-affinenet/1"
#: SilverFlow's checkpoints (:mod:`pipeline.estimation.flow_net`; trained by
#: :mod:`pipeline.training.flow_loop`).
FLOW_CHECKPOINT_FORMAT = "synthstab-silverflow/1"


def save_checkpoint(obj: dict[str, Any], path: Path) -> None:
    """``torch.save`` through :func:`pipeline.core.atomic.atomic_path` (a kill never leaves half a checkpoint)."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _one_line_load_error(exc: Exception) -> str:
    """torch's multi-paragraph load errors as one short clause."""
    text = str(exc).strip()
    if "Weights only load failed" in text:
        lines = [line.strip() for line in text.splitlines() if line.strip()]
        # torch < 2.8: "Unsupported global: GLOBAL m.f was not ..."; later: "... unsupported GLOBAL m.f whose ..."
        blocked = next((m.group(1) for line in lines if (m := re.search(r"GLOBAL\s+([\w.]+)", line))), None)
        if blocked:
            return f"refused by weights_only=True: it would import {blocked} (a pickle that can run code)"
        detail = text.split("WeightsUnpickler error:", 1)[-1].strip().splitlines() if "WeightsUnpickler" in text else []
        detail = next((line.strip() for line in detail if line.strip()), "")
        return f"not a checkpoint or corrupt ({detail or 'unpickling failed'})"
    first = text.splitlines()[0] if text else type(exc).__name__
    return first.split(". ")[0]


def read_checkpoint(path: str | os.PathLike, map_location: Any = "cpu", *,
                    expected_format: str = CHECKPOINT_FORMAT) -> dict[str, Any]:
    """Load a checkpoint of this module, refusing anything that is not plainly one.

    ``weights_only=True`` refuses pickles that import code; every failure (missing,
    truncated, random bytes, foreign format, non-finite weights) is one
    :class:`SynthstabError` line.
    """
    path = Path(path)
    if not path.is_file():
        raise SynthstabError(f"model checkpoint not found: {path}")
    if path.stat().st_size == 0:
        raise SynthstabError(f"cannot read model checkpoint {path}: the file is empty")
    try:
        with warnings.catch_warnings():  # torch warns about odd pickle protocols; the error says it all
            warnings.simplefilter("ignore")
            ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types for a truncated/foreign file
        msg = _one_line_load_error(exc)
        raise SynthstabError(f"cannot read model checkpoint {path}: {msg}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != expected_format or "model" not in ckpt:
        raise SynthstabError(f"{path} is not a synthstab model checkpoint (expected format {expected_format})")
    state = ckpt["model"]
    if isinstance(state, dict):  # NaN weights would only show later, as NaN motions
        for name, tensor in state.items():
            if isinstance(tensor, torch.Tensor) and tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
                raise SynthstabError(f"model checkpoint {path} has non-finite weights ({name})")
    return ckpt
