"""Scene recipes: every random choice of one synthetic video, drawn from one seed.

A recipe is plain data (JSON-serialisable); ``scene``, ``camera``, ``render``, ``weather``
and ``ground_truth`` are deterministic functions of it. Distributions follow the paper's
"Silver" section: street length and number of crossings random; buildings, props, cars
and people random; an anomaly rate; shake amplitude and frequency uniform per video;
weather sunny / cloudy / partly cloudy / rain / fog / snow; day or night; 24 fps.

A recipe's :attr:`~SceneRecipe.condition` is a name of the one condition vocabulary
(:mod:`pipeline.core.conditions`): the weathers fog, rain and snow are called as the
conditions are, good weather is ``normal`` and darkness ``night``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

import numpy as np

from pipeline.core.conditions import ADVERSE_CONDITIONS, CONDITIONS, NORMAL

#: The kinds of good weather (condition ``normal``) the renderer varies.
NORMAL_WEATHERS = ("sunny", "cloudy", "partly_cloudy")
#: The condition a recipe realises with darkness and lamps rather than a weather.
NIGHT = "night"
#: The weathers that are conditions of their own: every adverse condition but night.
WEATHER_CONDITIONS = tuple(c for c in ADVERSE_CONDITIONS if c != NIGHT)
SCHEMA_VERSION = 1


@dataclass(frozen=True)
class CameraRecipe:
    """The first-person agent and its shake (noise profile with uniform amplitude/frequency)."""

    walk_speed_mps: float = 1.4
    eye_height_m: float = 1.65
    look_ahead_m: float = 6.0
    pan_amplitude_deg: float = 12.0     # slow looking around (intentional motion)
    pan_period_s: float = 6.0
    shake_rotation_deg: float = 1.0     # amplitude of the rotational shake
    shake_translation_m: float = 0.02   # amplitude of the translational shake
    shake_frequency_hz: float = 3.0     # dominant frequency of the shake
    fov_y_deg: float = 50.0


@dataclass(frozen=True)
class SceneRecipe:
    """All parameters of one synthetic video. ``seed`` drives everything not listed."""

    name: str
    seed: int
    n_frames: int = 96
    fps: float = 24.0
    width: int = 456
    height: int = 256
    # street network
    street_length_m: float = 120.0
    n_crossings: int = 1
    street_width_m: float = 8.0
    sidewalk_width_m: float = 3.0
    # buildings and props
    building_density: float = 0.8
    building_height_m: tuple[float, float] = (8.0, 30.0)
    n_benches: int = 6
    n_trash_containers: int = 6
    n_trash_bags: int = 8
    n_trees: int = 10
    n_street_lights: int = 10
    n_poles: int = 8
    # dynamic elements
    n_cars: int = 6
    moving_car_fraction: float = 0.5
    n_people: int = 10
    sitting_fraction: float = 0.3
    anomaly_rate: float = 0.1           # lights off at night / on by day, bags on the road
    # conditions
    weather: str = "sunny"
    weather_strength: float = 0.5       # 0..1: how dense the rain / fog / snow / clouds are
    night: bool = False
    camera: CameraRecipe = field(default_factory=CameraRecipe)
    schema_version: int = SCHEMA_VERSION

    @property
    def condition(self) -> str:
        """The evaluation label (:data:`CONDITIONS`): ``night`` wins over weather; sunny and
        cloudy are ``normal``."""
        if self.night:
            return NIGHT
        return self.weather if self.weather in WEATHER_CONDITIONS else NORMAL

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "SceneRecipe":
        data = json.loads(text)
        if data.get("schema_version") != SCHEMA_VERSION:
            raise ValueError(f"recipe schema {data.get('schema_version')} is not {SCHEMA_VERSION}")
        data["camera"] = CameraRecipe(**data["camera"])
        data["building_height_m"] = tuple(data["building_height_m"])
        return cls(**data)


def sample_recipe(seed: int, *, name: str | None = None, condition: str | None = None, n_frames: int = 96,
                  width: int = 456, height: int = 256, complexity: float = 1.0) -> SceneRecipe:
    """Draw a recipe. ``condition`` in :data:`CONDITIONS` fixes weather/night (``None``:
    any); ``complexity`` in (0, 1] scales counts and street length (small for tests)."""
    rng = np.random.default_rng(seed)
    if condition is None:
        condition = str(rng.choice(CONDITIONS))
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; choose one of {', '.join(CONDITIONS)}")
    night = condition == NIGHT
    weather = condition if condition in WEATHER_CONDITIONS else str(rng.choice(NORMAL_WEATHERS))
    if night and rng.random() < 0.3:  # some nights are also wet or hazy
        weather = str(rng.choice(["rain", "fog"]))

    def count(lo: int, hi: int) -> int:
        return int(round(rng.integers(lo, hi + 1) * complexity))

    camera = CameraRecipe(
        walk_speed_mps=float(rng.uniform(0.8, 1.8)),
        eye_height_m=float(rng.uniform(1.5, 1.8)),
        look_ahead_m=float(rng.uniform(4.0, 9.0)),
        pan_amplitude_deg=float(rng.uniform(0.0, 25.0)),
        pan_period_s=float(rng.uniform(4.0, 10.0)),
        shake_rotation_deg=float(rng.uniform(0.2, 2.0)),
        shake_translation_m=float(rng.uniform(0.005, 0.05)),
        shake_frequency_hz=float(rng.uniform(1.0, 6.0)),
        fov_y_deg=float(rng.uniform(40.0, 60.0)),
    )
    return SceneRecipe(
        name=name or f"synth_{seed:06d}", seed=int(seed), n_frames=int(n_frames), width=int(width),
        height=int(height),
        street_length_m=float(rng.uniform(60.0, 200.0) * max(complexity, 0.3)),
        n_crossings=int(rng.integers(0, 4) if complexity >= 0.5 else rng.integers(0, 2)),
        street_width_m=float(rng.uniform(6.0, 12.0)), sidewalk_width_m=float(rng.uniform(2.0, 4.5)),
        building_density=float(rng.uniform(0.5, 1.0)),
        building_height_m=(float(rng.uniform(5.0, 10.0)), float(rng.uniform(15.0, 45.0))),
        n_benches=count(2, 10), n_trash_containers=count(2, 10), n_trash_bags=count(0, 15),
        n_trees=count(4, 20), n_street_lights=count(4, 16), n_poles=count(2, 12),
        n_cars=count(2, 14), moving_car_fraction=float(rng.uniform(0.2, 0.7)),
        n_people=count(3, 25), sitting_fraction=float(rng.uniform(0.1, 0.5)),
        anomaly_rate=float(rng.uniform(0.0, 0.3)),
        weather=weather, weather_strength=float(rng.uniform(0.3, 1.0)), night=night, camera=camera,
    )
