"""Quality checks of the pipeline's products (pure; the Dagster asset checks call these).

Checkpoints (:func:`check_checkpoint`), one per :data:`pipeline.core.catalogue.CHECKPOINTS`
entry:

- ``finite_weights``: no NaN or infinity in the network's weights (and in FlowFitNet's
  numpy export, which is what the default estimator loads);
- ``config_in_bounds``: the configuration is one this version builds, within the loader's
  ranges (FlowFitNet: :func:`pipeline.estimation.flowfit_numpy.check_config`; AffineNet:
  :data:`pipeline.estimation.checkpoints.AFFINE_BOUNDS`), matching the catalogue entry (head,
  flow input, outputs), and the network loads from it
  (:func:`pipeline.estimation.checkpoints.load_model`);
- ``validation_error``: the last epoch's validation RMSE of every output is at most
  :data:`VALIDATION_MARGIN` times what the shipped checkpoint reached
  (:data:`MODEL_CARD_VAL_RMSE`, the scores of ``assets/models/MODEL_CARD.md``).

Stabilized videos (:func:`check_outputs`), of one input and every method's output:

- ``outputs_decode``: every output decodes (:func:`pipeline.core.video_io.iter_frames`), and
  there is at least one;
- ``frames_and_size``: each has the input's frame count and frame size;
- ``no_border``: no fill border at the frame's edges (:func:`border_excess`).

Border measure
--------------
A stabilizer that moves a frame further than its crop allows shows what lies outside the
input: black fill (vid.stab's Python package, ``cv2.warpAffine``'s default). Per frame and
side (top, bottom, left, right), the measure is the fraction of *near-black* pixels (every
channel at most :data:`BLACK_LEVEL`) in the output's outer :data:`BAND_PX`-pixel band, minus
the largest such fraction of any single row (top, bottom) or column (left, right) within the
input frame's outer :data:`MARGIN_FRACTION` on that side. The output's edge shows input
content from within that margin (the crop and the small corrections move it there), so dark
input (a night street, a black letterbox, a dark tree trunk near the edge) raises the
reference as much as the output and is not flagged; a fill border is near-black where no
line of the input's margin is. A frame is bordered when the excess on any side exceeds
:data:`MAX_BORDER_EXCESS` (a quarter of that side: a rotation's corner wedge or a
translation's strip); one bordered frame fails the video.

It cannot see a border on content that is itself black at that edge (nothing visible is
lost there), nor a replicated-edge border (our stabilizer warps with ``BORDER_REPLICATE``
and limits its corrections to the crop, which its transforms record).

Plain Python (no Dagster); torch is imported only to read a ``.pt`` checkpoint.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.core import catalogue, video_io
from pipeline.core.errors import SynthstabError, VideoError
from pipeline.core.layout import inference_weights

ERROR, WARN = "error", "warn"


@dataclass(frozen=True)
class Outcome:
    """One check's verdict: ``name``, ``passed``, a one-line ``message``, plain ``metadata``
    and its ``severity`` (``"error"``, or ``"warn"`` for a quality bound)."""

    name: str
    passed: bool
    message: str
    metadata: dict = field(default_factory=dict)
    severity: str = ERROR


# --------------------------------------------------------------------------- checkpoints

CHECKPOINT_CHECKS = {
    "finite_weights": "no NaN or infinite weight (FlowFitNet: in the .pt and its numpy export)",
    "config_in_bounds": "the network configuration is within sane ranges, matches the catalogue and loads",
    "validation_error": "last-epoch validation RMSE of every output within the model card's bound",
}

#: Last-epoch validation RMSE per output (target units of :mod:`pipeline.estimation.network_input`:
#: tx, ty for ``tr``; theta, scale for ``rs``; all four for ``all`` and ``fit``), per Silver
#: profile the checkpoint was trained on: ``default`` (the shipped checkpoints) and ``paper``
#: (the ``paper-cpu`` schedule). These are the scores ``assets/models/MODEL_CARD.md``
#: reports; the one place the bound is stated: update it with the model card.
MODEL_CARD_VAL_RMSE: dict[str, dict[str, tuple[float, ...]]] = {
    "default": {
        "f_fit": (0.106, 0.076, 0.108, 0.664),
        "f_tr": (0.082, 0.102),
        "f_rs": (0.121, 0.378),
        "f_single": (0.066, 0.109, 0.134, 0.359),
        "f_tr_noflow": (0.370, 0.253),
        "f_rs_noflow": (0.602, 0.372),
        "f_tr_vsac65": (0.098, 0.083),
        "f_rs_vsac65": (0.143, 0.434),
    },
    "paper": {
        "f_fit": (0.110, 0.088, 0.134, 0.657),
        "f_tr": (0.083, 0.078),
        "f_rs": (0.117, 0.419),
        "f_single": (0.089, 0.099, 0.099, 0.397),
        "f_tr_noflow": (0.248, 0.246),
        "f_rs_noflow": (0.533, 0.662),
        "f_tr_vsac65": (0.132, 0.113),
        "f_rs_vsac65": (0.156, 0.510),
    },
}
#: The profile of a checkpoint that does not record one.
DEFAULT_CARD_PROFILE = "default"
#: A checkpoint passes ``validation_error`` within this factor of the model card's score
#: (CPU training is deterministic; the margin covers other data of the same profile size).
VALIDATION_MARGIN = 1.5


def validation_bound(name: str, profile: str = DEFAULT_CARD_PROFILE) -> tuple[float, ...] | None:
    """The largest validation RMSE per output that checkpoint ``name`` trained on Silver
    ``profile`` may have (None: the model card has no score for it)."""
    card = MODEL_CARD_VAL_RMSE.get(profile, {}).get(name)
    return None if card is None else tuple(VALIDATION_MARGIN * v for v in card)


def _read_raw(path: Path) -> dict:
    """The checkpoint dict as saved, weights unchecked (``weights_only``: no code runs)."""
    import warnings

    import torch

    if not path.is_file():
        raise SynthstabError(f"no checkpoint at {path}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a truncated or foreign file
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise SynthstabError(f"cannot read checkpoint {path}: {first[:200]}") from None
    if not isinstance(ckpt, dict) or not isinstance(ckpt.get("model"), dict):
        raise SynthstabError(f"{path} is not a synthstab model checkpoint")
    return ckpt


def _non_finite_tensors(state: Mapping) -> list[str]:
    import torch

    return [name for name, t in state.items()
            if isinstance(t, torch.Tensor) and t.is_floating_point() and not bool(torch.isfinite(t).all())]


def _non_finite_arrays(npz: Path) -> list[str]:
    with np.load(npz, allow_pickle=False) as data:
        return [k for k in data.files if k != "meta" and np.issubdtype(data[k].dtype, np.floating)
                and not np.isfinite(data[k]).all()]


def _affine_problems(spec: catalogue.Checkpoint, cfg: dict) -> list[str]:
    """The catalogue's inputs and outputs, then the loader's bounds
    (:func:`pipeline.estimation.checkpoints.affine_config_problems`, on the configuration the
    loader would build: defaults filled in), and odd kernels."""
    from pipeline.estimation.checkpoints import AFFINE_DEFAULTS, affine_config_problems, plain_values
    from pipeline.estimation.network_input import head_outputs

    problems = []
    want_in = 4 if spec.use_flow else 2
    if cfg.get("in_channels") != want_in:
        problems.append(f"in_channels {cfg.get('in_channels')!r}, the catalogue needs {want_in}")
    want_out = head_outputs(spec.head)
    if cfg.get("out_features") != want_out:
        problems.append(f"out_features {cfg.get('out_features')!r}, head {spec.head!r} needs {want_out}")
    problems += affine_config_problems({**AFFINE_DEFAULTS, **plain_values(cfg)})
    if isinstance(cfg.get("kernel_sizes"), (list, tuple)) and any(
            isinstance(k, int) and k % 2 == 0 for k in cfg["kernel_sizes"]):
        problems.append(f"kernel_sizes {cfg['kernel_sizes']!r} must be odd")
    return problems


def _config_problems(spec: catalogue.Checkpoint, ckpt: dict) -> list[str]:
    from pipeline.estimation.checkpoints import CHECKPOINT_FORMAT
    from pipeline.estimation.flowfit_numpy import check_config

    problems = []
    if ckpt.get("format") != CHECKPOINT_FORMAT:
        problems.append(f"format {ckpt.get('format')!r}, expected {CHECKPOINT_FORMAT}")
    if ckpt.get("head") != spec.head:
        problems.append(f"head {ckpt.get('head')!r}, the catalogue's {spec.name} is {spec.head!r}")
    cfg = ckpt.get("model_config")
    if not isinstance(cfg, dict):
        return [*problems, "no model_config"]
    if spec.head == "fit":
        try:
            check_config(dict(cfg))
        except ValueError as err:
            problems.append(str(err))
    else:
        problems += _affine_problems(spec, cfg)
    return problems


def _validation(spec: catalogue.Checkpoint, ckpt: dict) -> Outcome:
    history = ckpt.get("history") or []
    last = history[-1] if history else {}
    rmse = last.get("val_rmse")
    planned = (ckpt.get("train_config") or {}).get("epochs")
    meta = {"val_rmse": rmse, "epochs_run": len(history), "epochs_planned": planned,
            "val_pairs": ckpt.get("n_val"), "margin": VALIDATION_MARGIN}
    profile = str((ckpt.get("data") or {}).get("profile") or DEFAULT_CARD_PROFILE)
    meta["profile"] = profile
    bound = validation_bound(spec.name, profile)
    if bound is None:
        return Outcome("validation_error", False, f"no model-card score for {spec.name} on profile {profile!r}",
                       meta, WARN)
    meta["bound"] = [round(v, 4) for v in bound]
    if not rmse:
        return Outcome("validation_error", False, "no validation error recorded (validation disabled?)", meta, WARN)
    if len(rmse) != len(bound):
        return Outcome("validation_error", False, f"{len(rmse)} outputs validated, the card has {len(bound)}",
                       meta, WARN)
    over = [i for i, (v, b) in enumerate(zip(rmse, bound)) if v is None or not math.isfinite(v) or v > b]
    if over:
        return Outcome("validation_error", False, "validation RMSE above the bound for output(s) "
                       + ", ".join(f"{i} ({rmse[i]:.3g} > {bound[i]:.3g})" for i in over), meta, WARN)
    return Outcome("validation_error", True, "validation RMSE within the model card's bound", meta, WARN)


def check_checkpoint(spec: catalogue.Checkpoint, path: str | os.PathLike) -> list[Outcome]:
    """The three checkpoint checks (:data:`CHECKPOINT_CHECKS`) of ``path``, trained as ``spec``.

    A file that does not read fails all three with the reason. FlowFitNet's numpy export
    (``<name>.npz`` beside it) is checked too when present: finite, and loadable.
    """
    path = Path(path)
    try:
        ckpt = _read_raw(path)
    except SynthstabError as err:
        return [Outcome(name, False, str(err), {"path": str(path)}, WARN if name == "validation_error" else ERROR)
                for name in CHECKPOINT_CHECKS]
    npz = inference_weights(path) if spec.head == "fit" else None
    npz = npz if npz is not None and npz.is_file() else None
    bad = _non_finite_tensors(ckpt["model"])
    if npz is not None:
        try:
            bad += [f"{npz.name}:{k}" for k in _non_finite_arrays(npz)]
        except Exception as exc:  # a broken zip: its weights cannot be shown finite
            bad.append(f"{npz.name} unreadable ({type(exc).__name__})")
    finite = Outcome("finite_weights", not bad,
                     f"non-finite weights: {', '.join(bad)}" if bad else "all weights finite",
                     {"path": str(path), "non_finite": bad, "tensors": len(ckpt["model"]),
                      **({"inference_weights": str(npz)} if npz else {})})
    problems = _config_problems(spec, ckpt)
    if not problems and not bad:  # the network must build and take the weights (finite weights only load)
        from pipeline.estimation.checkpoints import load_model
        from pipeline.estimation.flowfit_numpy import load_inference_weights

        try:
            load_model(path)
            if npz is not None:
                exported = load_inference_weights(npz)
                if exported.config != dict(ckpt["model_config"]):
                    problems.append(f"{npz.name} was exported from another configuration")
        except SynthstabError as err:
            problems.append(str(err))
    config = Outcome("config_in_bounds", not problems, "; ".join(problems) or "configuration within bounds",
                     {"model_config": ckpt.get("model_config"), "head": ckpt.get("head")})
    return [finite, config, _validation(spec, ckpt)]


# --------------------------------------------------------------------------- stabilized outputs

OUTPUT_CHECKS = {
    "outputs_decode": "every stabilized video decodes",
    "frames_and_size": "every stabilized video has the input's frame count and frame size",
    "no_border": "no fill border at the frame edges (near-black band beyond what the input's margin explains)",
}

#: Width of the edge band the border measure looks at (pixels).
BAND_PX = 2
#: A pixel is near-black when every channel is at most this (8-bit; H.264 black decodes to ~0-20).
BLACK_LEVEL = 32
#: The input's outer margin (fraction of the frame's height or width) that the output's edge may show.
MARGIN_FRACTION = 0.15
#: Largest excess of near-black pixels on one side of a frame that is not a border.
MAX_BORDER_EXCESS = 0.25
SIDES = ("top", "bottom", "left", "right")


@dataclass
class VideoScan:
    """What one decoding pass learned about a video.

    Attributes
    ----------
    error : why it does not decode (empty when it does).
    frames : frames decoded; size : ``(width, height)`` of the first (None: none decoded).
    band : ``(frames, 4)`` near-black fraction of the outer :data:`BAND_PX` band per side
        (:data:`SIDES` order).
    margin : ``(frames, 4)`` largest near-black fraction of one row / column within the outer
        :data:`MARGIN_FRACTION` per side (only when scanned with ``margin=True``).
    """

    path: str
    error: str = ""
    frames: int = 0
    size: tuple[int, int] | None = None
    band: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    margin: np.ndarray | None = None


def _near_black(region: np.ndarray) -> np.ndarray:
    return region.max(axis=2) <= BLACK_LEVEL


def edge_band(frame: np.ndarray, band: int = BAND_PX) -> np.ndarray:
    """``(4,)`` near-black fraction of the outer ``band`` rows / columns, per side."""
    return np.array([_near_black(frame[:band]).mean(), _near_black(frame[-band:]).mean(),
                     _near_black(frame[:, :band]).mean(), _near_black(frame[:, -band:]).mean()])


def margin_reference(frame: np.ndarray, fraction: float = MARGIN_FRACTION, band: int = BAND_PX) -> np.ndarray:
    """``(4,)`` largest near-black fraction of a single row (top, bottom) or column (left,
    right) within the outer ``fraction`` of the frame, per side."""
    h, w = frame.shape[:2]
    mh, mw = max(band, round(fraction * h)), max(band, round(fraction * w))
    return np.array([_near_black(frame[:mh]).mean(axis=1).max(), _near_black(frame[-mh:]).mean(axis=1).max(),
                     _near_black(frame[:, :mw]).mean(axis=0).max(), _near_black(frame[:, -mw:]).mean(axis=0).max()])


def scan_video(path: str | os.PathLike, *, margin: bool = False) -> VideoScan:
    """Decode ``path`` once: frame count, size, the edge band (and the margin reference)."""
    scan = VideoScan(str(path))
    bands, margins = [], []
    try:
        for frame in video_io.iter_frames(path):
            if scan.size is None:
                scan.size = (frame.shape[1], frame.shape[0])
            bands.append(edge_band(frame))
            if margin:
                margins.append(margin_reference(frame))
    except VideoError as err:
        scan.error = str(err)
    scan.frames = len(bands)
    if not bands and not scan.error:
        scan.error = "no frame decodes"
    scan.band = np.array(bands).reshape(-1, 4)
    scan.margin = np.array(margins).reshape(-1, 4) if margin else None
    return scan


def border_excess(output: VideoScan, source: VideoScan) -> np.ndarray:
    """``(frames, 4)`` near-black fraction of the output's edge band beyond the input's margin
    reference, frame by frame (the first ``min`` frames of both)."""
    if source.margin is None:
        raise ValueError("scan the input with margin=True")
    n = min(len(output.band), len(source.margin))
    return output.band[:n] - source.margin[:n]


def check_outputs(source: str | os.PathLike, outputs: Mapping[str, str | os.PathLike], *,
                  border_exempt: Iterable[str] = (), max_excess: float = MAX_BORDER_EXCESS) -> list[Outcome]:
    """The three output checks (:data:`OUTPUT_CHECKS`) of every method's video against ``source``.

    Parameters
    ----------
    source : the video the methods stabilized.
    outputs : method name -> its stabilized video.
    border_exempt : methods whose borders are reported but do not fail ``no_border`` (external
        baselines that show borders by design, e.g. the ``vidstab`` package's black fill).
    max_excess : :data:`MAX_BORDER_EXCESS`.
    """
    ref = scan_video(source, margin=True)
    exempt = set(border_exempt)
    scans = {name: scan_video(path) for name, path in outputs.items()}
    if ref.error:
        return [Outcome(name, False, f"the input does not decode: {ref.error}", {"input": str(source)})
                for name in OUTPUT_CHECKS]
    bad_decode = {n: s.error for n, s in scans.items() if s.error}
    if not scans:
        message = "no method produced a video"
    elif bad_decode:
        message = f"{len(bad_decode)} of {len(scans)} outputs do not decode: {', '.join(bad_decode)}"
    else:
        message = f"all {len(scans)} outputs decode"
    decode = Outcome("outputs_decode", bool(scans) and not bad_decode, message,
                     {"outputs": {n: s.error or "ok" for n, s in scans.items()}})
    mismatched = {n: f"{s.frames} frames {s.size[0]}x{s.size[1]}" for n, s in scans.items()
                  if not s.error and (s.frames != ref.frames or s.size != ref.size)}
    shape = Outcome("frames_and_size", not mismatched,
                    "input has {} frames {}x{}; ".format(ref.frames, *ref.size)
                    + (f"differ: {', '.join(f'{n} ({v})' for n, v in mismatched.items())}" if mismatched else
                       "every output matches"),
                    {"input": {"frames": ref.frames, "width": ref.size[0], "height": ref.size[1]},
                     "mismatched": mismatched})
    per_method, bordered = {}, []
    for name, scan in scans.items():
        if scan.error:
            continue
        excess = border_excess(scan, ref)
        flagged = (excess > max_excess).any(axis=1) if len(excess) else np.zeros(0, bool)
        worst = float(excess.max()) if excess.size else 0.0
        side = SIDES[int(np.unravel_index(np.argmax(excess), excess.shape)[1])] if excess.size else ""
        per_method[name] = {"bordered_frames": int(flagged.sum()), "worst_excess": round(worst, 3),
                            "worst_side": side, "exempt": name in exempt}
        if flagged.any() and name not in exempt:
            bordered.append(name)
    border = Outcome("no_border", not bordered,
                     f"fill border in {', '.join(bordered)}" if bordered else "no fill border",
                     {"methods": per_method, "max_excess": max_excess, "band_px": BAND_PX,
                      "black_level": BLACK_LEVEL, "margin_fraction": MARGIN_FRACTION})
    return [decode, shape, border]
