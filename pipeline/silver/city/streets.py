"""Streets: the crossings and lanes of the plan, road surfaces with markings and zebras,
raised sidewalks with kerbs, the lots behind them, and the route the camera walks."""

from __future__ import annotations

import numpy as np

from pipeline.silver.city.context import City, Crossing
from pipeline.silver.city.dimensions import CENTRE_STRIP, KERB_STRIP, LOT_TILE, PAVER_TILE, ROAD_TILE
from pipeline.silver.mesh import BOX_FACES, tile_breaks
from pipeline.silver.textures.atlas import sub_rect


def plan_crossings(city: City) -> None:
    """Place ``recipe.n_crossings`` cross streets along the main street (at least 28 m apart).

    Parameters
    ----------
    city : City
        Gets ``crossings`` (sorted by ``yc``).
    """
    rng = city.rng_layout
    n = int(city.recipe.n_crossings)
    lo, hi = 14.0, city.length + 25.0
    placed: list[float] = []
    for _ in range(200):
        if len(placed) >= n:
            break
        y = float(rng.uniform(lo, hi))
        if all(abs(y - p) > 28.0 for p in placed):
            placed.append(y)
    for y in sorted(placed):
        w = float(rng.uniform(6.0, 10.0))
        city.crossings.append(Crossing(y, w, float(np.clip(rng.uniform(2.0, 3.5), 2.0, city.sidewalk + 1)),
                                       (bool(rng.random() < 0.7), bool(rng.random() < 0.7)),
                                       (bool(rng.random() < 0.6), bool(rng.random() < 0.6))))


def plan_lanes(city: City) -> None:
    """Parking sides (both on wide streets) and driving lanes (right-hand traffic).

    Parameters
    ----------
    city : City
        Gets ``parking`` (x, side) and ``lanes`` (x, direction).
    """
    half, rng = city.half, city.rng_layout
    W = city.recipe.street_width_m
    if W >= 10.0:
        park_sides = [1, -1]
    else:
        park_sides = [int(rng.choice([1, -1]))]
    for s in park_sides:
        city.parking.append((s * (half - 1.05), s))
    for s in (1, -1):  # east lane northbound, west lane southbound (right-hand traffic)
        parked = s in park_sides
        x = s * max(1.7, (half - (2.2 if parked else 0.0)) / 2.0)
        if parked and abs(x) + 0.95 > half - 2.0:
            continue
        if abs(x) + 0.95 > half:
            continue
        city.lanes.append((x, s))
    if not city.lanes:
        city.lanes.append((-min(1.7, half - 1.0), -1))


def build_roads(city: City) -> None:
    """Asphalt of the main and cross streets (centre line, zebras, drains) and a far ground plane.

    Parameters
    ----------
    city : City
        Adds to the ``ground`` builder.
    """
    rng = city.rng_layout
    half, cs = city.half, CENTRE_STRIP / 2
    specials: list[tuple[float, float, str]] = []
    for c in city.crossings:
        specials.append((c.yc - c.width / 2, c.yc + c.width / 2, "inter"))
        if c.zebra_main[0]:
            specials.append((c.yc - c.width / 2 - 3.5, c.yc - c.width / 2 - 0.5, "zebra"))
        if c.zebra_main[1]:
            specials.append((c.yc + c.width / 2 + 0.5, c.yc + c.width / 2 + 3.5, "zebra"))
    y_end = city.y_hi + 0.01
    extra = [e for s in specials for e in s[:2]]
    ys = tile_breaks(city.y_lo, y_end, ROAD_TILE, extra)
    cols = list(tile_breaks(-half, -cs, ROAD_TILE)) + list(tile_breaks(cs, half, ROAD_TILE))
    lane_cols = [(a, b) for a, b in zip(cols[:-1], cols[1:]) if not (a < 0 < b)]

    def kind_of(y):
        for a, b, k in specials:
            if a - 1e-6 <= y < b - 1e-6:
                return k
        return "normal"

    for y0, y1 in zip(ys[:-1], ys[1:]):
        kind = kind_of((y0 + y1) / 2)
        for x0, x1 in lane_cols:
            if kind == "zebra":
                city.ground_cell(x0, x1, y0, y1, 0.0, "zebra")
            else:
                _asphalt_cell(city, x0, x1, y0, y1, edge=-1 if x0 <= -half + 1e-6 else (1 if x1 >= half - 1e-6 else 0))
        name = "dash" if kind == "normal" else None
        if name:
            city.ground_cell(-cs, cs, y0, y1, 0.0, name, tile_u=CENTRE_STRIP)
        else:
            _asphalt_cell(city, -cs, cs, y0, y1, edge=0, k=0)
    # cross streets (texture v runs along x: k = 1)
    for c in city.crossings:
        ya, yb = c.yc - c.width / 2, c.yc + c.width / 2
        rows = list(tile_breaks(ya, c.yc - cs, ROAD_TILE)) + list(tile_breaks(c.yc + cs, yb, ROAD_TILE))
        lane_rows = [(a, b) for a, b in zip(rows[:-1], rows[1:]) if not (a < c.yc < b)]
        for side in (1, -1):
            zebra = c.zebra_cross[0 if side < 0 else 1]
            za, zb = half + 0.5, half + 3.5
            xs_ = tile_breaks(half, city.x_end, ROAD_TILE, [za, zb] if zebra else [])
            for x0, x1 in zip(xs_[:-1], xs_[1:]):
                X0, X1 = (x0, x1) if side > 0 else (-x1, -x0)
                is_z = zebra and za - 1e-6 <= (x0 + x1) / 2 <= zb + 1e-6
                for y0, y1 in lane_rows:
                    if is_z:
                        city.ground_cell(X0, X1, y0, y1, 0.0, "zebra", k=1)
                    else:
                        _asphalt_cell(city, X0, X1, y0, y1, edge=0, k=1 if city.snow else int(rng.integers(0, 4)))
                if is_z or x0 < half + 0.6:
                    _asphalt_cell(city, X0, X1, c.yc - cs, c.yc + cs, edge=0, k=1)
                else:
                    city.ground_cell(X0, X1, c.yc - cs, c.yc + cs, 0.0, "dash", k=1, tile_u=CENTRE_STRIP)
    # far ground plane under everything (seen beyond the built area)
    big = 400.0
    r = sub_rect(city.grect("grass" if not city.snow else "lot"), 0, 0, 1, 1)
    for i in range(-4, 4):
        for j in range(-2, 6):
            x0, y0 = i * big / 4, city.y_lo + j * big / 4 - 100
            city.builders["ground"].quad4((x0, y0, -0.06), (x0 + big / 4, y0, -0.06),
                                          (x0 + big / 4, y0 + big / 4, -0.06), (x0, y0 + big / 4, -0.06), r)


