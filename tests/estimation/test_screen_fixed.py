"""Structure fixed to the screen (drops on the lens) is found and tracked past."""

import cv2
import numpy as np
import pytest

from pipeline.core import degrade, motion
from pipeline.estimation import make_estimator
from pipeline.estimation.protocol import estimate_motion
from pipeline.estimation.refine import corner_distance_px
from pipeline.estimation.screen_fixed import MAX_AREA, OFF_SCREEN_MARGIN_PX, ScreenFixedMap, track_past
from pipeline.evaluation.sample import make_shaky_frames

W, H = 480, 270


def _gray(frames):
    return (frames.astype(np.float32) @ np.array([0.114, 0.587, 0.299], np.float32)).astype(np.uint8)


@pytest.fixture(scope="module")
def shaky():
    clip = make_shaky_frames(width=W, height=H, n_frames=40, seed=4)
    clip.frames = np.stack(clip.frames)
    return clip


@pytest.fixture(scope="module")
def drops_layer():
    """Where the drops of :func:`degrade.fog_drops` lie (drawn from its generator after the fog)."""
    rng = np.random.default_rng(7)
    degrade.dense_fog(np.zeros((40, H, W, 3), np.uint8), rng)  # the fog draws first
    alpha, *_ = degrade._drop_layer(rng, H, W)
    return alpha[..., 0] > 0.5


def _near(region, px):
    return cv2.dilate(region.astype(np.uint8), np.ones((2 * px + 1, 2 * px + 1), np.uint8)) > 0


def test_drops_in_front_of_a_foggy_moving_scene_are_found(shaky, drops_layer):
    frames = degrade.fog_drops(shaky.frames, np.random.default_rng(7))
    fixed = ScreenFixedMap()
    for g in _gray(frames):
        fixed.update(g)
    assert fixed.mask is not None and 0.02 <= fixed.area <= MAX_AREA
    on = fixed.mask > 0
    # the mask lies on the drops (their rims and highlights), hardly anywhere else
    assert on[drops_layer].mean() > 0.2
    assert on[~_near(drops_layer, 8)].mean() < 0.01  # the mask is dilated; the rims spill a little


def test_a_moving_scene_alone_and_a_still_camera_have_no_mask(shaky):
    moving, still = ScreenFixedMap(), ScreenFixedMap()
    first = _gray(shaky.frames[:1])[0]
    for g in _gray(shaky.frames):
        moving.update(g)
        still.update(first)  # a camera on a tripod: its whole scene is "fixed"
    assert moving.mask is None and still.mask is None


def test_track_past_recovers_the_scene_behind_the_drops(shaky):
    frames = degrade.fog_drops(shaky.frames, np.random.default_rng(7))
    fixed = ScreenFixedMap()
    grays = _gray(frames)
    for g in grays[:20]:
        fixed.update(g)
    errors = []
    for i in range(20, 30):
        past = track_past(grays[i - 1], grays[i], fixed.mask)
        assert past.ok
        errors.append(corner_distance_px(past.params, shaky.pair_params[i - 1], W, H))
    assert np.median(errors) < 0.5, errors


def test_the_default_sees_past_drops_in_dense_fog(shaky):
    """Without the screen-fixed path the default's motions here are ~0 (slope 0.01-0.14 on
    the yardstick); with it they follow the camera."""
    frames = degrade.fog_drops(shaky.frames, np.random.default_rng(7))
    track = estimate_motion(iter(frames), make_estimator("learned"))
    truth = shaky.pair_params
    errors = np.array([corner_distance_px(p, t, W, H) for p, t in zip(track.params, truth)])
    moves = np.array([corner_distance_px(t, motion.IDENTITY, W, H) for t in truth])
    after = slice(12, None)  # the map needs a few frames
    assert np.median(errors[after]) < 0.2 * np.median(moves[after]), (errors, moves)


def test_scene_corners_keep_off_the_fixed_structure_and_its_margin(shaky):
    frames = degrade.fog_drops(shaky.frames, np.random.default_rng(7))
    fixed = ScreenFixedMap()
    grays = _gray(frames)
    assert fixed.scene_corners(grays[0]) is None  # no map yet
    for g in grays[:20]:
        fixed.update(g)
    corners = fixed.scene_corners(grays[19]).reshape(-1, 2)
    assert len(corners) >= 50
    near = _near(fixed.mask > 0, OFF_SCREEN_MARGIN_PX - 2)  # the corners sit on the half image: 1 px slack
    x, y = np.rint(corners).astype(int).T
    assert not near[y, x].any()


def test_the_pairs_before_the_map_are_revised_past_the_drops(shaky):
    """The map needs its warm-up (8 frames); the pairs estimated before it are estimated
    again once it holds, so the clip's first motions follow the camera too."""
    frames = degrade.fog_drops(shaky.frames, np.random.default_rng(7))
    estimator = make_estimator("learned")
    track = estimate_motion(iter(frames), estimator)
    truth = shaky.pair_params
    errors = np.array([corner_distance_px(p, t, W, H) for p, t in zip(track.params, truth)])
    moves = np.array([corner_distance_px(t, motion.IDENTITY, W, H) for t in truth])
    first = slice(0, 8)
    assert np.median(errors[first]) < 0.2 * np.median(moves[first]), (errors[first], moves[first])
    assert estimator.take_revisions() == []  # handed out as they were made
