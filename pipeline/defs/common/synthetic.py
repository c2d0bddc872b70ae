"""Synthetic-video partitions and recipes, shared by the synthetic, learning and evaluation domains."""

from __future__ import annotations

import dagster as dg

from pipeline.defs.common.resources import StorageRoot
from pipeline.silver import datasets
from pipeline.silver.recipe import SceneRecipe


def video_partitions(profile: datasets.Profile) -> dg.StaticPartitionsDefinition:
    """One partition per synthetic video of the profile (training and held-out alike)."""
    return dg.StaticPartitionsDefinition(datasets.all_keys(profile))


def partitions_of(names, profile: datasets.Profile) -> dg.SpecificPartitionsPartitionMapping:
    """A dependency on the partitions of the datasets ``names`` only (e.g. a network on its
    training videos, never the held-out ones)."""
    return dg.SpecificPartitionsPartitionMapping([k for d in names for k in datasets.dataset_keys(d, profile)])


def load_recipe(storage: StorageRoot, profile: datasets.Profile, key: str) -> SceneRecipe:
    """The stored recipe of one synthetic video, or a clear failure if it was never made."""
    path = storage.layout().synthetic_video(profile.name, key).recipe
    if not path.is_file():
        raise dg.Failure(f"no recipe for {key}: materialize scene_recipes first")
    return SceneRecipe.from_json(path.read_text())