def _asphalt_cell(city: City, x0, x1, y0, y1, edge: int, k: int | None = None) -> None:
    """One asphalt cell, a random variant and orientation (``edge``: -1 / +1 at a gutter, else 0)."""
    rng = city.rng_layout
    j = int(rng.choice(5, p=[0.4, 0.3, 0.15, 0.1, 0.05]))  # plain, plain, cracked, patched, manhole
    kk = int(rng.integers(0, 4)) if k is None else k
    mirror = bool(rng.random() < 0.5)
    if city.snow:   # snow tiles carry wheel tracks along v: keep them aligned
        kk, mirror = (0 if k is None else k), False
    if edge != 0 and rng.random() < 0.12:   # drain at the gutter (drawn at the tile's u = 0 side)
        j, kk, mirror = 5, (0 if edge < 0 else 2), False
    city.ground_cell(x0, x1, y0, y1, 0.0, f"asph{j}", k=kk, mirror=mirror)


def sidewalk_piece(city: City, x0: float, x1: float, y0: float, y1: float, kerb_edges: str) -> None:
    """A raised sidewalk slab ``x0..x1`` x ``y0..y1``: pavers, kerb stones and side faces.

    Parameters
    ----------
    city : City
        Adds to the ``ground`` builder.
    x0, x1, y0, y1 : float
        The slab's extent in metres (top at the kerb height ``city.kh``).
    kerb_edges : str
        Subset of "xXyY": the edges facing a road (they get kerb stones).
    """
    kh, ks = city.kh, KERB_STRIP
    b = city.builders["ground"]
    ix0 = x0 + (ks if "x" in kerb_edges else 0)
    ix1 = x1 - (ks if "X" in kerb_edges else 0)
    iy0 = y0 + (ks if "y" in kerb_edges else 0)
    iy1 = y1 - (ks if "Y" in kerb_edges else 0)
    rng = city.rng_layout
    # pavers
    for cx0, cx1 in zip(tile_breaks(ix0, ix1, PAVER_TILE)[:-1], tile_breaks(ix0, ix1, PAVER_TILE)[1:]):
        for cy0, cy1 in zip(tile_breaks(iy0, iy1, PAVER_TILE)[:-1], tile_breaks(iy0, iy1, PAVER_TILE)[1:]):
            city.ground_cell(cx0, cx1, cy0, cy1, kh, f"pave{int(rng.integers(0, 3))}", k=0,
                             tile_u=PAVER_TILE, tile_v=PAVER_TILE)
    # kerb stones on top (long axis along the edge)
    for e in kerb_edges:
        if e in "xX":
            xa, xb = (x0, x0 + ks) if e == "x" else (x1 - ks, x1)
            ys = tile_breaks(y0, y1, ROAD_TILE)
            for a, c in zip(ys[:-1], ys[1:]):
                city.ground_cell(xa, xb, a, c, kh, "kerb", k=0, tile_u=KERB_STRIP)
        else:
            ya, yb = (y0, y0 + ks) if e == "y" else (y1 - ks, y1)
            xs = tile_breaks(ix0, ix1, ROAD_TILE)
            for a, c in zip(xs[:-1], xs[1:]):
                city.ground_cell(a, c, ya, yb, kh, "kerb", k=1, tile_u=KERB_STRIP)
    # vertical faces
    rect = city.grect("kerb_side")
    lo, hi = (x0, y0, 0.0), (x1, y1, kh)
    for f in "xXyY":
        p0, du, dv = BOX_FACES[f](lo, hi)
        length = float(np.linalg.norm(du))
        n = max(1, int(np.ceil(length / ROAD_TILE)))
        du = np.asarray(du) / n
        for i in range(n):
            b.quad(np.asarray(p0) + du * i, du, dv, sub_rect(rect, 0, 0, min(1.0, length / n / ROAD_TILE), 1))


