from collections import Counter

import pytest

from pipeline.silver import datasets
from pipeline.silver.recipe import CONDITIONS, SceneRecipe, sample_recipe


def test_recipe_is_seeded_and_round_trips():
    a, b = sample_recipe(7, condition="fog"), sample_recipe(7, condition="fog")
    assert a == b and a != sample_recipe(8, condition="fog")
    assert SceneRecipe.from_json(a.to_json()) == a


@pytest.mark.parametrize("condition", CONDITIONS)
def test_condition_is_realised(condition):
    r = sample_recipe(11, condition=condition)
    assert r.condition == condition
    assert 0.0 <= r.anomaly_rate <= 1.0 and r.fps == 24.0


def test_shake_amplitude_and_frequency_vary_per_video():
    recipes = [sample_recipe(s) for s in range(40)]
    amps = {round(r.camera.shake_rotation_deg, 6) for r in recipes}
    freqs = {round(r.camera.shake_frequency_hz, 6) for r in recipes}
    assert len(amps) == 40 and len(freqs) == 40


def test_datasets_have_disjoint_seeds_and_their_conditions():
    prof = datasets.PROFILES["paper"]
    assert len(datasets.dataset_keys("vsnc35", prof)) == 35 and len(datasets.dataset_keys("vsac65", prof)) == 65
    seeds = {d: {datasets.recipe_for(k, prof).seed for k in datasets.dataset_keys(d, prof)}
             for d in datasets.DATASET_CONDITIONS}
    assert not seeds["adverse_test"] & (seeds["vsnc35"] | seeds["vsac65"])
    train = [datasets.recipe_for(k, prof) for k in datasets.dataset_keys("vsnc35", prof)]
    assert {r.condition for r in train} == {"normal"} and not any(r.night for r in train)
    frames = [r.n_frames for r in train]
    assert 340 <= min(frames) and max(frames) <= 460 and abs(sum(frames) / len(frames) - 400) < 30
    test = {datasets.recipe_for(k, prof).condition for k in datasets.dataset_keys("adverse_test", prof)}
    assert test == {"fog", "rain", "snow", "night"}


@pytest.mark.parametrize("every", [1, 3, 4])
def test_every_nth_per_condition_keeps_the_mix_of_conditions(every):
    prof = datasets.PROFILES["paper"]
    keys = datasets.every_nth_per_condition("adverse_test", every, prof)
    counts = Counter(datasets.recipe_for(k, prof).condition for k in keys)
    assert set(counts) == {"fog", "rain", "snow", "night"} and len(set(counts.values())) == 1
    assert len(keys) == len({k for k in keys}) and set(keys) <= set(datasets.dataset_keys("adverse_test", prof))
    assert len(keys) == -(-10 // every) * 4  # 10 videos per condition, every one of them for every=1
    with pytest.raises(ValueError, match="positive"):
        datasets.every_nth_per_condition("adverse_test", 0, prof)


def test_bad_keys_and_profiles(monkeypatch):
    with pytest.raises(ValueError):
        datasets.parse_key("nope-1")
    monkeypatch.setenv("SYNTHSTAB_PROFILE", "huge")
    with pytest.raises(ValueError):
        datasets.active_profile()


def test_silver_names_conditions_and_weathers_with_the_one_vocabulary():
    """Recipes, datasets, the weather table and the skies use core/conditions.py's names."""
    from pipeline.core import conditions
    from pipeline.silver import recipe, weather
    from pipeline.silver.city.sky import SKIES

    assert recipe.CONDITIONS is conditions.CONDITIONS
    assert set(recipe.WEATHER_CONDITIONS) | {recipe.NIGHT} == set(conditions.ADVERSE_CONDITIONS)
    weathers = {*recipe.NORMAL_WEATHERS, *recipe.WEATHER_CONDITIONS}
    assert set(weather.WEATHER_PARAMS) == set(SKIES) == weathers
    for names in datasets.DATASET_CONDITIONS.values():
        assert set(names) <= set(conditions.CONDITIONS) and all(conditions.canonical_condition(n) == n for n in names)
    for seed in range(30):
        r = sample_recipe(seed)
        assert r.weather in weathers and r.condition in conditions.CONDITIONS
