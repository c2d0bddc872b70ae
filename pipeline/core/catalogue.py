"""The method catalogue: every checkpoint, estimator, smoother and evaluated method, declared once.

Everything that lists methods derives from here: the estimator factory
(:func:`pipeline.estimation.make_estimator`), the smoother registry
(:data:`pipeline.stabilizer.smoothing.SMOOTHERS`), the training assets (one per
:data:`CHECKPOINTS` entry), the evaluation runs and the report's labels, the CLI's choices
and the Makefile's model list (``python -m pipeline.core.catalogue checkpoints``).

Plain data only (no torch, no OpenCV): importing the catalogue is free.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

#: Network heads and the columns ``(start, stop)`` of the motion ``(tx, ty, theta, s)`` each
#: predicts: ``tr`` -> (tx, ty), ``rs`` -> (theta, s), ``all`` -> all four (one AffineNet),
#: ``fit`` -> all four, FlowFitNet (learned confidences + weighted least squares; beyond the paper).
HEADS: dict[str, tuple[int, int]] = {"tr": (0, 2), "rs": (2, 4), "all": (0, 4), "fit": (0, 4)}


@dataclass(frozen=True)
class Checkpoint:
    """One trained network: the Dagster asset ``name`` writes ``<name>.pt``.

    Attributes
    ----------
    head : one of :data:`HEADS`.
    datasets : Silver datasets it trains on (``vsnc35``, ``vsac65``).
    use_flow : whether the network sees the optical flow (the no-flow ablation does not).
    """

    name: str
    head: str
    datasets: tuple[str, ...]
    use_flow: bool = True
    description: str = ""

    @property
    def file(self) -> str:
        return f"{self.name}.pt"

    @property
    def full_frame(self) -> bool:
        """FlowFitNet sees the whole frame; the paper's networks a 256x256 centre crop."""
        return self.head == "fit"


@dataclass(frozen=True)
class Estimator:
    """A pair-motion estimator (``--motion NAME``).

    Attributes
    ----------
    family : ``"klt"``, ``"feature"`` (ORB/SIFT x robust fit), ``"learned"`` (networks of
        ``checkpoints``) or ``"dense-fit"`` (FlowFitNet's fit without its learned part).
    checkpoints : names of :data:`CHECKPOINTS` a learned estimator loads, in order.
    label : how tables name it.
    """

    name: str
    family: str
    description: str
    checkpoints: tuple[str, ...] = ()
    label: str = ""

    @property
    def learned(self) -> bool:
        return bool(self.checkpoints)

    @property
    def files(self) -> tuple[str, ...]:
        return tuple(CHECKPOINTS[c].file for c in self.checkpoints)


@dataclass(frozen=True)
class Smoother:
    """A camera-path smoother (``--smoothing NAME``); its function lives in :mod:`pipeline.stabilizer.smoothing`."""

    name: str
    description: str


#: Kinds of evaluated method: our stabilizer (an estimator + a smoother) or an external baseline.
STABILIZER, FFMPEG_VIDSTAB, PYTHON_VIDSTAB = "stabilizer", "ffmpeg-vidstab", "python-vidstab"
EXTERNAL_KINDS = (FFMPEG_VIDSTAB, PYTHON_VIDSTAB)


@dataclass(frozen=True)
class Method:
    """An evaluated method: a row of the metric tables.

    Attributes
    ----------
    motion, smoothing : estimator and smoother names (empty for external baselines).
    kind : :data:`STABILIZER`, :data:`FFMPEG_VIDSTAB` or :data:`PYTHON_VIDSTAB`.
    label : the row's name in the report (the paper's ablation wording where it is one).
    ablation : a row of the ablation table (the paper's Table 4 and our own variants), shown
        first, in catalogue order (:func:`ablation_order`).
    """

    name: str
    motion: str = ""
    smoothing: str = ""
    kind: str = STABILIZER
    description: str = ""
    label: str = ""
    ablation: bool = False
    fill: str = "none"  # "neighbours": our stabilizer full-frame (the border filled, no crop)

    @property
    def external(self) -> bool:
        return self.kind in EXTERNAL_KINDS


def _index(items) -> dict:
    out = {}
    for item in items:
        if item.name in out:
            raise ValueError(f"{type(item).__name__} {item.name!r} is declared twice")
        out[item.name] = item
    return out


