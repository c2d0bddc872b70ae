"""The paper's learned motion estimator, in the estimator protocol of :mod:`pipeline.estimation`.

- ``prepare(frame_bgr)`` -> the frame's network image (:func:`pipeline.estimation.network_input.to_network_gray`),
- ``estimate(prev, curr)`` -> flow between the two network images (when a network uses it),
  the forward passes of ``f_tr`` and ``f_rs`` (or the single network), and the targets
  converted back to motion parameters by :func:`pipeline.estimation.network_input.targets_to_params`.
  Translation comes out in network pixels over 256, which *is* the motion convention's unit
  (the shorter frame side), so the result does not depend on the video's resolution.

Configurations:

- ``LearnedEstimator(tr_weights, rs_weights)``: the paper's two networks,
- ``LearnedEstimator(all_weights)``: the single-network ablation (a checkpoint of head
  ``"all"``), or :class:`pipeline.estimation.model.FlowFitNet` (head ``"fit"``: learned confidences and
  a weighted least-squares fit of the flow; beyond the paper),
- either with no-flow checkpoints (``in_channels=2``, input ``[v_i; v_{i+1}]``): no flow is
  computed unless some network needs it.
"""

from __future__ import annotations

import os
from typing import Mapping

import numpy as np
import torch
from torch import nn

from pipeline.core.errors import SynthstabError
from pipeline.estimation.checkpoints import load_model, resolve_device
from pipeline.estimation.dense_flow import DEFAULT_FLOW_METHOD, FLOW_METHODS
from pipeline.estimation.model import AffineNet, FlowFitNet
from pipeline.estimation.network_input import make_input, network_flow, targets_to_params, to_network_gray
from pipeline.estimation.protocol import PairMotion

__all__ = ["LearnedEstimator"]


def _uses_flow(model: nn.Module) -> bool:
    return isinstance(model, FlowFitNet) or model.config.uses_flow


def _trained_flow(meta: Mapping) -> str:
    """The flow method a checkpoint's training caches held (DIS when it records none; a
    FlowFitNet cache's ``fit_flow`` is not a network flow and reads as DIS too)."""
    method = (meta.get("data") or {}).get("flow_method")
    return method if method in FLOW_METHODS else DEFAULT_FLOW_METHOD


class LearnedEstimator:
    """Pair motions from the trained networks.

    Parameters
    ----------
    tr_weights : checkpoint of head ``"tr"``, or of head ``"all"`` / ``"fit"`` (then ``rs_weights`` is None).
    rs_weights : checkpoint of head ``"rs"``.
    flow_method : optical flow for the networks' flow channels (:mod:`pipeline.estimation.dense_flow`);
        default: the method the networks were trained with, as their checkpoints record it
        (DIS for checkpoints that record none).
    device : torch device (``"cpu"``, ``"cuda"``, ``"auto"``).
    """

    name = "learned"

    def __init__(self, tr_weights: str | os.PathLike, rs_weights: str | os.PathLike | None = None, *,
                 flow_method: str | None = None, device: str = "cpu"):
        tr_model, tr_head, tr_meta = load_model(tr_weights)
        trained_with = {_trained_flow(tr_meta)}
        if rs_weights is None:
            if tr_head not in ("all", "fit"):
                raise SynthstabError(f"{tr_weights} is a {tr_head!r} network; give the rs weights too, "
                                     f"or a single-network ('all' or 'fit') checkpoint")
            models = {tr_head: tr_model}
        else:
            rs_model, rs_head, rs_meta = load_model(rs_weights)
            trained_with.add(_trained_flow(rs_meta))
            if (tr_head, rs_head) != ("tr", "rs"):
                raise SynthstabError(f"expected a 'tr' and an 'rs' checkpoint, got {tr_head!r} ({tr_weights}) "
                                     f"and {rs_head!r} ({rs_weights})")
            models = {"tr": tr_model, "rs": rs_model}
        if flow_method is None:
            if len(trained_with) != 1:
                raise SynthstabError(f"the tr and rs networks were trained on different flows {sorted(trained_with)}")
            flow_method = trained_with.pop()
        self._setup(models, flow_method, device)

    @classmethod
    def from_models(cls, models: Mapping[str, AffineNet | FlowFitNet], *, flow_method: str = DEFAULT_FLOW_METHOD,
                    device: str = "cpu") -> "LearnedEstimator":
        """From networks in memory: ``{"tr": ..., "rs": ...}``, ``{"all": ...}`` or ``{"fit": ...}``."""
        if set(models) not in ({"tr", "rs"}, {"all"}, {"fit"}):
            raise ValueError(f"models must be {{'tr', 'rs'}}, {{'all'}} or {{'fit'}}, got {sorted(models)}")
        self = cls.__new__(cls)
        self._setup(dict(models), flow_method, device)
        return self

    def _setup(self, models: dict[str, nn.Module], flow_method: str, device: str) -> None:
        if flow_method not in FLOW_METHODS:
            raise ValueError(f"unknown optical flow method {flow_method!r}; choose one of {', '.join(FLOW_METHODS)}")
        sizes = {m.config.input_size for m in models.values()}
        if len(sizes) != 1:
            raise SynthstabError(f"the networks take different input sizes {sorted(sizes)}")
        for head, m in models.items():
            want = 4 if head == "all" else 2
            if head != "fit" and m.config.out_features != want:
                raise SynthstabError(f"the {head!r} network has {m.config.out_features} outputs, expected {want}")
        self.device = resolve_device(device)
        self.models = {head: m.to(self.device).eval() for head, m in models.items()}
        self.size = sizes.pop()
        self.full_frame = "fit" in models  # FlowFitNet sees the whole frame, the paper's networks a crop
        self.flow_method = flow_method
        self.uses_flow = any(_uses_flow(m) for m in models.values())

    def prepare(self, frame_bgr: np.ndarray) -> np.ndarray:
        """The frame's ``(S, S)`` uint8 network image (full frame for FlowFitNet)."""
        return to_network_gray(frame_bgr, self.size, full_frame=self.full_frame)

    def estimate(self, prev: np.ndarray, curr: np.ndarray) -> PairMotion:
        flow = network_flow(prev, curr, method=self.flow_method) if self.uses_flow else None
        with_flow = torch.from_numpy(make_input(prev, curr, flow))[None].to(self.device) if flow is not None else None
        grays_only = None
        outputs = {}
        with torch.no_grad():
            for head, model in self.models.items():
                if _uses_flow(model):
                    x = with_flow
                else:
                    if grays_only is None:
                        grays_only = torch.from_numpy(make_input(prev, curr, None))[None].to(self.device)
                    x = grays_only
                outputs[head] = model(x)[0].double().cpu().numpy()
        single = outputs.get("all", outputs.get("fit"))
        if single is not None:
            tr, rs = single[:2], single[2:]
        else:
            tr, rs = outputs["tr"], outputs["rs"]
        params = targets_to_params(tr, rs)
        if not np.all(np.isfinite(params)) or params[3] <= 0:
            return PairMotion(params=np.array([0.0, 0.0, 0.0, 1.0]), ok=False, reason="network output not finite")
        return PairMotion(params=params, ok=True)
