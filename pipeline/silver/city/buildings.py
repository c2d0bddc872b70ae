"""Buildings: lots along every street block (a back row behind the gaps, closing buildings at
street ends), facades of bays and floors from the facade atlas, shop awnings, balconies,
garden walls in the gaps, and roofs."""

from __future__ import annotations

import numpy as np

from pipeline.silver.city.context import Building, City
from pipeline.silver.mesh import BOX_FACES, tile_breaks
from pipeline.silver.textures.atlas import sub_rect


def plan_buildings(city: City) -> None:
    """Lots of random width, setback, depth, height and style along every block.

    Parameters
    ----------
    city : City
        Gets ``buildings`` and ``gaps`` (the frontages left empty, where garden walls stand).
    """
    rng = city.rng_build
    half, S = city.half, city.sidewalk
    H0, H1 = city.recipe.building_height_m
    density = float(np.clip(city.recipe.building_density, 0.0, 1.0))
    ybounds = [city.y_lo] + [v for c in city.crossings
                             for v in (c.yc - c.width / 2 - c.sidewalk - 0.5,
                                       c.yc + c.width / 2 + c.sidewalk + 0.5)] + [city.y_hi]
    blocks = list(zip(ybounds[::2], ybounds[1::2]))
    front_depth = 18.0
    for sgn in (1, -1):
        for bi, (a, b) in enumerate(blocks):
            y = a
            while y < b - 3.0:
                w = float(rng.uniform(8.0, 22.0))
                if b - (y + w) < 6.0:
                    w = b - y
                setback = 0.0 if rng.random() < 0.6 else float(rng.uniform(0.5, 3.0))
                fx = half + S + setback
                if rng.random() < density:
                    depth = float(rng.uniform(10.0, front_depth))
                    h = float(rng.uniform(H0, H1))
                    x0, x1 = (fx, fx + depth) if sgn > 0 else (-fx - depth, -fx)
                    front = "x" if sgn > 0 else "X"
                    if y <= a + 1e-6 and bi > 0:
                        front += "y"
                    if y + w >= b - 1e-6 and bi < len(blocks) - 1:
                        front += "Y"
                    city.buildings.append(Building((x0, y), (x1, y + w), h, int(rng.integers(0, 6)), front))
                else:
                    city.gaps.append((sgn, y, y + w, half + S + 0.3))
                y += w
            # second row behind (closes the view through gaps); away from the corners
            ra = a + (22.0 if bi > 0 else 0.0)
            rb = b - (22.0 if bi < len(blocks) - 1 else 0.0)
            y = ra
            xb = half + S + front_depth + 4.0
            while y < rb - 4.0:
                w = min(float(rng.uniform(12.0, 30.0)), rb - y)
                h = float(rng.uniform(H0, H1) * rng.uniform(1.0, 1.3))
                x0, x1 = (xb, xb + 14.0) if sgn > 0 else (-xb - 14.0, -xb)
                city.buildings.append(Building((x0, y), (x1, y + w), h, int(rng.integers(0, 6)),
                                               "x" if sgn > 0 else "X", back_row=True))
                y += w
    # cross streets: lots along x on both sides, facing the cross street
    for c in city.crossings:
        for sgn in (1, -1):
            for ns in (1, -1):   # north / south side of the cross street
                x = half + S + front_depth + 4.0
                while x < city.x_end - 4.0:
                    w = min(float(rng.uniform(8.0, 20.0)), city.x_end - x)
                    setback = 0.0 if rng.random() < 0.6 else float(rng.uniform(0.5, 2.5))
                    fy = c.width / 2 + c.sidewalk + setback
                    depth = float(rng.uniform(10.0, 16.0))
                    if rng.random() < max(density, 0.6):
                        X0, X1 = (x, x + w) if sgn > 0 else (-x - w, -x)
                        Y0, Y1 = (c.yc + fy, c.yc + fy + depth) if ns > 0 else (c.yc - fy - depth, c.yc - fy)
                        city.buildings.append(Building((X0, Y0), (X1, Y1), float(rng.uniform(H0, H1)),
                                                       int(rng.integers(0, 6)), "y" if ns > 0 else "Y"))
                    x += w
            # closing building at the cross street's end, facing the main street
            X0, X1 = (city.x_end, city.x_end + 14.0) if sgn > 0 else (-city.x_end - 14.0, -city.x_end)
            city.buildings.append(Building((X0, c.yc - c.width / 2 - c.sidewalk - 6.0),
                                           (X1, c.yc + c.width / 2 + c.sidewalk + 6.0),
                                           float(rng.uniform(H0, H1)), int(rng.integers(0, 6)),
                                           "x" if sgn > 0 else "X", back_row=True))
    # closing building across the far end of the main street
    city.buildings.append(Building((-half - S - 30.0, city.y_hi), (half + S + 30.0, city.y_hi + 15.0),
                                   float(rng.uniform(max(H0, 10.0), max(H1, 14.0))), int(rng.integers(0, 6)), "y",
                                   back_row=True))


