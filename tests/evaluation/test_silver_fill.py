"""The larger Silver sensor: its centre is the camera's own frame (the same rays), so its border
is the truth of a fill."""

import numpy as np
import pytest

from pipeline.evaluation import silver_fill
from pipeline.silver.recipe import sample_recipe

pytestmark = pytest.mark.slow  # renders

W, H, PAD = 128, 72, 12


def test_the_sensors_centre_is_the_cameras_frame():
    from pipeline.silver.camera import camera_trajectory
    from pipeline.silver.city.sky import sun_shadows
    from pipeline.silver.render import Renderer
    from pipeline.silver.scene import build_world

    recipe = sample_recipe(silver_fill.SEED_BASE, condition="normal", n_frames=3, width=W, height=H,
                           complexity=0.2)
    sensor, depth, poses, K = silver_fill.render_sensor_video(recipe, PAD, weather=False)
    assert sensor.shape == (3, H + 2 * PAD, W + 2 * PAD, 3) and depth.shape == (3, H, W)
    world = build_world(recipe)
    track = camera_trajectory(recipe, world.route)
    np.testing.assert_array_equal(poses, track.poses)
    with Renderer(world, track.K, W, H, shadows=sun_shadows(recipe)) as renderer:
        bgr, d = renderer.render(track.poses[1], float(track.times[1]))
    inner = (slice(4, -4), slice(4, -4))  # the optics blur replicates the frame's own edge
    centre = sensor[1, PAD:PAD + H, PAD:PAD + W]
    assert np.abs(centre[inner].astype(int) - bgr[inner]).mean() < 0.01   # the same rays
    np.testing.assert_allclose(depth[1][inner], d[inner], rtol=1e-3, atol=1e-3)
