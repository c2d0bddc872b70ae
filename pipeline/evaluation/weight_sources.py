"""Which weights a learned estimator loads: the checkpoint the pipeline trained, or the shipped one.

Every learned estimator of :data:`pipeline.core.catalogue.ESTIMATORS` loads the files of its
checkpoints from one folder (:func:`pipeline.estimation.factory.make_estimator`). This module
picks that folder, per estimator, from a declared *source*:

- ``"auto"`` (the default): the checkpoints the pipeline trained under its storage root
  (``models/<profile>/``, :meth:`pipeline.core.layout.Layout.models`) when every checkpoint
  of the estimator is there and finished training, else the shipped ones
  (:data:`pipeline.core.layout.SHIPPED_WEIGHTS`, ``assets/models``). So a clean checkout
  runs on the shipped weights, and retraining moves the results with no copy.
- ``"trained"``: the trained checkpoints only (an estimator without them is not available).
- ``"shipped"``: ``assets/models`` only.
- an explicit folder (:func:`choose`'s ``folder``) overrides the source.

An estimator's checkpoints always come from one folder (``f_tr`` and ``f_rs`` of one
training, never a trained ``f_tr`` with a shipped ``f_rs``).

*Finished* means: FlowFitNet (head ``fit``) has its numpy export (``f_fit.npz``, written by
the learning asset after the last epoch) no older than ``f_fit.pt``; the other networks'
``.pt`` has run every epoch of its training configuration. A checkpoint being trained, or
one left by an interrupted training, is passed over (``auto``) with the reason said.

Plain Python (no Dagster); reading a ``.pt`` to see its epochs imports torch, which the
estimator that loads it needs anyway.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

from pipeline.core import catalogue
from pipeline.core.errors import SynthstabError
from pipeline.core.layout import SHIPPED_WEIGHTS, inference_weights
from pipeline.estimation.factory import weight_files

AUTO, TRAINED, SHIPPED, FOLDER = "auto", "trained", "shipped", "folder"
#: The sources a configuration may name (``FOLDER`` is implied by an explicit folder).
SOURCES = (AUTO, TRAINED, SHIPPED)
#: Hex digits of a file's SHA-256 recorded beside its path (enough to tell two trainings apart).
SHA_PREFIX = 12


@dataclass(frozen=True)
class WeightsChoice:
    """Where one learned estimator's weights come from.

    Attributes
    ----------
    estimator : the estimator's name (``"learned"``, ``"learned-paper"``, ...).
    source : ``"trained"``, ``"shipped"`` or ``"folder"`` (an explicit folder).
    folder : the folder passed to :func:`~pipeline.estimation.factory.make_estimator`.
    note : why the trained checkpoints were passed over (source ``auto``), else empty.
    error : why the estimator cannot run from the requested source (source ``trained`` and
        nothing finished trained); empty when it can.
    """

    estimator: str
    source: str
    folder: Path
    note: str = ""
    error: str = ""

    @property
    def files(self) -> list[Path]:
        """The files the estimator reads from :attr:`folder`."""
        return loaded_files(self.estimator, self.folder)


def is_learned(estimator: str) -> bool:
    """Whether ``estimator`` (a name of the catalogue) loads trained weights."""
    entry = catalogue.ESTIMATORS.get(estimator)
    return bool(entry and entry.learned)


def _is_flowfit(estimator: str) -> bool:
    return [catalogue.CHECKPOINTS[c].head for c in catalogue.estimator(estimator).checkpoints] == ["fit"]


def loaded_files(estimator: str, folder: str | os.PathLike) -> list[Path]:
    """The files ``make_estimator(estimator, weights=folder)`` reads: FlowFitNet's numpy
    export when it is there (as the factory prefers it), else each checkpoint's ``.pt``."""
    files = weight_files(estimator, folder)
    if _is_flowfit(estimator) and inference_weights(files[0]).is_file():
        return [inference_weights(files[0])]
    return files


def training_progress(checkpoint: Path) -> tuple[int, int]:
    """``(epochs run, epochs planned)`` of a training checkpoint; SynthstabError if unreadable."""
    from pipeline.estimation.checkpoints import read_checkpoint  # torch: only for a .pt

    ckpt = read_checkpoint(checkpoint)
    planned = (ckpt.get("train_config") or {}).get("epochs")
    done = int(ckpt.get("epoch", -1)) + 1
    return done, int(planned) if planned is not None else done


