"""FlowFitNet's forward pass in numpy: the default estimator's inference, without torch.

:class:`pipeline.estimation.model.FlowFitNet` is the network we train; this module runs the
same arithmetic on its exported weights (``<checkpoint>.npz``, written by
:func:`pipeline.estimation.checkpoints.export_inference`). Importing torch costs ~1.7 s, as
long as the whole motion pass of a 10-second 640x360 clip, and a network of ~8k
parameters does not need it: convolutions are one matrix product each (im2col), the
similarity fits are closed-form 4x4 solves. :func:`forward` equals ``FlowFitNet.forward``
to float32 rounding (``tests/estimation/test_flowfit_numpy.py``).

The weights file holds plain arrays and a JSON configuration, read with
``allow_pickle=False``; every name, shape and value is checked and the configuration is
bounded (:func:`check_config`), so a hostile file is one error line, not code execution or
a multi-gigabyte allocation.
"""

from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pipeline.core.errors import SynthstabError
from pipeline.estimation.network_input import FLOW_SCALE, NETWORK_SIZE, RS_SCALE_SCALE, RS_THETA_SCALE, TR_SCALE

__all__ = ["FlowFitWeights", "forward", "load_inference_weights", "save_inference_weights", "check_config",
           "INFERENCE_FORMAT", "HUBER_STEPS"]

INFERENCE_FORMAT = "synthstab-flowfit-numpy/1"
HUBER_STEPS = 3  # as pipeline.estimation.model.HUBER_STEPS (a test keeps them equal)
#: Parameter names of FlowFitNet's state dict and the layer each is.
LAYERS = ("encoder.1", "encoder.3", "confidence.0", "confidence.2", "confidence.4")
#: Bounds of a configuration this module accepts (a loaded file may not ask for more).
BOUNDS = {"input_size": (16, 512), "cell": (4, 4), "iterations": (0, 8), "channel": (1, 128),
          "huber_px": (1e-3, 100.0), "ridge": (0.0, 1.0)}


def check_config(config: dict) -> dict:
    """``config`` if it is a FlowFitConfig within :data:`BOUNDS`, else ValueError naming the field."""
    need = {"input_size", "cell", "channels", "iterations", "huber_px", "ridge"}
    if not isinstance(config, dict) or set(config) != need:
        raise ValueError(f"configuration must have exactly the fields {sorted(need)}")
    for key in ("input_size", "cell", "iterations"):
        value = config[key]
        lo, hi = BOUNDS[key]
        if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
            raise ValueError(f"{key} must be an integer in [{lo}, {hi}], got {value!r}")
    if config["input_size"] % config["cell"]:
        raise ValueError(f"input_size must be a multiple of cell, got {config['input_size']}")
    channels = config["channels"]
    lo, hi = BOUNDS["channel"]
    if (not isinstance(channels, list) or len(channels) != 4
            or not all(isinstance(c, int) and not isinstance(c, bool) and lo <= c <= hi for c in channels)):
        raise ValueError(f"channels must be 4 integers in [{lo}, {hi}], got {channels!r}")
    for key in ("huber_px", "ridge"):
        value = config[key]
        lo, hi = BOUNDS[key]
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not lo <= float(value) <= hi:
            raise ValueError(f"{key} must be a number in [{lo}, {hi}], got {value!r}")
    return config


def _expected_shapes(config: dict) -> dict[str, tuple[int, ...]]:
    c1, c2, c3, c4 = config["channels"]
    shapes = {"encoder.1": (c1, 4, 3, 3), "encoder.3": (c2, c1, 3, 3), "confidence.0": (c3, c2 + 3, 3, 3),
              "confidence.2": (c4, c3, 3, 3), "confidence.4": (1, c4, 1, 1)}
    out = {}
    for name, shape in shapes.items():
        out[f"{name}.weight"] = shape
        out[f"{name}.bias"] = shape[:1]
    return out


@dataclass
class FlowFitWeights:
    """A FlowFitNet for numpy: its configuration and float32 parameters (none when
    ``iterations == 0``: the Huber fit alone has no learned part)."""

    config: dict
    params: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        check_config(self.config)
        if self.config["iterations"] == 0:
            return
        want = _expected_shapes(self.config)
        if set(self.params) != set(want):
            raise ValueError(f"parameters must be exactly {sorted(want)}, got {sorted(self.params)}")
        for name, shape in want.items():
            arr = self.params[name]
            if arr.shape != shape or arr.dtype != np.float32:
                raise ValueError(f"{name} must be float32 of shape {shape}, got {arr.dtype} {arr.shape}")
            if not np.isfinite(arr).all():
                raise ValueError(f"{name} has non-finite values")

    @property
    def input_size(self) -> int:
        return self.config["input_size"]

    @classmethod
    def huber_only(cls, input_size: int, *, huber_px: float = 1.0, ridge: float = 1e-4) -> "FlowFitWeights":
        """The untrained baseline: Huber IRLS fit of the flow (``flowfit-huber``)."""
        return cls({"input_size": input_size, "cell": 4, "channels": [1, 1, 1, 1], "iterations": 0,
                    "huber_px": huber_px, "ridge": ridge})


