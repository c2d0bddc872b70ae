"""The rolling-shutter measures on Silver: a readout shows as wobble in the input, the default removes most of it."""

import numpy as np
import pytest

from pipeline.evaluation import silver_rolling_shutter as srs
from pipeline.evaluation.yardstick import rolling_shutter as bed
from pipeline.silver.generate import load_depth
from pipeline.silver.recipe import sample_recipe
from pipeline.silver.rolling_shutter import render_rolling_video, shutter_timeline
from pipeline.silver.scene import build_world

pytestmark = pytest.mark.slow  # renders

W, H = 192, 108


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    recipe = srs.vibrating(sample_recipe(srs.SEED_BASE, condition="normal", n_frames=40, width=W, height=H,
                                         complexity=0.3), degrees=0.5)
    route = build_world(recipe).route
    out = {}
    for readout in (0.0, 0.03):
        folder = tmp_path_factory.mktemp(f"rs{readout}")
        render_rolling_video(recipe, folder, readout)
        out[readout] = (folder, load_depth(folder), shutter_timeline(recipe, route, readout))
    return out


def test_a_rolling_shutter_shows_as_wobble_and_a_global_one_does_not(clips):
    identity = lambda i, q: q  # noqa: E731  the input itself
    still = srs.silver_measures(clips[0.0][1], clips[0.0][2], identity, W, H)
    rolling = srs.silver_measures(clips[0.03][1], clips[0.03][2], identity, W, H)
    assert still["wobble_px"] < 0.1                     # parallax alone
    assert rolling["wobble_px"] > 3 * still["wobble_px"] and rolling["wobble_px"] > 0.2


def test_the_default_rectifies_the_rows(clips, tmp_path):
    from pipeline.core.layout import SyntheticVideo
    from pipeline.stabilizer.driver import stabilize_video

    folder, depth, timeline = clips[0.03]
    result = stabilize_video(SyntheticVideo(folder).frames, tmp_path / "out.mp4")
    off = stabilize_video(SyntheticVideo(folder).frames, tmp_path / "off.mp4", rolling_shutter="off")
    ours = srs.silver_measures(depth, timeline, bed.run_backward(result), W, H)
    similarity = srs.silver_measures(depth, timeline, bed.similarity_backward(off.plan.matrices), W, H)
    assert result.rolling_rows and abs(result.readout_ms - 30.0) < 8.0
    assert ours["wobble_px"] < 0.5 * similarity["wobble_px"]
    assert np.isfinite(ours["shake_px"])


def test_a_condition_gets_its_own_clip_whichever_others_are_asked_for(monkeypatch):
    import types

    import pipeline.silver.rolling_shutter as silver_rs
    import pipeline.silver.scene as scene

    rendered = {}  # condition -> the clip rendered for it, per call
    monkeypatch.setattr(scene, "build_world", lambda recipe: types.SimpleNamespace(route=None))
    monkeypatch.setattr(silver_rs, "shutter_timeline", lambda recipe, route, readout: None)
    monkeypatch.setattr(silver_rs, "render_rolling_video",
                        lambda recipe, folder, readout: rendered.setdefault(recipe.condition, []).append(recipe.name))
    monkeypatch.setattr(srs, "measure_video", lambda folder, recipe, timeline: {})
    for conditions in (["snow"], ["normal", "fog", "rain", "snow"]):
        srs.run_silver_rolling_shutter(conditions=conditions, readouts_ms=[0.0], n_frames=8, width=W, height=H)
    assert len(rendered["snow"]) == 2 and rendered["snow"][0] == rendered["snow"][1]
    assert len({names[0] for names in rendered.values()}) == 4  # and each condition a clip of its own
