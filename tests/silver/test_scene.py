"""The procedural street scene (pipeline.silver.scene, .city, .mesh) and its textures (pipeline.silver.textures)."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

from pipeline.silver.city.sky import SKIES, sun_shadows
from pipeline.silver.mesh import MeshBuilder, rot_z, translate
from pipeline.silver.recipe import NORMAL_WEATHERS, SceneRecipe
from pipeline.silver.scene import build_world, posed_dynamic_parts
from pipeline.silver.textures.atlas import GUTTER, pack_atlas
from pipeline.silver.textures.basics import noise
from pipeline.silver.textures.vehicles import plate
from pipeline.silver.weather import WEATHER_PARAMS

SMALL = dict(street_length_m=60.0, n_crossings=1, n_benches=4, n_trash_containers=3, n_trash_bags=4, n_trees=5,
             n_street_lights=6, n_poles=4, n_cars=5, n_people=8, sitting_fraction=0.25)


def small_recipe(seed: int, **kw) -> SceneRecipe:
    return SceneRecipe(name=f"t{seed}", seed=seed, **{**SMALL, **kw})


def world_digest(world) -> str:
    h = hashlib.sha256()
    for p in world.static_parts:
        h.update(np.ascontiguousarray(p.mesh.vertices, np.float64).tobytes())
        h.update(np.ascontiguousarray(p.mesh.visual.uv, np.float64).tobytes())
        if p.material.texture is not None:
            h.update(p.material.texture.tobytes())
    for d in world.dynamic:
        h.update(d.pose(1.0).tobytes())
        for p in d.parts:
            h.update(np.ascontiguousarray(p.mesh.vertices, np.float64).tobytes())
    h.update(np.asarray(world.route).tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def world():
    return build_world(small_recipe(3))


def test_deterministic_given_seed(world):
    again = build_world(small_recipe(3))
    assert world_digest(again) == world_digest(world)
    other = build_world(small_recipe(4))
    assert world_digest(other) != world_digest(world)


def test_counts_follow_recipe(world):
    r = small_recipe(3)
    info = world.info
    cars = [d for d in world.dynamic if d.kind == "car"]
    people = [d for d in world.dynamic if d.kind == "person"]
    assert len(cars) == info["cars"] == r.n_cars
    assert info["moving_cars"] == round(r.n_cars * r.moving_car_fraction)
    assert len(people) == info["people"] == r.n_people
    assert info["sitting"] == round(r.n_people * r.sitting_fraction)
    for key in ("benches", "trash_containers", "trash_bags", "trees", "street_lights", "poles"):
        assert info[key] == getattr(r, f"n_{key}"), key
    assert info["n_crossings"] == r.n_crossings
    assert info["buildings"] > 6
    assert info["triangles"] < 200_000
    assert info["materials"] == len(world.static_parts) <= 12
    route = np.asarray(world.route)
    assert route.ndim == 2 and route.shape[1] == 2 and len(route) >= 10
    assert np.all(np.linalg.norm(np.diff(route, axis=0), axis=1) < 2.0)


def test_uvs_are_complete_and_in_range(world):
    parts = list(world.static_parts) + [p for d in world.dynamic for p in d.parts]
    for p in parts:
        if p.material.texture is None:
            continue
        uv = p.mesh.visual.uv
        assert uv is not None and uv.shape == (len(p.mesh.vertices), 2), p.material.name
        assert uv.min() >= 0.0 and uv.max() <= 1.0, p.material.name
        assert p.material.texture.dtype == np.uint8 and p.material.texture.ndim == 3
        assert p.material.texture.shape[2] == 3


def test_dynamic_objects_are_animated(world):
    moving = [d for d in world.dynamic if d.kind == "car" and not np.allclose(d.pose(0.0), d.pose(1.0))]
    assert len(moving) == world.info["moving_cars"]
    for d in world.dynamic:
        if d.kind == "person":
            assert d.articulated is not None and len(d.articulated(0.5)) == len(d.parts) <= 8
    walkers = [d for d in world.dynamic if d.kind == "person" and "walk" in d.name]
    for d in walkers:  # legs swing
        a, b = d.articulated(0.0), d.articulated(0.3)
        assert not np.allclose(a[4], b[4])


def test_posed_dynamic_parts_merge_per_material(world):
    t = 0.7
    merged = posed_dynamic_parts(world, t)
    n_mats = len({id(p.material) for d in world.dynamic for p in d.parts})
    assert len(merged) == n_mats
    assert sum(len(p.mesh.vertices) for p in merged) == sum(len(p.mesh.vertices) for d in world.dynamic for p in d.parts)
    person = next(d for d in world.dynamic if d.kind == "person")
    head = person.parts[0]
    M = person.pose(t) @ person.articulated(t)[0]
    expect = np.asarray(head.mesh.vertices[:5]) @ M[:3, :3].T + M[:3, 3]
    people = next(p for p in merged if p.material is head.material)
    d = np.linalg.norm(np.asarray(people.mesh.vertices)[:, None] - expect[None], axis=2).min(axis=0)
    assert d.max() < 1e-9


def test_scene_surrounds_the_route(world):
    mesh = world.static_mesh()
    eye = world.info["kerb_height"] * 0 + 1.65
    route = np.asarray(world.route)
    origins, dirs = [], []
    for x, y in route[::10]:
        for az in np.linspace(0, 2 * np.pi, 16, endpoint=False):
            for el in (-0.3, 0.0, 0.3):
                origins.append((x, y, eye))
                dirs.append((np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)))
    origins, dirs = np.asarray(origins), np.asarray(dirs)
    hit = mesh.ray.intersects_any(origins, dirs)
    assert hit.mean() > 0.75
    down = mesh.ray.intersects_any(origins[:1], np.array([[0.0, 0.0, -1.0]]))
    assert down.all()


def test_snow_makes_the_ground_bright(world):
    snowy = build_world(dataclasses.replace(small_recipe(3), weather="snow"))

    def ground_brightness(w):
        g = next(p for p in w.static_parts if p.material.name == "ground")
        return float(g.material.texture.mean())

    assert ground_brightness(snowy) > 200
    assert ground_brightness(snowy) > ground_brightness(world) + 60
    roofs = next(p for p in snowy.static_parts if p.material.name == "facade")
    assert roofs.material.texture.mean() > 0  # facades keep their texture
    assert roofs.material.emissive_texture is None  # lit windows are for the night only


def test_night_lights_and_sky():
    night = build_world(small_recipe(5, night=True, anomaly_rate=0.0))
    assert night.info["lights_on"] == night.info["street_lights"] > 0
    assert sum(1 for l in night.lights if l.kind == "point") == night.info["lights_on"]
    assert max(night.background) < 0.15
    facade = next(p for p in night.static_parts if p.material.name == "facade")
    em = facade.material.emissive_texture
    assert em is not None and em.shape == facade.material.texture.shape and 0 < em.mean() < 60  # some lit windows
    heads = [l for l in night.lights if l.kind == "spot"]
    assert len(heads) == night.info["moving_cars"]
    for l in heads:
        assert l.pose_fn is not None and not np.allclose(l.pose_fn(0.0), l.pose_fn(1.0))


def test_atlas_packs_without_overlap():
    rng = np.random.default_rng(0)
    tiles = {f"t{i}": rng.integers(0, 255, (int(rng.integers(5, 90)), int(rng.integers(5, 200)), 3), dtype=np.uint8)
             for i in range(40)}
    atlas = pack_atlas(tiles, width=512)
    H, W = atlas.image.shape[:2]
    boxes = atlas.pixel_boxes
    names = list(tiles)
    for i, a in enumerate(names):
        x0, y0, x1, y1 = boxes[a]
        assert np.array_equal(atlas.image[y0:y1, x0:x1], tiles[a])
        u0, v0, u1, v1 = atlas.rects[a]
        assert 0 <= u0 < u1 <= 1 and 0 <= v0 < v1 <= 1
        # the rect's centre samples the tile (v up: row = (1 - v) * H)
        cu, cv = (u0 + u1) / 2, (v0 + v1) / 2
        assert x0 <= cu * W <= x1 and y0 <= (1 - cv) * H <= y1
        for b in names[i + 1:]:
            X0, Y0, X1, Y1 = boxes[b]
            assert x1 + 2 * GUTTER <= X0 or X1 + 2 * GUTTER <= x0 or y1 + 2 * GUTTER <= Y0 \
                or Y1 + 2 * GUTTER <= y0, (a, b)


def test_textures_are_seeded_and_periodic():
    a = noise(np.random.default_rng(1), 64, 96, 8.0)
    b = noise(np.random.default_rng(1), 64, 96, 8.0)
    assert np.array_equal(a, b) and abs(float(a.std()) - 1.0) < 1e-3
    # periodic: the wrap-around step is no larger than a typical neighbour step
    inner = np.abs(np.diff(a, axis=1)).mean()
    assert np.abs(a[:, 0] - a[:, -1]).mean() < 2 * inner
    p = plate(np.random.default_rng(2), "eu")
    assert p.shape[1] > 3 * p.shape[0] and p.std() > 0.1


def test_mesh_builder_box_is_closed_outward_and_mapped():
    b = MeshBuilder()
    rect = (0.25, 0.5, 0.75, 1.0)
    T = translate(1.0, 2.0, 3.0) @ rot_z(0.3)
    b.box((0.0, 0.0, 0.0), (1.0, 2.0, 3.0), rect, T=T, faces="xXyYZz")
    m = b.mesh()
    assert len(b) == len(m.faces) == 12
    assert abs(m.volume - 6.0) < 1e-9      # outward faces give a positive volume
    uv = m.visual.uv
    assert uv[:, 0].min() == 0.25 and uv[:, 0].max() == 0.75 and uv[:, 1].min() == 0.5 and uv[:, 1].max() == 1.0
    assert np.allclose(m.vertices.mean(0), T[:3, :3] @ (0.5, 1.0, 1.5) + T[:3, 3])


def test_every_weather_has_sky_and_weather_params():
    weathers = set(NORMAL_WEATHERS) | {"fog", "rain", "snow"}
    assert weathers == set(SKIES) == set(WEATHER_PARAMS)
    shadowed = {w for w in weathers if sun_shadows(SceneRecipe("s", 0, weather=w))}
    assert shadowed == {"sunny", "partly_cloudy"}
    assert not any(sun_shadows(SceneRecipe("s", 0, weather=w, night=True)) for w in weathers)
    assert {w for w, p in WEATHER_PARAMS.items() if p.particles is not None} == {"rain", "snow"}