def save_inference_weights(path: str | os.PathLike, weights: FlowFitWeights) -> Path:
    """Write ``weights`` as ``.npz`` (atomically): the arrays and the configuration as JSON text."""
    from pipeline.core.atomic import atomic_save_npz

    meta = json.dumps({"format": INFERENCE_FORMAT, "config": weights.config})
    return atomic_save_npz(path, meta=np.array(meta), **{k: v for k, v in weights.params.items()})


def load_inference_weights(path: str | os.PathLike) -> FlowFitWeights:
    """Read a :func:`save_inference_weights` file; any problem is one :class:`SynthstabError` line."""
    path = Path(path)
    if not path.is_file():
        raise SynthstabError(f"model weights not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            params = {k: np.asarray(data[k]) for k in data.files if k != "meta"}
    except Exception as exc:  # a truncated zip, a missing member, broken JSON: not our file
        raise SynthstabError(f"cannot read model weights {path}: {type(exc).__name__}: {exc}"[:300]) from None
    if not isinstance(meta, dict) or meta.get("format") != INFERENCE_FORMAT:
        raise SynthstabError(f"{path} is not a synthstab FlowFitNet weights file (expected {INFERENCE_FORMAT})")
    try:
        return FlowFitWeights(meta.get("config"), params)
    except ValueError as exc:
        raise SynthstabError(f"model weights {path} are not usable: {exc}") from None


# --------------------------------------------------------------------------- arithmetic


def _conv(x: np.ndarray, weight: np.ndarray, bias: np.ndarray, *, stride: int = 1, padding: int = 0) -> np.ndarray:
    """``(C, H, W)`` float32 -> ``(O, H', W')``: a zero-padded 2-D cross-correlation (torch's
    ``conv2d``) as one matrix product of the weights with the unfolded input.

    The unfolded input is built from the ``k * k`` shifted (strided) views of the padded
    image, one plain copy each: ~3x faster than copying a 5-D sliding-window view.
    """
    o, c, k, _ = weight.shape
    h, w = x.shape[1:]
    if padding:
        xp = np.zeros((c, h + 2 * padding, w + 2 * padding), np.float32)
        xp[:, padding:padding + h, padding:padding + w] = x
    else:
        xp = x
    ho, wo = (xp.shape[1] - k) // stride + 1, (xp.shape[2] - k) // stride + 1
    if k == 1 and stride == 1:
        return (weight.reshape(o, c) @ xp.reshape(c, -1) + bias[:, None]).reshape(o, ho, wo)
    cols = np.empty((c, k * k, ho, wo), np.float32)
    for dy in range(k):
        for dx in range(k):
            cols[:, dy * k + dx] = xp[:, dy:dy + stride * (ho - 1) + 1:stride, dx:dx + stride * (wo - 1) + 1:stride]
    return (weight.reshape(o, -1) @ cols.reshape(c * k * k, ho * wo) + bias[:, None]).reshape(o, ho, wo)


@functools.lru_cache(maxsize=8)
def _coordinates(n_y: int, n_x: int, cell: float) -> tuple[np.ndarray, np.ndarray]:
    h, w = n_y * cell, n_x * cell
    half = min(h, w) / 2
    ys = ((np.arange(n_y) + 0.5) * cell - 0.5 - (h - 1) / 2) / half
    xs = ((np.arange(n_x) + 0.5) * cell - 0.5 - (w - 1) / 2) / half
    py, px = np.meshgrid(ys, xs, indexing="ij")
    px, py = px.reshape(-1), py.reshape(-1)
    px.flags.writeable = py.flags.writeable = False  # cached: shared between calls
    return px, py


def _fit(fx: np.ndarray, fy: np.ndarray, w: np.ndarray, px: np.ndarray, py: np.ndarray,
         ridge: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form weighted similarity of cell flows (as ``model.weighted_similarity_fit``):
    ``v = (a, b, tx, ty)`` in scaled coordinates and the residuals ``(N,)`` x and y."""
    r2 = px * px + py * py
    sw, swx, swy, swr = w.sum(), w @ px, w @ py, w @ r2
    normal = np.array([[swr, 0.0, swx, swy], [0.0, swr, -swy, swx], [swx, -swy, sw, 0.0], [swy, swx, 0.0, sw]])
    wfx, wfy = w * fx, w * fy
    rhs = np.array([wfx @ px + wfy @ py, wfy @ px - wfx @ py, wfx.sum(), wfy.sum()])
    n = px.size
    mr2, mx, my = r2.sum() / n, px.sum() / n, py.sum() / n
    ata = np.array([[mr2, 0.0, mx, my], [0.0, mr2, -my, mx], [mx, -my, 1.0, 0.0], [my, mx, 0.0, 1.0]])
    v = np.linalg.solve(normal + ridge * sw * ata + 1e-9 * np.eye(4), rhs)
    res_x = fx - (v[0] * px - v[1] * py + v[2])
    res_y = fy - (v[0] * py + v[1] * px + v[3])
    return v, res_x, res_y


def _huber(res_x: np.ndarray, res_y: np.ndarray, threshold: float) -> np.ndarray:
    r = np.sqrt(res_x * res_x + res_y * res_y + 1e-12)
    return threshold / np.maximum(r, threshold)


def forward(weights: FlowFitWeights, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """FlowFitNet on one pair.

    Parameters
    ----------
    weights : the network.
    x : (4, H, W) float32 input ``[v_i; v_{i+1}; flow / FLOW_SCALE]``
        (:func:`pipeline.estimation.network_input.make_input`), ``min(H, W) == input_size``,
        sides multiples of 4.

    Returns
    -------
    targets : (4,) float64 normalised ``concat(tr, rs)``.
    confidence : (H / 4, W / 4) float64 final weights of the cells.
    """
    cfg = weights.config
    cell, huber_px, ridge = cfg["cell"], float(cfg["huber_px"]), float(cfg["ridge"])
    if x.ndim != 3 or x.shape[0] != 4 or min(x.shape[1:]) != cfg["input_size"] or x.shape[1] % cell \
            or x.shape[2] % cell:
        raise ValueError(f"expected input (4, H, W) with min(H, W) = {cfg['input_size']} and H, W multiples of "
                         f"{cell}, got {x.shape}")
    n_y, n_x = x.shape[1] // cell, x.shape[2] // cell
    # block means in float32 (as torch's avg_pool2d); INTER_AREA by an integer factor is exactly that
    fx, fy = (cv2.resize(x[c], (n_x, n_y), interpolation=cv2.INTER_AREA).reshape(-1).astype(np.float64) * FLOW_SCALE
              for c in (2, 3))
    px, py = _coordinates(n_y, n_x, cell)
    w = np.ones(n_y * n_x)
    for _ in range(HUBER_STEPS):
        v, res_x, res_y = _fit(fx, fy, w, px, py, ridge)
        w = _huber(res_x, res_y, huber_px)
    if cfg["iterations"]:
        p = weights.params
        half = np.stack([cv2.resize(ch, (x.shape[2] // 2, x.shape[1] // 2), interpolation=cv2.INTER_AREA)
                         for ch in x])                                                # 2x2 means
        a = np.maximum(_conv(half, p["encoder.1.weight"], p["encoder.1.bias"], padding=1), 0.0)
        features = np.maximum(_conv(a, p["encoder.3.weight"], p["encoder.3.bias"], stride=2, padding=1), 0.0)
        for _ in range(cfg["iterations"]):
            rx, ry = (res_x / huber_px).reshape(n_y, n_x), (res_y / huber_px).reshape(n_y, n_x)
            evidence = np.concatenate([features, np.tanh(np.stack([rx, ry])).astype(np.float32),
                                       np.tanh(np.hypot(rx, ry))[None].astype(np.float32)])
            h = np.maximum(_conv(evidence, p["confidence.0.weight"], p["confidence.0.bias"], padding=1), 0.0)
            h = np.maximum(_conv(h, p["confidence.2.weight"], p["confidence.2.bias"], padding=1), 0.0)
            logits = _conv(h, p["confidence.4.weight"], p["confidence.4.bias"])[0].reshape(-1).astype(np.float64)
            w = 1.0 / (1.0 + np.exp(-logits)) * _huber(res_x, res_y, huber_px)
            v, res_x, res_y = _fit(fx, fy, w, px, py, ridge)
    half = min(n_y, n_x) * cell / 2
    a, b = 1.0 + v[0] / half, v[1] / half
    tr = v[2:4] * (NETWORK_SIZE / cfg["input_size"]) / TR_SCALE
    targets = np.array([tr[0], tr[1], np.degrees(np.arctan2(b, a)) / RS_THETA_SCALE,
                        (np.hypot(a, b) - 1.0) * RS_SCALE_SCALE])
    return targets, w.reshape(n_y, n_x)
