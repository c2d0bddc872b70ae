"""The state one city is built in: the recipe, its random streams, textures and materials,
the mesh builders per static material, and the plan the parts share (crossings, buildings,
lanes, occupied sidewalk spans, lights, dynamic objects, counts)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.silver.city.atlases import make_textures, scene_materials
from pipeline.silver.city.dimensions import CROSS_LENGTH, ROAD_TILE, Y_AFTER, Y_BEFORE
from pipeline.silver.mesh import MeshBuilder
from pipeline.silver.recipe import SceneRecipe
from pipeline.silver.textures.atlas import sub_rect
from pipeline.silver.world import DynamicObject, Light


@dataclass
class Crossing:
    """A cross street at ``y = yc`` (carriageway ``width``, sidewalks of ``sidewalk``)."""

    yc: float
    width: float
    sidewalk: float
    zebra_main: tuple[bool, bool]     # south, north of the intersection on the main street
    zebra_cross: tuple[bool, bool]    # west, east cross-street mouths


@dataclass
class Building:
    """An axis-aligned lot ``lo``..``hi`` (x, y) with a facade style index."""

    lo: tuple[float, float]
    hi: tuple[float, float]
    height: float
    style: int
    front: str           # faces that look onto a street: subset of "xXyY"
    back_row: bool = False


class City:
    """Everything the city's parts read and add to while one recipe is built.

    Streams (one per part, so that a part's draws do not shift another's): ``rng_tex``,
    ``rng_layout``, ``rng_build``, ``rng_props``, ``rng_cars``, ``rng_people``, ``rng_light``.
    ``builders`` holds one :class:`~pipeline.silver.mesh.MeshBuilder` per static material
    (``mats.static``, same keys).
    """

    def __init__(self, recipe: SceneRecipe) -> None:
        self.recipe = recipe
        ss = np.random.SeedSequence([int(recipe.seed) & 0xFFFFFFFF, 0x5117E5])
        (self.rng_tex, self.rng_layout, self.rng_build, self.rng_props, self.rng_cars, self.rng_people,
         self.rng_light) = [np.random.default_rng(s) for s in ss.spawn(7)]
        self.snow = recipe.weather == "snow"
        self.half = recipe.street_width_m / 2.0
        self.sidewalk = recipe.sidewalk_width_m
        self.kh = float(self.rng_layout.uniform(0.1, 0.16))   # kerb height
        self.length = recipe.street_length_m
        self.y_lo = -Y_BEFORE
        self.y_hi = self.length + Y_AFTER
        self.x_end = self.half + self.sidewalk + CROSS_LENGTH
        self.tex = make_textures(recipe, self.rng_tex)
        self.mats = scene_materials(self.tex, recipe)
        self.builders = {name: MeshBuilder() for name in self.mats.static}
        self.crossings: list[Crossing] = []
        self.buildings: list[Building] = []
        self.gaps: list[tuple[int, float, float, float]] = []     # side, y0, y1, frontage x (no building)
        self.occupied: dict[int, list[tuple[float, float]]] = {1: [], -1: []}
        self.benches: list[tuple[float, float, int, float]] = []   # x, y, side, length
        self.containers: list[tuple[float, float, int]] = []
        self.lights: list[Light] = []
        self.dynamic: list[DynamicObject] = []
        self.counts: dict[str, int] = {}
        self.lanes: list[tuple[float, int]] = []      # (x, direction +1 north / -1 south)
        self.parking: list[tuple[float, int]] = []    # (x, side)
        self.parked_spans: list[tuple[float, float, float]] = []  # x, y0, y1

    # ---------------------------------------------------------------- atlas rects
    def frect(self, name: str):
        """UV rect of a facade-atlas tile."""
        return self.tex.facade.rects[name]

    def grect(self, name: str):
        """UV rect of a ground-atlas tile."""
        return self.tex.ground.rects[name]

    def prect(self, name: str):
        """UV rect of a props-atlas tile."""
        return self.tex.props.rects[name]

    def top(self, rect, atlas: str = "props"):
        """The rect for an upward face: snow in snowy weather."""
        if not self.snow:
            return rect
        return (self.tex.props if atlas == "props" else self.tex.facade).rects["snow"]

    # ---------------------------------------------------------------- plan queries
    def in_crossing_road(self, y: float, margin: float = 0.0) -> bool:
        """Whether ``y`` lies on a cross street's carriageway (widened by ``margin``)."""
        return any(abs(y - c.yc) <= c.width / 2 + margin for c in self.crossings)

    def in_crossing_corridor(self, y: float, margin: float = 0.0) -> bool:
        """Whether ``y`` lies on a cross street including its sidewalks (widened by ``margin``)."""
        return any(abs(y - c.yc) <= c.width / 2 + c.sidewalk + margin for c in self.crossings)

    # ---------------------------------------------------------------- geometry
    def ground_cell(self, x0, x1, y0, y1, z, name, k=0, mirror=False, tile_u=ROAD_TILE, tile_v=ROAD_TILE,
                    builder: str = "ground") -> None:
        """A horizontal rectangle at height ``z`` textured with (part of) ground tile ``name``
        (a tile spans ``tile_u`` x ``tile_v`` metres; ``k`` quarter turns, ``mirror``)."""
        rect = self.grect(name)
        dx, dy = x1 - x0, y1 - y0
        fu, fv = (dx / tile_u, dy / tile_v) if k % 2 == 0 else (dy / tile_u, dx / tile_v)
        r = sub_rect(rect, 0.0, 0.0, min(fu, 1.0), min(fv, 1.0))
        self.builders[builder].quad4((x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z), r, k=k, mirror=mirror)