CHECKPOINTS: dict[str, Checkpoint] = _index([
    Checkpoint("f_fit", "fit", ("vsnc35", "vsac65"),
               description="FlowFitNet (beyond the paper): learned confidences + weighted LS fit of the flow, "
                           "trained on VSNC35 + VSAC65 (all weathers)"),
    Checkpoint("f_tr", "tr", ("vsnc35",), description="the paper's f_tr (tx, ty), trained on VSNC35Synth-like data"),
    Checkpoint("f_rs", "rs", ("vsnc35",), description="the paper's f_rs (theta, s): same architecture, own weights"),
    Checkpoint("f_single", "all", ("vsnc35",), description="ablation: one network for all four outputs"),
    Checkpoint("f_tr_noflow", "tr", ("vsnc35",), use_flow=False, description="ablation: f_tr without optical flow"),
    Checkpoint("f_rs_noflow", "rs", ("vsnc35",), use_flow=False, description="ablation: f_rs without optical flow"),
    Checkpoint("f_tr_vsac65", "tr", ("vsnc35", "vsac65"), description="ablation: f_tr with more data (+ VSAC65)"),
    Checkpoint("f_rs_vsac65", "rs", ("vsnc35", "vsac65"), description="ablation: f_rs with more data (+ VSAC65)"),
])

_FEATURES, _ROBUST = ("orb", "sift"), ("ransac", "magsac", "lmeds")

ESTIMATORS: dict[str, Estimator] = _index([
    Estimator("klt", "klt", "Shi-Tomasi corners + pyramidal Lucas-Kanade + RANSAC similarity", label="KLT"),
    Estimator("flowfit-huber", "dense-fit", "Huber IRLS similarity fit of the derained full-frame DIS flow "
              "(FlowFitNet without its learned part)", label="dense flow + Huber fit"),
    Estimator("learned", "learned", "FlowFitNet (learned confidences + weighted least squares of the decluttered "
              "flow) at 128 px, refined by guided Lucas-Kanade tracks", ("f_fit",),
              label="learned (FlowFitNet + guided tracks, beyond the paper)"),
    Estimator("learned-paper", "learned", "the paper's f_tr + f_rs", ("f_tr", "f_rs"),
              label="complete model (f_tr + f_rs)"),
    Estimator("learned-single", "learned", "ablation: one network for all four outputs", ("f_single",),
              label="single network (4 outputs)"),
    Estimator("learned-noflow", "learned", "ablation: the paper's networks without optical flow",
              ("f_tr_noflow", "f_rs_noflow"), label="no optical flow"),
    Estimator("learned-vsac65", "learned", "ablation: the paper's networks trained on VSNC35 + VSAC65",
              ("f_tr_vsac65", "f_rs_vsac65"), label="more data (VSNC35 + VSAC65)"),
    *(Estimator(f"{f}-{r}", "feature", f"{f.upper()} features + {r.upper()} similarity (paper Table 5 baseline)",
                label=f"{f.upper()} affine ({r.upper()})") for f in _FEATURES for r in _ROBUST),
])

SMOOTHERS: dict[str, Smoother] = _index([
    Smoother("envelope_savgol", "the paper's envelopes through the extrema, their average, Savitzky-Golay"),
    Smoother("l1", "Grundmann et al. 2011's L1-optimal path (LP, HiGHS)"),
    Smoother("gaussian", "a Gaussian low-pass of the path"),
])

DEFAULT_SMOOTHER = "envelope_savgol"
# The learned estimator (FlowFitNet + guided tracks): steady in fog, rain, snow and at night
# where KLT and vid.stab fail (synthstab yardstick), as precise as KLT on clean frames.
DEFAULT_ESTIMATOR = "learned"