def unfinished(estimator: str, trained_folder: str | os.PathLike) -> str | None:
    """Why the trained checkpoints of ``estimator`` in ``trained_folder`` cannot be used
    (missing, being trained, unreadable); ``None`` when every one is finished."""
    folder = Path(trained_folder)
    for name in catalogue.estimator(estimator).checkpoints:
        spec = catalogue.CHECKPOINTS[name]
        pt = folder / spec.file
        if spec.head == "fit" and inference_weights(pt).is_file():
            npz = inference_weights(pt)
            # the export follows the last epoch: a newer .pt is a training under way
            if pt.is_file() and pt.stat().st_mtime > npz.stat().st_mtime:
                return f"{npz.name} is older than {pt.name} in '{folder}' (a training under way?)"
            continue
        if not pt.is_file():
            return f"{spec.file} is not trained in '{folder}'"
        try:
            done, planned = training_progress(pt)
        except SynthstabError as err:
            return str(err)
        if done < planned:
            return f"{spec.file} in '{folder}' has run {done} of {planned} epochs"
    return None


def choose(estimator: str, *, trained_folder: str | os.PathLike, source: str = AUTO,
           folder: str | os.PathLike | None = None,
           shipped_folder: str | os.PathLike = SHIPPED_WEIGHTS) -> WeightsChoice:
    """The weights folder of one learned estimator (see the module docstring).

    Parameters
    ----------
    estimator : a learned estimator of the catalogue.
    trained_folder : where the pipeline writes its checkpoints (``Layout.models(profile)``).
    source : ``"auto"``, ``"trained"`` or ``"shipped"``.
    folder : an explicit folder; when given it is used as it is (source ``"folder"``).
    shipped_folder : the shipped weights (default ``assets/models``).

    Raises
    ------
    ValueError for an unknown source or a non-learned estimator.
    """
    if not is_learned(estimator):
        raise ValueError(f"{estimator!r} is not a learned estimator")
    if folder:
        return WeightsChoice(estimator, FOLDER, Path(folder))
    if source not in SOURCES:
        raise ValueError(f"weights source {source!r} is not one of {', '.join(SOURCES)}")
    if source == SHIPPED:
        return WeightsChoice(estimator, SHIPPED, Path(shipped_folder))
    why = unfinished(estimator, trained_folder)
    if why is None:
        return WeightsChoice(estimator, TRAINED, Path(trained_folder))
    if source == TRAINED:
        return WeightsChoice(estimator, TRAINED, Path(trained_folder), error=f"no finished trained weights: {why}")
    return WeightsChoice(estimator, SHIPPED, Path(shipped_folder), note=f"shipped weights used: {why}")


def training_schedule(estimator: str, folder: str | os.PathLike) -> str | None:
    """The training schedule (a name of :data:`pipeline.training.config.SCHEDULES`, e.g.
    ``paper-cpu``) that every ``.pt`` checkpoint of ``estimator`` in ``folder`` was trained
    with; ``"mixed"`` when they differ, ``None`` when a file is missing or matches none."""
    from pipeline.estimation.checkpoints import read_checkpoint  # torch: only for a .pt
    from pipeline.training.config import schedule_of

    names = set()
    for path in weight_files(estimator, folder):
        if not path.is_file():
            return None
        try:
            ckpt = read_checkpoint(path)
        except SynthstabError:
            return None
        names.add(schedule_of(str(ckpt.get("head")), ckpt.get("train_config") or {}))
    if len(names) != 1:
        return "mixed" if names else None
    return names.pop()


def sha256_prefix(path: str | os.PathLike, n: int = SHA_PREFIX) -> str:
    """The first ``n`` hex digits of a file's SHA-256."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:n]


def describe(choice: WeightsChoice) -> list[dict]:
    """One row per file the estimator loads: ``estimator``, ``source``, ``path``, ``sha256``
    (prefix; empty for a missing file), ``note``."""
    rows = []
    for path in choice.files:
        rows.append({"estimator": choice.estimator, "source": choice.source, "path": str(path),
                     "sha256": sha256_prefix(path) if path.is_file() else "", "note": choice.note})
    return rows
