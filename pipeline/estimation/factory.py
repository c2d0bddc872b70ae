"""One factory for every estimator of the catalogue: ``make_estimator(name, *, weights=None)``.

The names, families and checkpoint files come from :data:`pipeline.core.catalogue.ESTIMATORS`;
this module only knows how to build each family. Learned estimators import torch lazily, so
building a classical one stays cheap.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from pipeline.core import catalogue
from pipeline.core.errors import SynthstabError
from pipeline.core.layout import SHIPPED_WEIGHTS, inference_weights
from pipeline.estimation.classical import FeatureEstimator, FlowTrackEstimator

#: Estimator names, in catalogue order.
ESTIMATORS: tuple[str, ...] = tuple(catalogue.ESTIMATORS)
#: Learned estimators and the checkpoint files each loads (from a weights folder).
LEARNED_VARIANTS: dict[str, tuple[str, ...]] = {e.name: e.files for e in catalogue.ESTIMATORS.values() if e.learned}
#: Everything that needs no trained weights (classical estimators and the untrained dense fit).
CLASSICAL_METHODS: tuple[str, ...] = tuple(n for n in ESTIMATORS if n not in LEARNED_VARIANTS)
DEFAULT_METHOD = catalogue.DEFAULT_ESTIMATOR


def weight_files(name: str, weights: str | os.PathLike | None = None) -> list[Path]:
    """The checkpoint files of a learned estimator in ``weights`` (default: the shipped ones)."""
    folder = Path(weights) if weights else SHIPPED_WEIGHTS
    return [folder / f for f in catalogue.estimator(name).files]


def missing_weights(name: str, weights: str | os.PathLike | None = None) -> str | None:
    """Why a learned estimator cannot be built from ``weights`` (None when it can, or is not learned)."""
    files = weight_files(name, weights)
    missing = [f.name for f in files if not f.is_file() and not inference_weights(f).is_file()]
    if not missing:
        return None
    folder = files[0].parent
    return f"no weights for '{name}' in '{folder}' (need {', '.join(missing)}); train them with the pipeline or pass --weights"


def make_estimator(name: str, *, weights: str | os.PathLike | None = None, **options: Any):
    """The estimator ``name`` of :data:`pipeline.core.catalogue.ESTIMATORS`.

    Parameters
    ----------
    name : e.g. ``"klt"``, ``"sift-ransac"``, ``"learned"``.
    weights : folder holding a learned estimator's checkpoints (default ``assets/models``);
        ignored by estimators that need none.
    **options : tuning arguments of the estimator's class (``max_side``, ``device``, ...).

    Raises
    ------
    ValueError for an unknown name; :class:`SynthstabError` for missing or unreadable weights.
    """
    entry = catalogue.estimator(name)
    if entry.family == "klt":
        return FlowTrackEstimator(**options)
    if entry.family == "feature":
        feature, robust = name.split("-", 1)
        return FeatureEstimator(feature, robust, **options)
    if entry.family == "dense-fit":  # FlowFitNet's pipeline without its learned part
        from pipeline.estimation.flowfit import FlowFitEstimator
        from pipeline.estimation.flowfit_numpy import FlowFitWeights
        from pipeline.estimation.network_input import FLOWFIT_SIZE

        est = FlowFitEstimator(FlowFitWeights.huber_only(FLOWFIT_SIZE), **options)
    else:
        reason = missing_weights(name, weights)
        if reason:
            raise SynthstabError(reason)
        files = weight_files(name, weights)
        if [catalogue.CHECKPOINTS[c].head for c in entry.checkpoints] == ["fit"]:
            from pipeline.estimation.flowfit import FlowFitEstimator

            exported = inference_weights(files[0])  # numpy weights: no torch import
            est = FlowFitEstimator.from_checkpoint(exported if exported.is_file() else files[0], **options)
        else:  # the paper's networks (and their ablations) see a 256x256 crop of their own
            from pipeline.estimation.learned import LearnedEstimator

            options.pop("max_side", None)
            est = LearnedEstimator(*files, **options)
    est.name = name
    return est