METHODS: dict[str, Method] = _index([
    Method("ours", "learned", DEFAULT_SMOOTHER, description="FlowFitNet motion + the paper's envelope/SG smoothing",
           label="ours (FlowFitNet + envelope smoothing)", ablation=True),
    Method("ours-full", "learned", DEFAULT_SMOOTHER, fill="neighbours",
           description="ours, full frame: no crop, the border each correction uncovers filled from "
                       "motion-compensated neighbouring frames", label="ours, full frame (no crop)"),
    Method("paper", "learned-paper", DEFAULT_SMOOTHER, description="the paper's complete model (f_tr + f_rs)",
           label="complete model (f_tr + f_rs)", ablation=True),
    Method("single-network", "learned-single", DEFAULT_SMOOTHER,
           description="ablation: one network for all four outputs", label="single network (4 outputs)",
           ablation=True),
    Method("sift-affine", "sift-ransac", DEFAULT_SMOOTHER,
           description="ablation: SIFT + RANSAC affine instead of the networks", label="SIFT affine (RANSAC)",
           ablation=True),
    Method("more-data", "learned-vsac65", DEFAULT_SMOOTHER,
           description="ablation: the paper's networks trained on VSNC35 + VSAC65",
           label="more data (VSNC35 + VSAC65)", ablation=True),
    Method("no-flow", "learned-noflow", DEFAULT_SMOOTHER, description="ablation: networks without optical flow",
           label="no optical flow", ablation=True),
    Method("l1-smoothing", "learned", "l1", description="ablation: L1-optimal smoothing of FlowFitNet motion "
           "(the paper's row uses its own networks)", label="L1-directed smoothing (FlowFitNet motion)",
           ablation=True),
    Method("grundmann-l1", "sift-ransac", "l1", description="baseline: SIFT motion + Grundmann L1 path",
           label="L1 smoothing, SIFT motion (Grundmann)", ablation=True),
    Method("klt", "klt", DEFAULT_SMOOTHER, description="baseline: KLT tracks, our classical estimator",
           label="KLT + envelope smoothing"),
    Method("vidstab", kind=FFMPEG_VIDSTAB, description="baseline: FFmpeg vid.stab (two passes)",
           label="FFmpeg vid.stab"),
    Method("vidstab-python", kind=PYTHON_VIDSTAB,
           description="baseline: the vidstab Python package (GFTT, moving average)", label="vidstab (Python)"),
])


def label(name: str) -> str:
    """A method's or estimator's table label; the name itself when it has none."""
    item = METHODS.get(name) or ESTIMATORS.get(name)
    return (item.label or name) if item else name


def ablation_order() -> list[str]:
    """Names of the ablation table's rows in order: each ablation method, then its estimator
    (results keyed by estimator name, e.g. the affine benchmark's, sort the same way)."""
    names = []
    for m in METHODS.values():
        if m.ablation:
            names += [n for n in (m.name, m.motion) if n and n not in names]
    return names


def estimator(name: str) -> Estimator:
    """The catalogue entry of an estimator; ValueError naming the valid ones otherwise."""
    try:
        return ESTIMATORS[name]
    except KeyError:
        raise ValueError(f"unknown motion estimator {name!r}; choose one of {', '.join(ESTIMATORS)}") from None


def _check() -> None:
    for est in ESTIMATORS.values():
        missing = [c for c in est.checkpoints if c not in CHECKPOINTS]
        if missing:
            raise ValueError(f"estimator {est.name!r} names unknown checkpoints {missing}")
    for m in METHODS.values():
        if m.kind == STABILIZER and (m.motion not in ESTIMATORS or m.smoothing not in SMOOTHERS):
            raise ValueError(f"method {m.name!r} names an unknown estimator or smoother")
    for c in CHECKPOINTS.values():
        if c.head not in HEADS:
            raise ValueError(f"checkpoint {c.name!r} has an unknown head {c.head!r}")


_check()

#: The flow network SilverFlow's checkpoint (an asset beside :data:`CHECKPOINTS`, which are
#: motion heads): ``f_flow.pt``, the learned flow method ``silverflow``.
FLOW_CHECKPOINT = "f_flow"


def main(argv: list[str] | None = None) -> int:
    """``python -m pipeline.core.catalogue {checkpoints|estimators|smoothers|methods}``: names, comma-separated
    (``checkpoints`` ends with :data:`FLOW_CHECKPOINT`)."""
    argv = sys.argv[1:] if argv is None else argv
    tables = {"checkpoints": [*CHECKPOINTS, FLOW_CHECKPOINT], "estimators": ESTIMATORS, "smoothers": SMOOTHERS,
              "methods": METHODS}
    if len(argv) != 1 or argv[0] not in tables:
        print(f"usage: python -m pipeline.core.catalogue {{{'|'.join(tables)}}}", file=sys.stderr)
        return 2
    print(",".join(tables[argv[0]]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
