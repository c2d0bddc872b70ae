"""The city's textures as per-material atlases (procedural tiles of :mod:`pipeline.silver.textures`
packed together) and the materials that use them.

Static geometry is merged into a handful of materials whose textures are atlases (facades,
ground, vegetation, props, bags; lit lamp glass is plain emissive). Dynamic objects share their textures too: all
cars' bodies use one greyscale panel atlas tinted by the car's ``base_color``; all people
use one material. The same ``np.ndarray`` object is reused for a shared texture, so a
renderer can cache uploads by ``id(material.texture)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.silver.city.dimensions import (
    CAR_SPECS,
    CENTRE_STRIP,
    KERB_STRIP,
    LOT_TILE,
    PAVER_TILE,
    ROAD_TILE,
    CarShape,
)
from pipeline.silver.recipe import SceneRecipe
from pipeline.silver.textures.atlas import Atlas, pack_atlas
from pipeline.silver.textures.basics import FACADE_PPM, GROUND_PPM, grain, jitter, modulate, solid, to_u8
from pipeline.silver.textures.facades import facade_ground, facade_side, facade_upper, night_emission
from pipeline.silver.textures.ground import asphalt, dirt, grass, kerb, paint, pavers, snow_tex, wet_look
from pipeline.silver.textures.people import CLOTH_COLOURS, HAIR, SKIN, cloth, head
from pipeline.silver.textures.plants import bark, foliage
from pipeline.silver.textures.props import bag, metal, plastic, traffic_sign, wood
from pipeline.silver.textures.vehicles import car_details, plate, wheel
from pipeline.silver.textures.walls import WALL_KINDS, FacadeStyle, cornice, random_style, roof
from pipeline.silver.world import Material

#: Sign faces of the props atlas (tiles ``sign_<kind>``); "poster2" is a second poster.
SIGN_KINDS = ("no_entry", "speed", "stop", "warning", "parking", "blue", "street", "poster", "poster2")


@dataclass
class SceneTextures:
    """Every atlas of one scene (``rects`` name -> UV rect) and the facade styles."""

    facade: Atlas
    styles: list[FacadeStyle]
    ground: Atlas
    vegetation: Atlas
    props: Atlas
    bags: Atlas
    cars: Atlas
    car_body: Atlas
    people: Atlas
    n_heads: int
    n_cloth: int
    facade_emission: np.ndarray | None = None   # night only: lit windows, same layout as ``facade``
    seconds: float = 0.0


@dataclass
class SceneMaterials:
    """The materials shared by many meshes of one scene (a car's paint is its own)."""

    static: dict[str, Material]   # per static mesh builder, in draw order
    car_glass: Material
    car_details: Material
    headlight: Material
    people: Material
    snow_props: Material          # snow on parked cars (props atlas)


def make_textures(recipe: SceneRecipe, rng: np.random.Generator) -> SceneTextures:
    """Every texture of one scene, packed into per-material atlases.

    Parameters
    ----------
    recipe : SceneRecipe
        Its weather (snow, wet), night and car count shape the tiles.
    rng : np.random.Generator
        The scene's texture stream (consumed in a fixed order).

    Returns
    -------
    SceneTextures
        RGB uint8 atlases (H, W, 3); ``facade_emission`` (H, W, 3) at night, else None.
    """
    t0 = time.perf_counter()
    snow = recipe.weather == "snow"
    wet = recipe.weather == "rain"
    styles, ftiles, glass = _facade_tiles(rng, snow)
    facade = pack_atlas(ftiles, width=2048)
    ground = pack_atlas(_ground_tiles(rng, snow, wet), width=1024)
    vegetation = pack_atlas(_vegetation_tiles(rng, snow), width=512)
    props = pack_atlas(_prop_tiles(rng), width=1024)
    bags = pack_atlas({f"bag{j}": to_u8(bag(rng, 96)) for j in range(3)}, width=512)
    cars = pack_atlas(_car_detail_tiles(rng, recipe.n_cars), width=1024)
    car_body = pack_atlas(_car_body_tiles(), width=512)
    n_heads, n_cloth = 10, 16
    people = pack_atlas(_people_tiles(rng, n_heads, n_cloth), width=512)
    facade_emission = None
    if recipe.night:  # lit windows / shops / signs: same tile sizes and order -> same layout as ``facade``
        et = {name: to_u8(night_emission(rng, img, glass.get(name, []))) for name, img in ftiles.items()}
        em = pack_atlas(et, width=2048, fill=(0, 0, 0))
        assert em.rects == facade.rects
        facade_emission = em.image
    return SceneTextures(facade, styles, ground, vegetation, props, bags, cars, car_body, people, n_heads, n_cloth,
                         facade_emission, time.perf_counter() - t0)


def scene_materials(tex: SceneTextures, recipe: SceneRecipe) -> SceneMaterials:
    """The materials of one scene on its atlases.

    Parameters
    ----------
    tex : SceneTextures
        The atlases; each shared image becomes the texture of every material that uses it.
    recipe : SceneRecipe
        Its weather sets the ground's roughness (wet, snowy, dry).

    Returns
    -------
    SceneMaterials
        Static materials keyed like the static mesh builders, and the shared dynamic ones.
    """
    roughness_ground = 0.3 if recipe.weather == "rain" else (0.75 if recipe.weather == "snow" else 0.9)
    static = {
        "facade": Material("facade", texture=tex.facade.image, roughness=0.85,
                           emissive=(1.0, 1.0, 1.0) if tex.facade_emission is not None else (0.0, 0.0, 0.0),
                           emissive_texture=tex.facade_emission),
        "ground": Material("ground", texture=tex.ground.image, roughness=roughness_ground),
        "vegetation": Material("vegetation", texture=tex.vegetation.image, roughness=0.9),
        "props": Material("props", texture=tex.props.image, roughness=0.6, metallic=0.1),
        "bags": Material("bags", texture=tex.bags.image, roughness=0.35),
        "lamp_on": Material("lamp_on", base_color=(1.0, 0.95, 0.8, 1.0), roughness=0.3, emissive=(1.0, 0.85, 0.6)),
    }
    return SceneMaterials(
        static=static,
        car_glass=Material("car_glass", texture=tex.cars.image, roughness=0.05, metallic=0.2),
        car_details=Material("car_details", texture=tex.cars.image, roughness=0.5),
        headlight=Material("headlight_on", base_color=(1.0, 1.0, 0.95, 1.0), emissive=(1.0, 0.97, 0.9), roughness=0.2),
        people=Material("people", texture=tex.people.image, roughness=0.9),
        snow_props=Material("snow", texture=tex.props.image, roughness=0.8),
    )


# --------------------------------------------------------------------------- tiles per atlas

def _facade_tiles(rng: np.random.Generator, snow: bool):
    """6 facade styles (at least 4 wall kinds), their tiles, and each tile's window-glass boxes."""
    ppm = FACADE_PPM
    kinds = list(rng.choice(WALL_KINDS, 4, replace=False)) + [None, None]
    styles = [random_style(rng, k) for k in kinds]
    ftiles: dict[str, np.ndarray] = {}
    glass: dict[str, list] = {}

    def keep(name, fn, *args):
        glass[name] = []
        ftiles[name] = to_u8(fn(rng, *args, ppm, glass[name]))

    for i, st in enumerate(styles):
        keep(f"s{i}_up0", facade_upper, st)
        keep(f"s{i}_up1", facade_upper, st)
        keep(f"s{i}_side", facade_side, st)
        for j in range(3):
            keep(f"s{i}_shop{j}", facade_ground, st, "shop")
        keep(f"s{i}_door", facade_ground, st, "door")
        keep(f"s{i}_shutter", facade_ground, st, "shutter")
        ftiles[f"s{i}_cornice"] = to_u8(cornice(rng, st, ppm))
    for j in range(2):
        ftiles[f"roof{j}"] = to_u8(roof(rng, 128, snow=snow))
    ftiles["snow"] = to_u8(snow_tex(rng, 64, 64))
    return styles, ftiles, glass


def _ground_tiles(rng: np.random.Generator, snow: bool, wet: bool) -> dict[str, np.ndarray]:
    """Road, markings, sidewalks, kerbs, grass (snow-covered or wet with the weather)."""
    gp = GROUND_PPM
    rs = int(round(ROAD_TILE * gp))
    gt: dict[str, np.ndarray] = {}
    variants = ("plain", "plain", "cracked", "patched", "manhole", "drain")
    for j, var in enumerate(variants):
        if snow:
            gt[f"asph{j}"] = to_u8(snow_tex(rng, rs, rs, gp, tracks=True))
        else:
            gt[f"asph{j}"] = to_u8(asphalt(rng, rs, gp, variant=var, wet=wet))
    sw = int(round(CENTRE_STRIP * gp))
    for name in ("dash", "line"):
        base = asphalt(rng, rs, gp)[:, :sw] if not snow else snow_tex(rng, rs, sw, gp)
        mask = np.zeros((rs, sw), np.float32)
        mask[:, 2:sw - 2] = 1.0
        if name == "dash":
            mask[: rs // 2] = 0.0  # painted over the lower half of the tile (v < 0.5)
        img = paint(rng, rs, sw, base, mask * (0.25 if snow else 1.0))
        gt[name] = to_u8(wet_look(rng, img, gp) if wet else img)
    zb = asphalt(rng, rs, gp) if not snow else snow_tex(rng, rs, rs, gp, tracks=True)
    xs = (np.arange(rs) + 0.5) / gp
    zm = (((xs % 1.0) > 0.25) & ((xs % 1.0) < 0.75)).astype(np.float32)[None, :] * np.ones((rs, 1), np.float32)
    zimg = paint(rng, rs, rs, zb, zm * (0.3 if snow else 1.0), wear=0.3)
    gt["zebra"] = to_u8(wet_look(rng, zimg, gp) if wet else zimg)
    ps = int(round(PAVER_TILE * gp))
    pav_colour = np.asarray([(0.62, 0.6, 0.57), (0.55, 0.4, 0.35), (0.7, 0.66, 0.58), (0.48, 0.48, 0.5)]
                            [int(rng.integers(0, 4))], np.float32)
    pattern = str(rng.choice(["slabs", "bricks", "offset"]))
    for j in range(3):
        if snow:
            gt[f"pave{j}"] = to_u8(snow_tex(rng, ps, ps, gp))
        else:
            colour = pav_colour * float(rng.uniform(0.93, 1.07))
            gt[f"pave{j}"] = to_u8(pavers(rng, ps, gp, pattern=pattern, colour=colour, wet=wet))
    kh_px = max(8, int(round(0.15 * gp)))
    ks = int(round(KERB_STRIP * gp))
    if snow:
        gt["kerb"] = to_u8(snow_tex(rng, rs, ks, gp))
        side = kerb(rng, rs, kh_px, gp)
        side[:, : max(2, kh_px // 3)] = 0.9      # a snow crust on the kerb's edge
    else:
        gt["kerb"] = to_u8(kerb(rng, rs, ks, gp, wet=wet))
        side = kerb(rng, rs, kh_px, gp, wet=wet)
    gt["kerb_side"] = to_u8(np.transpose(side, (1, 0, 2))[::-1])
    ls = int(round(LOT_TILE * gp / 2))  # lots are seen from afar: half density
    if snow:
        gt["grass"] = to_u8(snow_tex(rng, ls, ls, gp / 2))
        gt["dirt"] = to_u8(snow_tex(rng, 128, 128, gp))
        gt["lot"] = to_u8(snow_tex(rng, ls, ls, gp / 2))
    else:
        gt["grass"] = to_u8(grass(rng, ls, gp / 2, dirt=0.25))
        gt["dirt"] = to_u8(dirt(rng, 128, gp))
        gt["lot"] = to_u8(pavers(rng, ls, gp / 2, pattern="slabs", wet=wet))
    return gt


def _vegetation_tiles(rng: np.random.Generator, snow: bool) -> dict[str, np.ndarray]:
    """Two kinds of leaves and bark."""
    return {"leaves0": to_u8(foliage(rng, 192, snow=snow)),
            "leaves1": to_u8(foliage(rng, 192, snow=snow, autumn=float(rng.uniform(0, 0.5)))),
            "bark": to_u8(bark(rng, 192, 96))}


def _prop_tiles(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Street furniture: wood, metals, concrete, snow, lamp glass, bins, signs, railing, awnings."""
    pt: dict[str, np.ndarray] = {
        "wood": to_u8(wood(rng, 64, 256)),
        "wood2": to_u8(wood(rng, 64, 256, colour=(0.3, 0.18, 0.1))),
        "metal": to_u8(metal(rng, 64, 64)),
        "metal_dark": to_u8(metal(rng, 64, 64, colour=jitter(rng, (0.12, 0.16, 0.14), 0.03), rust=0.2)),
        "metal_black": to_u8(metal(rng, 64, 64, colour=(0.07, 0.07, 0.08), rust=0.05)),
        "concrete": to_u8(modulate(solid(64, 64, (0.62, 0.61, 0.58)), grain(rng, 64, 64), 0.1)),
        "snow": to_u8(snow_tex(rng, 64, 64)),
        "lamp_glass_off": to_u8(solid(16, 16, (0.75, 0.75, 0.7))),
        "railing": None,
    }
    for j, col in enumerate([(0.15, 0.4, 0.2), (0.35, 0.36, 0.38), (0.15, 0.3, 0.6), (0.6, 0.35, 0.1)]):
        pt[f"bin{j}"] = to_u8(plastic(rng, 96, 96, jitter(rng, col, 0.03)))
    for kind in SIGN_KINDS:
        pt[f"sign_{kind}"] = to_u8(traffic_sign(rng, "poster" if kind == "poster2" else kind, 96))
    rail = solid(48, 128, (0.6, 0.62, 0.62))
    rail[:] = rail * 0.9
    rail[6:42, :] = np.asarray((0.35, 0.42, 0.45), np.float32) * 0.9   # glass/mesh infill
    for x in range(0, 128, 8):
        rail[:, x:x + 2] = (0.15, 0.15, 0.16)
    rail[:5] = (0.15, 0.15, 0.16)
    pt["railing"] = to_u8(rail)
    for j in range(3):
        a = solid(64, 128, jitter(rng, [(0.7, 0.1, 0.1), (0.1, 0.4, 0.2), (0.15, 0.25, 0.5), (0.9, 0.6, 0.1)]
                                       [int(rng.integers(0, 4))], 0.04))
        if rng.random() < 0.7:
            a[:, (np.arange(128) // 12) % 2 == 0] = (0.92, 0.9, 0.85)
        a[-10:] *= 0.8
        pt[f"awning{j}"] = to_u8(modulate(a, grain(rng, 64, 128), 0.05))
    return pt


def _car_detail_tiles(rng: np.random.Generator, n_cars: int) -> dict[str, np.ndarray]:
    """Number plates (one per car, on both ends), wheels, glass, lights, grille."""
    ct: dict[str, np.ndarray] = {}
    for i in range(max(1, n_cars)):
        ct[f"plate{i}"] = to_u8(plate(rng, height_px=36))
    for j in range(3):
        ct[f"wheel{j}"] = to_u8(wheel(rng, 64))
    for k, v in car_details(rng).items():
        ct[k] = to_u8(v)
    return ct


def _car_body_tiles() -> dict[str, np.ndarray]:
    """Greyscale body panels (tinted by the paint colour): a side per car shape, plain, front."""
    bt: dict[str, np.ndarray] = {}
    for shape, spec in CAR_SPECS.items():
        bt[f"{shape}_side"] = to_u8(_car_side_panel(spec))
    bt["plain"] = to_u8(solid(16, 16, (0.92, 0.92, 0.92)))
    bt["front"] = to_u8(_car_front_panel())
    return bt


def _people_tiles(rng: np.random.Generator, n_heads: int, n_cloth: int) -> dict[str, np.ndarray]:
    """Heads, cloth, skin and shoes."""
    pe: dict[str, np.ndarray] = {}
    for j in range(n_heads):
        pe[f"head{j}"] = to_u8(head(rng, SKIN[int(rng.integers(0, len(SKIN)))],
                                          HAIR[int(rng.integers(0, len(HAIR)))]))
    for j in range(n_cloth):
        colour = jitter(rng, CLOTH_COLOURS[j % len(CLOTH_COLOURS)], 0.04)
        pe[f"cloth{j}"] = to_u8(cloth(rng, colour, size_px=48))
    for j, s in enumerate(SKIN):
        pe[f"skin{j}"] = to_u8(solid(8, 8, s))
    pe["shoe"] = to_u8(solid(8, 8, (0.08, 0.07, 0.07)))
    pe["shoe_w"] = to_u8(solid(8, 8, (0.85, 0.85, 0.85)))
    return pe


def _car_side_panel(spec: CarShape, ppm: float = 40.0) -> np.ndarray:
    """Greyscale body side (tinted by the paint colour): door seams, handles, wheel arches, sill."""
    w = int(round(spec.length * ppm))
    z0, z1 = spec.body_z
    h = int(round((z1 - z0) * ppm))
    img = solid(h, w, (0.92, 0.92, 0.92))
    grad = np.linspace(1.0, 0.7, h, dtype=np.float32)[:, None, None]
    img = img * grad
    ys = lambda y: int(round((y + spec.length / 2) * ppm))  # body y -> column (rear at u = 0)
    for ax in spec.axle:
        cx = ys(ax)
        cz = int(round(h - (spec.wheel_r - z0) * ppm))
        cv2.circle(img, (cx, cz), int((spec.wheel_r + 0.06) * ppm), (0.08, 0.08, 0.08), -1)
        cv2.circle(img, (cx, cz), int((spec.wheel_r + 0.06) * ppm), (0.5, 0.5, 0.5), 1)
    for y in (spec.cabin_bot[0] + 0.2, (spec.cabin_bot[0] + spec.cabin_bot[1]) / 2, spec.cabin_bot[1] - 0.1):
        cv2.line(img, (ys(y), 1), (ys(y), h - int(0.12 * ppm)), (0.35, 0.35, 0.35), 1)
    for y in ((spec.cabin_bot[0] + spec.cabin_bot[1]) / 2 - 0.3, spec.cabin_bot[1] - 0.4):
        cv2.rectangle(img, (ys(y) - 5, int(0.15 * ppm)), (ys(y) + 5, int(0.15 * ppm) + 3), (0.55, 0.55, 0.55), -1)
    img[h - int(0.1 * ppm):] *= 0.4                     # sill / rocker
    img[int(0.35 * h):int(0.35 * h) + 1] *= 0.8          # crease line
    return np.clip(img, 0, 1)


def _car_front_panel() -> np.ndarray:
    img = solid(32, 64, (0.9, 0.9, 0.9))
    img[-6:] *= 0.35
    return img

