"""Synthetic datasets and size profiles (which recipes make up VSNC35Synth-like etc.).

Datasets (paper, "Synthetic Data"):

- ``vsnc35``: normal weather, day (training; the paper's VSNC35Synth).
- ``vsac65``: normal, rain, fog, snow, day and night (the "more data" ablation; VSAC65Synth).
- ``adverse_test``: held-out fog / rain / snow / night with their own seeds (evaluation).

Profiles scale them: ``tiny`` (tests, seconds), ``default`` (the README demo on a 2-core
CPU), ``paper`` (35 / 65 videos of ~400 frames). The active profile comes from
``SYNTHSTAB_PROFILE`` (default ``default``) because partitions are fixed at load time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core import settings
from pipeline.core.conditions import ADVERSE_CONDITIONS, NORMAL
from pipeline.silver.recipe import SceneRecipe, sample_recipe


@dataclass(frozen=True)
class Profile:
    name: str
    n_videos: dict[str, int]
    n_frames: int
    frame_jitter: int      # +- frames around n_frames per video (paper: 400 on average)
    width: int
    height: int
    complexity: float      # scales object counts and street length


PROFILES = {
    "tiny": Profile("tiny", {"vsnc35": 2, "vsac65": 2, "adverse_test": 4}, n_frames=10, frame_jitter=0,
                    width=160, height=96, complexity=0.25),
    "default": Profile("default", {"vsnc35": 6, "vsac65": 10, "adverse_test": 8}, n_frames=72, frame_jitter=12,
                       width=456, height=256, complexity=0.6),
    "paper": Profile("paper", {"vsnc35": 35, "vsac65": 65, "adverse_test": 40}, n_frames=400, frame_jitter=60,
                     width=456, height=256, complexity=1.0),
}

#: The conditions (:mod:`pipeline.core.conditions`) each dataset's videos cycle through, in
#: order (the order fixes every video's recipe: VSAC65's is not the vocabulary's).
DATASET_CONDITIONS = {
    "vsnc35": (NORMAL,),
    "vsac65": (NORMAL, "rain", "fog", "snow", "night"),
    "adverse_test": ADVERSE_CONDITIONS,
}
# Disjoint seed ranges: the test set never shares a world with training data.
DATASET_SEED_BASE = {"vsnc35": 100_000, "vsac65": 200_000, "adverse_test": 900_000}


def active_profile() -> Profile:
    """The profile named by ``SYNTHSTAB_PROFILE`` (default ``default``)."""
    name = settings.current().profile
    if name not in PROFILES:
        raise ValueError(f"SYNTHSTAB_PROFILE={name!r} is not one of {', '.join(PROFILES)}")
    return PROFILES[name]


def video_key(dataset: str, index: int) -> str:
    """Partition key of one synthetic video, e.g. ``vsnc35-007``."""
    return f"{dataset}-{index:03d}"


def parse_key(key: str) -> tuple[str, int]:
    dataset, _, index = key.rpartition("-")
    if dataset not in DATASET_CONDITIONS or not index.isdigit():
        raise ValueError(f"not a synthetic video key: {key!r}")
    return dataset, int(index)


def recipe_for(key: str, profile: Profile | None = None) -> SceneRecipe:
    """The recipe of one video: its condition cycles through the dataset's conditions."""
    profile = profile or active_profile()
    dataset, index = parse_key(key)
    conditions = DATASET_CONDITIONS[dataset]
    seed = DATASET_SEED_BASE[dataset] + index
    rng = np.random.default_rng(seed)
    n_frames = profile.n_frames + (int(rng.integers(-profile.frame_jitter, profile.frame_jitter + 1))
                                   if profile.frame_jitter else 0)
    return sample_recipe(seed, name=key, condition=conditions[index % len(conditions)], n_frames=n_frames,
                         width=profile.width, height=profile.height, complexity=profile.complexity)


def dataset_keys(dataset: str, profile: Profile | None = None) -> list[str]:
    profile = profile or active_profile()
    return [video_key(dataset, i) for i in range(profile.n_videos[dataset])]


def every_nth_per_condition(dataset: str, every: int, profile: Profile | None = None) -> list[str]:
    """A subset of ``dataset``'s keys that keeps its mix of conditions: every ``every``-th
    video *of each condition* (conditions cycle, so a plain ``keys[::every]`` can pick one
    condition only, e.g. every 4th held-out video is all fog)."""
    if every < 1:
        raise ValueError(f"every must be a positive integer, got {every}")
    n_conditions = len(DATASET_CONDITIONS[dataset])
    return [k for k in dataset_keys(dataset, profile) if (parse_key(k)[1] // n_conditions) % every == 0]


def all_keys(profile: Profile | None = None) -> list[str]:
    profile = profile or active_profile()
    return [k for d in DATASET_CONDITIONS for k in dataset_keys(d, profile)]
