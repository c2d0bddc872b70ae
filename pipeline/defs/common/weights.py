"""The learned weights as part of the asset graph, shared by every domain that stabilizes or evaluates.

- Lineage: the checkpoint assets (one per :data:`pipeline.core.catalogue.CHECKPOINTS` entry,
  group ``learning``) and the external asset ``shipped_weights`` (``assets/models``, the
  declared default when nothing was trained) are upstream of every asset that runs a
  learned estimator (:func:`weights_deps`). Domains name them by key (they never import
  each other).
- Source: :class:`ModelWeights`, a config block of those assets, names where the weights
  come from; :func:`choose_weights` resolves it per estimator
  (:func:`pipeline.evaluation.weight_sources.choose`) and :func:`weights_metadata` records
  which files were used (path, SHA-256 prefix, trained / shipped) in the materialization.
"""

from __future__ import annotations

from collections.abc import Iterable

import dagster as dg

from pipeline.core import catalogue
from pipeline.core.layout import SHIPPED_WEIGHTS
from pipeline.defs.common.resources import StorageRoot
from pipeline.evaluation import weight_sources

SHIPPED_WEIGHTS_KEY = "shipped_weights"


class ModelWeights(dg.Config):
    """Where the learned estimators' weights come from (a block of each stabilization and
    evaluation asset's config: ``{"weights": {"source": "shipped"}}``).

    ``source``: ``"auto"`` (default) — the checkpoints this pipeline trained under the storage
    root (``models/<profile>/``) when finished, else the shipped ``assets/models``;
    ``"trained"`` — trained ones only (an estimator without them is skipped); ``"shipped"`` —
    ``assets/models`` only. ``folder``: an explicit weights folder, overriding ``source``.
    """

    source: str = weight_sources.AUTO
    folder: str = ""


def checkpoint_keys() -> list[dg.AssetKey]:
    """The checkpoint assets, in catalogue order."""
    return [dg.AssetKey(name) for name in catalogue.CHECKPOINTS]


def weights_deps() -> list[dg.AssetKey]:
    """What an asset that runs learned estimators depends on: every checkpoint asset and the
    shipped weights (which one it reads is :class:`ModelWeights`' choice, per run)."""
    return [*checkpoint_keys(), dg.AssetKey(SHIPPED_WEIGHTS_KEY)]


def shipped_weights_asset() -> dg.AssetsDefinition:
    """``assets/models`` as an external asset: shipped with the code, never materialized here
    (an ``AssetsDefinition`` of the spec, so it lists with the others' ``keys``)."""
    return dg.AssetsDefinition(specs=[dg.AssetSpec(
        SHIPPED_WEIGHTS_KEY, group_name="learning",
        description="The checkpoints shipped in assets/models (see its MODEL_CARD.md): what the learned "
                    "estimators load when this storage root has no finished trained checkpoint.",
        metadata={"path": dg.MetadataValue.path(str(SHIPPED_WEIGHTS)),
                  "files": dg.MetadataValue.json(sorted(c.file for c in catalogue.CHECKPOINTS.values()))})])


def choose_weights(context, config: ModelWeights, storage: StorageRoot, profile: str,
                   estimators: Iterable[str]) -> dict[str, weight_sources.WeightsChoice]:
    """The weights of every learned estimator of ``estimators`` (others are left out); a
    passed-over trained checkpoint is logged, an unknown source is a ``dg.Failure``."""
    trained = storage.layout().models(profile)
    choices = {}
    for name in dict.fromkeys(estimators):
        if name in choices or not weight_sources.is_learned(name):
            continue
        try:
            choice = weight_sources.choose(name, trained_folder=trained, source=config.source,
                                           folder=config.folder or None)
        except ValueError as err:
            raise dg.Failure(str(err)) from None
        if choice.note:
            context.log.info(f"{name}: {choice.note}")
        choices[name] = choice
    return choices


def weights_metadata(choices: dict[str, weight_sources.WeightsChoice]) -> dict[str, dg.MetadataValue]:
    """``weights`` (one row per file loaded: estimator, source, path, sha256 prefix) and
    ``weights_sources`` (estimator -> trained / shipped / folder) for a MaterializeResult."""
    rows = [row for choice in choices.values() for row in weight_sources.describe(choice)]
    return {"weights": dg.MetadataValue.json(rows),
            "weights_sources": dg.MetadataValue.json({n: c.source for n, c in choices.items()})}