def build_sidewalks_and_lots(city: City) -> None:
    """Sidewalks along every street and the lot ground behind them (paving, grass, dirt).

    Parameters
    ----------
    city : City
        Adds to the ``ground`` builder.
    """
    half, S = city.half, city.sidewalk
    cuts = sorted((c.yc - c.width / 2, c.yc + c.width / 2) for c in city.crossings)
    bounds = [city.y_lo] + [v for ab in cuts for v in ab] + [city.y_hi]
    for sgn in (1, -1):
        for a, b in zip(bounds[::2], bounds[1::2]):
            x0, x1 = (half, half + S) if sgn > 0 else (-half - S, -half)
            edges = ("x" if sgn > 0 else "X") + ("y" if a > city.y_lo else "") + ("Y" if b < city.y_hi else "")
            sidewalk_piece(city, x0, x1, a, b, edges)
    for c in city.crossings:
        for sgn in (1, -1):
            xa, xb = (half + S, city.x_end) if sgn > 0 else (-city.x_end, -half - S)
            sidewalk_piece(city, xa, xb, c.yc + c.width / 2, c.yc + c.width / 2 + c.sidewalk, "y")
            sidewalk_piece(city, xa, xb, c.yc - c.width / 2 - c.sidewalk, c.yc - c.width / 2, "Y")
    # lot ground behind the sidewalks: paving near the street, grass / dirt further back
    rng = city.rng_layout
    ybounds = [city.y_lo] + [v for c in sorted(city.crossings, key=lambda c: c.yc)
                             for v in (c.yc - c.width / 2 - c.sidewalk, c.yc + c.width / 2 + c.sidewalk)] + [city.y_hi]
    for sgn in (1, -1):
        for a, b in zip(ybounds[::2], ybounds[1::2]):
            xs = tile_breaks(half + S, city.x_end, LOT_TILE)
            ys = tile_breaks(a, b, LOT_TILE)
            for x0, x1 in zip(xs[:-1], xs[1:]):
                for y0, y1 in zip(ys[:-1], ys[1:]):
                    X0, X1 = (x0, x1) if sgn > 0 else (-x1, -x0)
                    name = "lot" if x0 < half + S + 4.0 else ("grass" if rng.random() < 0.7 else "dirt")
                    tile = LOT_TILE if name != "dirt" else 1.5
                    city.ground_cell(X0, X1, y0, y1, city.kh, name, k=int(rng.integers(0, 4)),
                                     tile_u=tile, tile_v=tile)


def build_route(city: City) -> np.ndarray:
    """The camera's walk: the main street's centre line, 1 m apart; with probability 0.25 it
    turns into a cross street (``counts["route_turn"]`` is the side, 0 when straight).

    Parameters
    ----------
    city : City
        Its plan (crossings); draws from ``rng_layout``.

    Returns
    -------
    np.ndarray
        (K, 2) waypoints (x, y) in metres.
    """
    rng = city.rng_layout
    ys = np.arange(0.0, city.length + 1e-6, 1.0)
    pts = np.column_stack([np.zeros_like(ys), ys])
    city.counts["route_turn"] = 0
    cands = [c for c in city.crossings if 8.0 < c.yc < city.length - 5.0]
    if cands and rng.random() < 0.25:
        c = cands[int(rng.integers(0, len(cands)))]
        side = int(rng.choice([1, -1]))
        radius = min(c.width / 2, 4.0)
        straight = np.column_stack([np.zeros(int(c.yc - radius)), np.arange(0.0, int(c.yc - radius))])
        y_s = c.yc - radius
        ang = np.linspace(0, np.pi / 2, 7)[1:]
        arc = np.column_stack([side * radius * (1 - np.cos(ang)), y_s + radius * np.sin(ang)])
        rest = max(0.0, city.length - c.yc)
        xs = np.arange(radius + 1.0, min(radius + rest, city.x_end - 15.0) + 1e-6, 1.0)
        leg = np.column_stack([side * xs, np.full(len(xs), c.yc)])
        pts = np.concatenate([straight, [[0.0, y_s]], arc, leg])
        city.counts["route_turn"] = side
    return pts
