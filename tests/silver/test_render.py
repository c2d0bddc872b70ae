"""Silver camera, renderer and weather on a tiny textured world (ground + boxes + a car).

The world is built here (not by ``pipeline.silver.scene``) so these tests stand alone.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from pipeline.silver.camera import camera_trajectory, look_at, relative_rotation_deg
from pipeline.silver.recipe import CameraRecipe, SceneRecipe
from pipeline.silver.weather import WeatherEffect, fog, fog_beta, make_weather
from pipeline.silver.world import DynamicObject, Light, Material, MeshPart, World, intrinsics, pixel_rays, project

# --------------------------------------------------------------------------- tiny world

def _texture(seed: int, base, size: int = 64, cells: int = 8) -> np.ndarray:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:size, :size]
    check = ((yy // (size // cells)) + (xx // (size // cells))) % 2
    img = np.asarray(base, float) * (0.7 + 0.3 * check)[..., None] * rng.uniform(0.8, 1.2, (size, size, 1))
    return np.clip(img, 0, 255).astype(np.uint8)


def _box(extents, center, tile_m: float = 1.0) -> trimesh.Trimesh:
    """A box with outward faces and planar UVs in metres / tile_m."""
    ex, c = np.asarray(extents, float) / 2, np.asarray(center, float)
    verts, uvs, faces = [], [], []
    for axis in range(3):
        for sign in (-1, 1):
            a, b = [i for i in range(3) if i != axis]
            if (sign < 0) != (axis == 1):
                a, b = b, a
            k = len(verts)
            for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[a], p[b] = sign * ex[axis], sa * ex[a], sb * ex[b]
                verts.append(c + p)
                uvs.append([(p[a] + ex[a]) / tile_m, (p[b] + ex[b]) / tile_m])
            faces += [[k, k + 1, k + 2], [k, k + 2, k + 3]]
    m = trimesh.Trimesh(np.array(verts), np.array(faces), process=False)
    m.visual = trimesh.visual.TextureVisuals(uv=np.array(uvs))
    return m


def _ground(size: float = 200.0, tile_m: float = 2.0) -> trimesh.Trimesh:
    s = size / 2
    v = np.array([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]], float)
    m = trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)
    m.visual = trimesh.visual.TextureVisuals(uv=v[:, :2] / tile_m)
    return m


def _car_pose(t: float) -> np.ndarray:
    return trimesh.transformations.translation_matrix([14.0 - 3.0 * t, -2.5, 0.0])


def tiny_world(night: bool = False) -> World:
    ground = Material("ground", texture=_texture(1, (120, 120, 110), cells=4), roughness=0.9)
    warm = Material("building", texture=_texture(2, (190, 140, 100)), roughness=0.7)
    cool = Material("building2", texture=_texture(3, (110, 140, 190)), roughness=0.6)
    parts = [MeshPart(_ground(), ground),
             MeshPart(trimesh.util.concatenate([_box((6, 8, 12), (12, 8, 6)), _box((5, 6, 20), (25, 9, 10)),
                                                _box((8, 6, 9), (10, -9, 4.5))]), warm),
             MeshPart(trimesh.util.concatenate([_box((6, 6, 16), (24, -10, 8)), _box((1, 1, 1), (6, 1.5, 0.5))]),
                      cool)]
    car = _box((4.0, 1.8, 1.4), (0, 0, 0.7))
    car.visual = trimesh.visual.ColorVisuals()
    red = Material("car", base_color=(0.85, 0.08, 0.05, 1.0), metallic=0.3, roughness=0.4)
    dyn = [DynamicObject("car", "car", [MeshPart(car, red)], pose=_car_pose)]
    if night:
        lights = [Light("point", trimesh.transformations.translation_matrix([x, y, 6.0]), color=(1.0, 0.85, 0.6),
                        intensity=15.0) for x in (5.0, 15.0, 25.0) for y in (-3.5, 3.5)]
        beam = look_at((-2.1, 0.0, 0.7), (-12.0, 0.0, 0.0))        # the car's headlights (it drives to -x)
        lights.append(Light("spot", beam, intensity=60.0, pose_fn=lambda t: _car_pose(t) @ beam,
                            inner_cone_deg=12.0, outer_cone_deg=25.0))
        ambient, bg = (0.02, 0.02, 0.03), (0.02, 0.02, 0.05)
    else:
        lights = [Light("directional", look_at((0, 0, 0), (-0.5, 0.3, -1.0)), intensity=4.0)]
        ambient, bg = (0.35, 0.35, 0.38), (0.6, 0.7, 0.85)
    return World(parts, dyn, lights, np.array([[0.0, 0.0], [40.0, 0.0]]), ambient=ambient, background=bg)


def _world_mesh(world: World, t: float) -> trimesh.Trimesh:
    """Static + dynamic geometry at time t (for ray casting)."""
    meshes = [world.static_mesh()]
    for obj in world.dynamic:
        for part in obj.parts:
            meshes.append(part.mesh.copy().apply_transform(obj.pose(t)))
    return trimesh.util.concatenate(meshes)


W, H = 128, 96
K = intrinsics(W, H, 50.0)
POSE = look_at((0.0, 0.0, 1.6), (20.0, 1.0, 1.0))


@pytest.fixture(scope="module")
def renderer():
    from pipeline.silver.render import Renderer
    world = tiny_world()
    with Renderer(world, K, W, H) as r:
        yield world, r


# --------------------------------------------------------------------------- camera

def _recipe(**cam) -> SceneRecipe:
    return SceneRecipe("t", seed=7, n_frames=120, camera=CameraRecipe(**cam))


def test_camera_track_shape_and_determinism():
    route = np.array([[0.0, 0.0], [30.0, 0.0]])
    a, b = camera_trajectory(_recipe(), route), camera_trajectory(_recipe(), route)
    assert a.poses.shape == (120, 4, 4) and a.smooth_poses.shape == (120, 4, 4)
    np.testing.assert_allclose(a.times, np.arange(120) / 24.0)
    np.testing.assert_allclose(a.K, intrinsics(456, 256, 50.0))
    np.testing.assert_array_equal(a.poses, b.poses)
    c = camera_trajectory(dataclasses.replace(_recipe(), seed=8), route)
    assert not np.allclose(a.poses, c.poses)
    for p in a.poses[::10]:  # proper rigid transforms
        np.testing.assert_allclose(p[:3, :3] @ p[:3, :3].T, np.eye(3), atol=1e-9)
        assert np.linalg.det(p[:3, :3]) == pytest.approx(1.0)


def test_heading_follows_route_and_eye_height():
    route = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 40.0]])  # turn left after 6 m
    rec = dataclasses.replace(_recipe(pan_amplitude_deg=0.0, look_ahead_m=5.0, walk_speed_mps=1.5), n_frames=240)
    track = camera_trajectory(rec, route)
    fwd = -track.smooth_poses[:, :3, 2]
    heading = np.rad2deg(np.arctan2(fwd[:, 1], fwd[:, 0]))
    assert abs(heading[0]) < 45.0            # starts looking along +x (turning early, look-ahead)
    assert abs(heading[-1] - 90.0) < 3.0     # ends looking along +y
    assert np.all(np.diff(heading) > -0.5)   # turns one way, smoothly
    assert np.max(np.abs(np.diff(heading))) < 3.0
    eye = track.smooth_poses[:, :3, 3]
    np.testing.assert_allclose(eye[:, 2], rec.camera.eye_height_m, atol=0.02)
    assert abs(eye[-1, 0] - 6.0) < 0.05 and eye[-1, 1] > 5.0   # walking up the second leg
    speed = np.linalg.norm(np.diff(eye[:, :2], axis=0), axis=1) * 24.0
    assert np.median(speed) == pytest.approx(1.5, rel=0.05)


def test_shake_amplitude_scales_with_recipe():
    route = np.array([[0.0, 0.0], [30.0, 0.0]])
    stds, trans = [], []
    for amp in (0.5, 1.0, 2.0):
        tr = camera_trajectory(_recipe(shake_rotation_deg=amp, shake_translation_m=0.01 * amp), route)
        stds.append(np.std(relative_rotation_deg(tr.poses, tr.smooth_poses)))
        trans.append(np.sqrt(np.mean(np.sum((tr.poses[:, :3, 3] - tr.smooth_poses[:, :3, 3]) ** 2, axis=1))))
        rms = np.sqrt(np.mean(tr.shake_rotation_deg ** 2))
        assert 0.4 * amp / np.sqrt(2) < rms < 1.6 * amp / np.sqrt(2)   # the profile's scale
    assert stds[1] / stds[0] == pytest.approx(2.0, rel=0.02)
    assert stds[2] / stds[1] == pytest.approx(2.0, rel=0.02)
    assert trans[2] / trans[0] == pytest.approx(4.0, rel=1e-6)
    calm = camera_trajectory(_recipe(shake_rotation_deg=0.0, shake_translation_m=0.0), route)
    np.testing.assert_allclose(calm.poses, calm.smooth_poses, atol=1e-12)


def test_shake_frequency_follows_recipe():
    route = np.array([[0.0, 0.0], [30.0, 0.0]])
    peaks = []
    for f in (1.5, 4.0):
        tr = camera_trajectory(dataclasses.replace(_recipe(shake_frequency_hz=f), n_frames=480), route)
        spec = np.abs(np.fft.rfft(tr.shake_rotation_deg - tr.shake_rotation_deg.mean(0), axis=0)) ** 2
        freqs = np.fft.rfftfreq(480, 1 / 24.0)
        peaks.append(np.sum(freqs[:, None] * spec, axis=0) / spec.sum(axis=0))  # spectral centroid
    assert np.all(peaks[1] > 1.8 * peaks[0])


# --------------------------------------------------------------------------- render

@pytest.mark.slow
def test_render_gives_textured_bgr_frames(renderer):
    world, r = renderer
    bgr, depth = r.render(POSE, 0.0)
    assert bgr.shape == (H, W, 3) and bgr.dtype == np.uint8
    assert depth.shape == (H, W) and depth.dtype == np.float32
    assert bgr.std() > 15 and len(np.unique(bgr.reshape(-1, 3), axis=0)) > 200
    assert (depth == 0).any() and (depth > 0).mean() > 0.5          # sky and geometry
    # the red car is red in the BGR frame (channel 2)
    uv, z = project(_car_pose(0.0)[:3, 3] + [0, 0, 0.7], POSE, K)
    u, v = np.rint(uv[0]).astype(int)
    assert 0 < u < W and 0 < v < H and z[0] > 0
    b, g, rr = bgr[v, u].astype(int)
    assert rr > b + 40 and rr > g + 40
    # sky is the world's background colour (RGB -> BGR)
    sky = bgr[depth == 0].mean(axis=0)
    np.testing.assert_allclose(sky, np.array(world.background)[::-1] * 255, atol=3)


@pytest.mark.slow
def test_depth_matches_ray_casts_at_pixel_centres(renderer):
    world, r = renderer
    for t in (0.0, 1.5):                          # the car moves between the two
        _, depth = r.render(POSE, t)
        vv, uu = np.mgrid[:H, :W]
        px = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
        o, d = pixel_rays(px, POSE, K)
        loc, ray, _ = _world_mesh(world, t).ray.intersects_location(o, d, multiple_hits=False)
        truth = np.zeros(len(px))
        truth[ray] = (loc - o[ray]) @ (-POSE[:3, 2])          # along the optical axis
        truth = truth.reshape(H, W)
        assert np.array_equal(truth > 0, depth > 0)            # same sky / geometry, edges included
        hit = truth > 0
        rel = np.abs(depth[hit] - truth[hit]) / truth[hit]
        # measured: median ~1e-5, max ~1e-4 (24-bit depth buffer); multisampled depth is 100x worse
        assert np.median(rel) < 1e-4 and rel.max() < 1e-3, (np.median(rel), rel.max())
        np.testing.assert_array_equal(r.render_depth(POSE, t), depth)


@pytest.mark.slow
def test_single_sample_render_is_the_blurred_pass_and_deterministic(renderer):
    """The default: one single-sample pass (its depth is the exact depth), then the optics blur."""
    import cv2

    from pipeline.silver.render import OPTICS_SIGMA_PX, Renderer, RenderOptions
    world, r = renderer
    assert not r.msaa and r.optics_sigma_px == OPTICS_SIGMA_PX > 0
    bgr, depth = r.render(POSE, 0.5)
    again, depth_again = r.render(POSE, 0.5)
    np.testing.assert_array_equal(bgr, again)
    np.testing.assert_array_equal(depth, depth_again)
    np.testing.assert_array_equal(r.render_depth(POSE, 0.5), depth)
    with Renderer(world, K, W, H, options=RenderOptions(optics_sigma_px=0.0)) as sharp:
        raw, depth_raw = sharp.render(POSE, 0.5)
    np.testing.assert_array_equal(depth_raw, depth)
    np.testing.assert_array_equal(cv2.GaussianBlur(raw, (0, 0), OPTICS_SIGMA_PX, borderType=cv2.BORDER_REPLICATE),
                                  bgr)
    assert np.abs(raw.astype(float) - bgr).mean() > 0.1   # the blur does something


@pytest.mark.slow
def test_msaa_render_is_close_to_the_single_sample_one(renderer):
    """pyrender's 4x MSAA (``msaa=True``, no blur) against the default: the same exact depth
    and, on average, about the same image (they differ at edges; under a grey level)."""
    from pipeline.silver.render import Renderer, RenderOptions
    world, r = renderer
    bgr, depth = r.render(POSE, 0.5)
    with Renderer(world, K, W, H, options=RenderOptions(msaa=True)) as ms:
        assert ms.msaa and ms.optics_sigma_px == 0.0
        bgr_ms, depth_ms = ms.render(POSE, 0.5)
    # the same pixel-centre depth, up to the depth buffer's last bit (~5e-6 relative here)
    assert np.array_equal(depth_ms > 0, depth > 0)
    np.testing.assert_allclose(depth_ms, depth, rtol=1e-4)
    diff = np.abs(bgr_ms.astype(float) - bgr).mean(axis=2)
    assert diff.mean() < 2.0 and np.median(diff) < 1.0, (diff.mean(), np.median(diff))


@pytest.mark.slow
def test_dynamic_objects_move(renderer):
    _, r = renderer
    d0, d1 = r.render_depth(POSE, 0.0), r.render_depth(POSE, 2.0)
    assert (np.abs(d0 - d1) > 0.5).sum() > 20


# --------------------------------------------------------------------------- weather

def _fx(weather: str, night: bool = False, seed: int = 11, strength: float = 0.6, **kw) -> WeatherEffect:
    rec = SceneRecipe("w", seed, weather=weather, weather_strength=strength, night=night, width=W, height=H)
    return WeatherEffect(rec, K, W, H, **kw)


def _checker(h=H, w=W, cell=4) -> np.ndarray:
    yy, xx = np.mgrid[:h, :w]
    c = (((yy // cell) + (xx // cell)) % 2 * 120 + 60).astype(np.uint8)
    return np.dstack([c, c, c])


def test_fog_reduces_contrast_more_far_away():
    img = _checker()
    depth = np.full((H, W), 5.0, np.float32)
    depth[:, W // 2:] = 60.0
    out = _fx("fog", noise=False, motion_blur=False).apply(img, depth, POSE, 0.0).astype(float)
    near, far = out[:, : W // 2].std() / img[:, : W // 2].std(), out[:, W // 2:].std() / img[:, W // 2:].std()
    assert far < 0.6 * near and near > 0.5
    # Koschmieder: the far half approaches the airlight
    f = fog(np.zeros((1, 2, 3), np.float32), np.array([[10.0, 0.0]], np.float32), 0.1, (0.8, 0.8, 0.8))
    np.testing.assert_allclose(f[0, 0], 0.8 * (1 - np.exp(-1.0)), rtol=1e-5)
    np.testing.assert_allclose(f[0, 1], 0.8, rtol=1e-6)                 # sky = airlight
    assert fog_beta(1.0) > fog_beta(0.5) > fog_beta(0.0)


@pytest.mark.parametrize("weather", ["rain", "snow"])
def test_particles_change_pixels_depth_aware(weather):
    img = np.full((H, W, 3), 90, np.uint8)
    depth = np.zeros((H, W), np.float32)
    depth[:, : W // 2] = 1.0                     # a wall 1 m away on the left, sky on the right
    fx = _fx(weather, noise=False, motion_blur=False, lens_drops=False)
    alpha = fx.particle_alpha(depth, POSE, 1.0)
    left, right = alpha[:, : W // 2].mean(), alpha[:, W // 2:].mean()
    assert right > 0.01 and left < 0.25 * right
    out = fx.apply(img, depth, POSE, 1.0).astype(float)
    plain = _fx(weather, noise=False, motion_blur=False, lens_drops=False, strength=0.6)
    plain.particles = None
    base = plain.apply(img, depth, POSE, 1.0).astype(float)
    diff = np.abs(out - base).mean(axis=2)
    assert diff[alpha > 0.2].mean() > 8 * max(diff[alpha < 0.005].mean(), 0.1)   # drawn where they are
    assert (out[alpha > 0.2] > base[alpha > 0.2]).mean() > 0.9                    # brighter than the scene


def _hp(a):
    import cv2
    return a - cv2.GaussianBlur(a, (0, 0), 4)


def _ncc(a, b):
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


def _best_shift(a, b, dys):
    return max((_ncc(np.roll(np.roll(a, dy, 0), dx, 1), b), dx, dy) for dx in range(-12, 13) for dy in dys)


@pytest.mark.parametrize("weather", ["rain", "snow"])
def test_particles_persist_and_move_coherently(weather):
    # a full-frame shutter: rain streaks then span their whole per-frame fall (at 0.5 the
    # gaps between a drop's consecutive streaks make the image-level check a weak one)
    fx = _fx(weather, shutter=1.0)
    dt = 1 / 24.0
    # particle level: positions advance by their velocity, independent of the camera
    p0, v0 = fx.particles.state(1.0, POSE[:3, 3])
    p1, _ = fx.particles.state(1.0 + dt, POSE[:3, 3])
    moved = np.linalg.norm(p1 - p0, axis=1) < 3.0        # not wrapped around the box
    assert moved.mean() > 0.95
    np.testing.assert_allclose(p1[moved], (p0 + v0 * dt)[moved], atol=0.02)
    shaken = POSE @ trimesh.transformations.rotation_matrix(0.02, [1, 0, 0])
    np.testing.assert_allclose(fx.particles.state(1.0, shaken[:3, 3])[0], p0)
    # image level: consecutive frames match under a downward shift; frames 3 s apart do not
    depth = np.zeros((H, W), np.float32)
    a0, a1 = (_hp(fx.particle_alpha(depth, POSE, t)) for t in (1.0, 1.0 + dt))
    far = _hp(fx.particle_alpha(depth, POSE, 4.0))
    dys = range(-2, 16)
    best, dx, dy = _best_shift(a0, a1, dys)
    assert dy >= 1 and abs(dx) <= 3
    assert best > 2.0 * _best_shift(a0, far, dys)[0]
    assert best > 0.25


def test_night_noise_and_determinism():
    img = np.zeros((H, W, 3), np.uint8)
    img[:, : W // 2] = 12
    img[:, W // 2:] = 200
    depth = np.full((H, W), 10.0, np.float32)
    a = _fx("sunny", night=True, motion_blur=False).apply(img, depth, POSE, 0.5)
    b = _fx("sunny", night=True, motion_blur=False).apply(img, depth, POSE, 0.5)
    np.testing.assert_array_equal(a, b)
    dark, bright = a[8:-8, 8: W // 2 - 8].astype(float), a[8:-8, W // 2 + 8: -8].astype(float)
    assert dark.std() > 1.0
    assert dark.std() / dark.mean() > 2.0 * bright.std() / bright.mean()   # relatively noisier in the dark
    c = _fx("sunny", night=True, motion_blur=False).apply(img, depth, POSE, 0.5 + 1 / 24)
    assert not np.array_equal(a, c)                                         # fresh noise each frame


@pytest.mark.slow
@pytest.mark.parametrize("cond", ["sunny", "fog", "rain", "snow", "night"])
def test_weather_on_rendered_frames_is_deterministic(renderer, cond):
    _, r = renderer
    night = cond == "night"
    rec = SceneRecipe("w", 5, weather="sunny" if night else cond, weather_strength=0.8, night=night, width=W,
                      height=H)
    outs = []
    for _ in range(2):
        fx = make_weather(rec, K)
        frames = []
        for i, t in enumerate((0.0, 1 / 24.0)):
            pose = POSE @ trimesh.transformations.rotation_matrix(0.004 * i, [0, 1, 0])
            bgr, depth = r.render(pose, t)
            frames.append(fx.apply(bgr, depth, pose, t))
        outs.append(frames)
    for f0, f1 in zip(*outs):
        assert f0.shape == (H, W, 3) and f0.dtype == np.uint8
        np.testing.assert_array_equal(f0, f1)
    other = make_weather(dataclasses.replace(rec, seed=6), K)
    bgr, depth = r.render(POSE, 0.0)
    assert not np.array_equal(other.apply(bgr, depth, POSE, 0.0), outs[0][0])


@pytest.mark.slow
def test_night_world_renders_lamps_and_moving_headlights():
    from pipeline.silver.render import Renderer
    with Renderer(tiny_world(night=True), K, W, H) as r:
        pose = look_at((0.0, -6.0, 2.0), (8.0, -2.5, 0.0))
        frames = [r.render(pose, t)[0].astype(float) for t in (0.0, 1.0)]
    day_sky = np.array(tiny_world().background)[::-1] * 255
    assert 3 < frames[0].mean() < 0.6 * day_sky.mean()
    assert frames[0].max() > 100                                  # lit patches
    assert np.abs(frames[1] - frames[0]).mean() > 0.5             # the car and its beam moved


def test_motion_blur_follows_camera_motion():
    xx = np.arange(W)[None, :] // 3 % 2
    yy = np.arange(H)[:, None] // 3 % 2
    depth = np.full((H, W), 10.0, np.float32)
    turned = POSE @ trimesh.transformations.rotation_matrix(np.deg2rad(2.0), [0, 1, 0])  # a pan
    energy = {}
    for name, stripes in (("across", np.broadcast_to(xx, (H, W))), ("along", np.broadcast_to(yy, (H, W)))):
        img = np.repeat((stripes * 120 + 60).astype(np.uint8)[..., None], 3, axis=2)
        for blur in (False, True):
            fx = _fx("sunny", noise=False, motion_blur=blur)
            fx.apply(img, depth, POSE, 0.0)
            out = fx.apply(img, depth, turned, 1 / 24).astype(float)
            energy[name, blur] = (np.diff(out, axis=1) ** 2).mean() + (np.diff(out, axis=0) ** 2).mean()
    assert energy["across", True] < 0.8 * energy["across", False]   # blurred along the motion
    assert energy["along", True] > 0.95 * energy["along", False]    # not across it


# --------------------------------------------------------------------------- speed paths = pyrender's result

def _max_and_fraction(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    d = np.abs(a.astype(np.int16) - b.astype(np.int16))
    return float(d.max()), float((d > 1).mean())


@pytest.mark.parametrize("night", [False, True])
def test_fast_paths_render_what_pyrender_renders(night):
    """Gathered PCF, lights bound once per program and unlit lamps left out give pyrender's
    own images (llvmpipe itself differs run to run in a few pixels) and identical depth."""
    from pipeline.silver.render import Renderer, RenderOptions
    world = tiny_world(night=night)
    pose = look_at((0.0, -1.0, 1.6), (20.0, 2.0, 0.5))
    slow = RenderOptions(gather_shadows=False, bind_lights_once=False, cull_unlit_lamps=False)
    with Renderer(world, K, W, H, shadows=not night) as fast, Renderer(world, K, W, H, shadows=not night,
                                                                         options=slow) as ref:
        assert fast.gather_shadows  # GL >= 4 (llvmpipe and GPUs)
        for t in (0.0, 1.0):
            bgr, depth = fast.render(pose, t)
            bgr_ref, depth_ref = ref.render(pose, t)
            np.testing.assert_array_equal(depth, depth_ref)
            worst, frac = _max_and_fraction(bgr, bgr_ref)
            assert frac < 2e-3 and np.abs(bgr.astype(float) - bgr_ref).mean() < 0.05, (worst, frac)
        if not night:  # the scene really has sun shadows for the PCF to filter
            with Renderer(world, K, W, H, shadows=False) as flat:
                assert np.abs(flat.render(pose, 1.0)[0].astype(float) - bgr).mean() > 1.0


@pytest.mark.slow
def test_cached_static_shadows_are_a_full_shadow_pass():
    """The static casters' shadow depth kept while the shadow map stays put, plus the moving
    car drawn over it each frame, gives the images of a full shadow pass over every caster."""
    from pipeline.silver.render import SHADOW_SNAP_M, Renderer, RenderOptions
    world = tiny_world()
    reference = RenderOptions(cache_static_shadows=False)
    with Renderer(world, K, W, H) as fast, Renderer(world, K, W, H, options=reference) as ref:
        assert fast.cache_static_shadows and fast.shadow_snap_m == SHADOW_SNAP_M
        ref.shadow_snap_m = SHADOW_SNAP_M  # the same shadow-map placement
        keys = set()
        for i, t in enumerate(np.linspace(0.0, 2.0, 9)):
            pose = POSE.copy()
            pose[0, 3] += 1.5 * i      # walks 12 m: the shadow map moves a few times
            bgr, depth = fast.render(pose, float(t))
            keys.add(fast._sun_key)
            bgr_ref, depth_ref = ref.render(pose, float(t))
            np.testing.assert_array_equal(depth, depth_ref)
            np.testing.assert_array_equal(bgr, bgr_ref)
            # only the texels the car covered last frame are restored: the maps are the same
            np.testing.assert_array_equal(fast.sun_shadow_map(), ref.sun_shadow_map())
            stale = fast._moving_footprint[id(fast._directional[0][1])]
            assert i == 0 or stale is not None and 0 < sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in stale) < 0.05 * 2048 ** 2
        assert 1 < len(keys) < 9
        with Renderer(world, K, W, H, shadows=False) as flat:   # the car's shadow is there
            assert np.abs(flat.render(pose, float(t))[0].astype(float) - bgr).mean() > 1.0


def test_night_pool_leaves_unlit_lamps_out():
    from pipeline.silver.render import Renderer, RenderOptions
    world = tiny_world(night=True)
    with Renderer(world, K, W, H, shadows=False, options=RenderOptions(light_fade_m=(4.0, 6.0))) as r:
        r.render(look_at((-40.0, 0.0, 1.6), (-60.0, 0.0, 1.0)), 0.0)   # far from every lamp
        assert len(r.scene.point_light_nodes) == 0
        r.render(POSE, 0.0)
        assert 0 < len(r.scene.point_light_nodes) <= len(r._pools["point"])


@pytest.mark.slow
def test_rewritten_dynamic_buffers_render_what_rebuilt_meshes_render():
    """The posed car written into its mesh's vertex buffer each frame gives the images of
    meshes rebuilt (and re-uploaded) each frame."""
    from pipeline.silver.render import Renderer, RenderOptions
    world = tiny_world()
    reference = RenderOptions(rewrite_dynamic=False)
    with Renderer(world, K, W, H) as fast, Renderer(world, K, W, H, options=reference) as ref:
        for t in (0.0, 0.7, 1.5, 0.7):
            bgr, depth = fast.render(POSE, t)
            bgr_ref, depth_ref = ref.render(POSE, t)
            np.testing.assert_array_equal(depth, depth_ref)
            np.testing.assert_array_equal(bgr, bgr_ref)
            np.testing.assert_array_equal(fast.render_depth(POSE, t + 0.1), ref.render_depth(POSE, t + 0.1))
        assert fast._merged_layout is not None and ref._merged_layout is None
        assert len(fast._merged_nodes) == 1


def test_merged_dynamic_meshes_share_their_textures(renderer):
    """The per-frame merged people/cars use the cached material: no texture upload per frame."""
    _, r = renderer
    r.render(POSE, 0.0)
    textures = set(r._r._renderer._mesh_textures)
    materials = {id(p.material) for n in r._merged_nodes for p in n.mesh.primitives}
    r.render(POSE, 0.5)
    assert set(r._r._renderer._mesh_textures) == textures
    assert {id(p.material) for n in r._merged_nodes for p in n.mesh.primitives} == materials