def build_buildings(city: City) -> None:
    """Every planned building and a garden wall in every gap.

    Parameters
    ----------
    city : City
        Adds to the ``facade`` and ``props`` builders.
    """
    for bld in city.buildings:
        _building(city, bld)
    rng = city.rng_build
    for sgn, y0, y1, fx in city.gaps:  # garden walls in the gaps
        h = float(rng.uniform(0.9, 2.0))
        st = int(rng.integers(0, 6))
        x0, x1 = (fx, fx + 0.3) if sgn > 0 else (-fx - 0.3, -fx)
        r = sub_rect(city.frect(f"s{st}_side"), 0, 0, 1, min(1.0, h / city.tex.styles[st].tile_h))
        n = max(1, int(round((y1 - y0) / city.tex.styles[st].tile_w)))
        for i in range(n):
            a = y0 + (y1 - y0) * i / n
            c = y0 + (y1 - y0) * (i + 1) / n
            top = city.top(city.frect(f"s{st}_cornice"), "facade")
            city.builders["facade"].box((x0, a, city.kh), (x1, c, city.kh + h),
                                        {"x": r, "X": r, "y": r, "Y": r, "Z": top})


def _building(city: City, bld: Building) -> None:
    """Walls (shops / doors at street level on fronts, upper floors two at a time), cornice,
    balconies and a flat roof."""
    rng = city.rng_build
    st = city.tex.styles[bld.style]
    b = city.builders["facade"]
    z0 = city.kh
    floors = max(1, int(round((bld.height - st.ground_h) / st.floor_h)))
    top = z0 + st.ground_h + floors * st.floor_h
    lo, hi = (bld.lo[0], bld.lo[1], z0), (bld.hi[0], bld.hi[1], top)
    for f in "xXyY":
        p0, du, _ = BOX_FACES[f](lo, hi)
        p0, du = np.asarray(p0, float), np.asarray(du, float)
        length = float(np.linalg.norm(du))
        if length < 0.5:
            continue
        d = du / length
        n_bays = max(1, int(round(length / st.bay_w)))
        bay = length / n_bays
        front = f in bld.front
        cols = [(i * 2, min(2, n_bays - 2 * i)) for i in range((n_bays + 1) // 2)]
        # ground floor
        for c0, nb in cols:
            fu = nb / 2.0
            org = p0 + d * (c0 * bay)
            width = d * (nb * bay)
            if front:
                kind = ("shop" if rng.random() < st.shop_prob else str(rng.choice(["door", "shutter"])))
                name = f"s{bld.style}_{kind}{int(rng.integers(0, 3))}" if kind == "shop" else f"s{bld.style}_{kind}"
                b.quad(org, width, (0, 0, st.ground_h), sub_rect(city.frect(name), 0, 0, fu, 1))
                if kind == "shop" and rng.random() < 0.35 and not bld.back_row:
                    _awning(city, org, width, d, st.ground_h)
            else:
                b.quad(org, width, (0, 0, st.ground_h),
                       sub_rect(city.frect(f"s{bld.style}_side"), 0, 0, fu, min(1.0, st.ground_h / st.tile_h)))
        # upper floors, two at a time
        fl = 0
        while fl < floors:
            nf = min(2, floors - fl)
            zb = z0 + st.ground_h + fl * st.floor_h
            for c0, nb in cols:
                fu = nb / 2.0
                org = p0 + d * (c0 * bay)
                org = np.array([org[0], org[1], zb])
                name = f"s{bld.style}_up{int(rng.integers(0, 2))}" if front else f"s{bld.style}_side"
                b.quad(org, d * (nb * bay), (0, 0, nf * st.floor_h), sub_rect(city.frect(name), 0, 0, fu, nf / 2.0))
            fl += nf
        # cornice / parapet
        for c0, nb in cols:
            org = p0 + d * (c0 * bay)
            org = np.array([org[0], org[1], top])
            cornice = sub_rect(city.frect(f"s{bld.style}_cornice"), 0, 0, nb / 2.0, 1)
            b.quad(org, d * (nb * bay), (0, 0, 0.8), cornice)
        # balconies on fronts
        if front and st.balcony and not bld.back_row and floors >= 2:
            normal = np.cross(d, (0, 0, 1.0))
            for fl_i in range(1, min(floors, 6)):
                for bay_i in range(n_bays):
                    if (bay_i + fl_i) % 2 == 0 or rng.random() < 0.3:
                        continue
                    _balcony(city, p0 + d * (bay_i * bay), d, normal, bay, z0 + st.ground_h + fl_i * st.floor_h)
    # roof (cells of ~8 m)
    hroof = top + 0.8
    xs = tile_breaks(lo[0], hi[0], 8.0)
    ys = tile_breaks(lo[1], hi[1], 8.0)
    rr = city.frect(f"roof{int(rng.integers(0, 2))}") if not city.snow else city.frect("roof0")
    for x0, x1 in zip(xs[:-1], xs[1:]):
        for y0, y1 in zip(ys[:-1], ys[1:]):
            b.quad4((x0, y0, hroof), (x1, y0, hroof), (x1, y1, hroof), (x0, y1, hroof), rr)


def _awning(city: City, org, width, d, ground_h) -> None:
    """A slanted shop awning over the bay from ``org`` spanning ``width`` along ``d``."""
    out = np.cross(d, (0, 0, 1.0))
    depth = float(city.rng_build.uniform(1.0, 1.6))
    z_top = ground_h - 0.35 + city.kh
    drop = 0.45
    p0 = np.array([org[0], org[1], z_top])
    r = city.prect(f"awning{int(city.rng_build.integers(0, 3))}")
    du = np.asarray(width, float)
    dv = out * depth + np.array([0, 0, -drop])
    b = city.builders["props"]
    # top (slanted, outward-up normal) and underside, plus the front valance
    b.quad4(p0, p0 + du, p0 + du + dv, p0 + dv, r)                       # normal du x dv
    b.quad4(p0 + dv, p0 + du + dv, p0 + du, p0, r)                       # reverse side
    v0 = p0 + dv
    b.quad4(v0 + np.array([0, 0, -0.25]), v0 + du + np.array([0, 0, -0.25]), v0 + du, v0, r)
    b.quad4(v0 + du + np.array([0, 0, -0.25]), v0 + np.array([0, 0, -0.25]), v0, v0 + du, r)


def _balcony(city: City, org, d, normal, bay, z) -> None:
    """A slab with railings on three sides, sticking out of the wall along ``normal``."""
    depth, th = 1.0, 0.15
    a = org + d * 0.3
    w = d * (bay - 0.6)
    p = np.array([a[0], a[1], z])
    corners = [p, p + w, p + w + normal * depth, p + normal * depth]
    xs = [c[0] for c in corners]
    ys = [c[1] for c in corners]
    lo = (min(xs), min(ys), z - th)
    hi = (max(xs), max(ys), z)
    slab = sub_rect(city.frect("s0_cornice"), 0, 0, 0.3, 0.3)
    city.builders["facade"].box(lo, hi, {"x": slab, "X": slab, "y": slab, "Y": slab, "z": slab,
                                         "Z": city.top(slab, "facade")}, faces="xXyYZz")
    rail = city.prect("railing")
    q0 = p + normal * depth
    b = city.builders["props"]
    for (s0, s1) in ((q0, q0 + w), (p, q0), (p + w, q0 + w)):
        b.quad4(s0, s1, s1 + np.array([0, 0, 1.0]), s0 + np.array([0, 0, 1.0]), rail)
        b.quad4(s1, s0, s0 + np.array([0, 0, 1.0]), s1 + np.array([0, 0, 1.0]), rail)
