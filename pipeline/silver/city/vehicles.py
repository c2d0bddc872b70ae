"""Cars: parked along the kerbs of the parking sides (away from crossings) and driving in the
lanes (one constant speed per lane, wrapping around far from the camera). A car is a body
tinted by its paint over the shared panel atlas, glass, details (wheels, plates, lights)
at night when moving, emissive headlights with a spot light, and snow on the parked ones in
snowy weather; ``articulated`` is None (parts are in object coordinates, facing +y)."""

from __future__ import annotations

import numpy as np

from pipeline.silver.city.context import City
from pipeline.silver.city.dimensions import CAR_SHAPES, CAR_SPECS
from pipeline.silver.mesh import MeshBuilder, rot_y, rot_z, translate
from pipeline.silver.textures.basics import jitter
from pipeline.silver.world import DynamicObject, Light, Material, MeshPart

PAINT_COLOURS = [(0.92, 0.92, 0.92), (0.05, 0.05, 0.06), (0.6, 0.62, 0.64), (0.35, 0.36, 0.38), (0.6, 0.05, 0.05),
                 (0.08, 0.15, 0.45), (0.1, 0.3, 0.15), (0.75, 0.7, 0.58), (0.9, 0.75, 0.1), (0.3, 0.15, 0.1),
                 (0.15, 0.4, 0.6), (0.8, 0.35, 0.1)]
SHAPE_WEIGHTS = [0.35, 0.3, 0.22, 0.13]   # probabilities of CAR_SHAPES


def build_cars(city: City) -> None:
    """``recipe.n_cars`` cars, ``moving_car_fraction`` of them driving (before the props: bags
    on the road avoid parked cars).

    Parameters
    ----------
    city : City
        Adds to ``dynamic``, ``parked_spans``, ``lights`` (headlights) and ``counts``.
    """
    r, rng = city.recipe, city.rng_cars
    n = int(r.n_cars)
    n_moving = int(round(n * float(np.clip(r.moving_car_fraction, 0, 1))))
    n_parked = n - n_moving
    y_range = (-10.0, city.length + 40.0)
    idx = 0
    parked = 0
    # parked: slots along the parking sides, away from crossings and zebras
    slots: list[tuple[float, float, int]] = []
    for px, side in city.parking:
        y = y_range[0]
        while y < y_range[1]:
            if not city.in_crossing_corridor(y, 5.5):
                slots.append((px, y, side))
            y += 6.0
    order = rng.permutation(len(slots)) if slots else []
    for k in order[:n_parked]:
        px, y, side = slots[int(k)]
        y += float(rng.uniform(-0.6, 0.6))
        heading = 0.0 if rng.random() < 0.7 else np.pi
        if side < 0 and rng.random() < 0.7:
            heading = np.pi
        pose0 = translate(px, y, 0.0) @ rot_z(heading + float(rng.normal(0, 0.02)))
        shape = str(rng.choice(CAR_SHAPES, p=SHAPE_WEIGHTS))
        city.parked_spans.append((px, y - 2.6, y + 2.6))
        city.dynamic.append(_car(city, idx, shape, lambda t, P=pose0: P, moving=False))
        idx += 1
        parked += 1
    # moving: per lane, one speed, evenly spread starting points (never overlap)
    moving = 0
    lane_cars: dict[int, int] = {}
    for i in range(n_moving):
        li = i % len(city.lanes)
        lane_cars[li] = lane_cars.get(li, 0) + 1
    span_lo, span_hi = city.y_lo + 8.0, city.y_hi - 8.0
    span = span_hi - span_lo
    for li, count in lane_cars.items():
        x, direction = city.lanes[li]
        speed = float(rng.uniform(4.0, 11.0))
        offs = (np.arange(count) + rng.uniform(0.2, 0.8, count) * 0.6) * (span / count)
        for k in range(count):
            y0 = span_lo + float(offs[k])
            yaw = 0.0 if direction > 0 else np.pi

            def pose(t, x=x, y0=y0, d=direction, v=speed, yaw=yaw):
                y = span_lo + (y0 - span_lo + d * v * t) % span
                return translate(x, y, 0.0) @ rot_z(yaw)

            shape = str(rng.choice(CAR_SHAPES, p=SHAPE_WEIGHTS))
            city.dynamic.append(_car(city, idx, shape, pose, moving=True))
            idx += 1
            moving += 1
    city.counts.update(cars=parked + moving, parked_cars=parked, moving_cars=moving)


def _car(city: City, idx: int, shape: str, pose, moving: bool) -> DynamicObject:
    """Car number ``idx`` of ``shape`` at ``pose(t)``; headlights on when moving at night."""
    rng = city.rng_cars
    spec = CAR_SPECS[shape]
    colour = jitter(rng, PAINT_COLOURS[int(rng.integers(0, len(PAINT_COLOURS)))], 0.03)
    paint = Material(f"car{idx}_paint", base_color=(*map(float, colour), 1.0), texture=city.tex.car_body.image,
                     metallic=float(rng.uniform(0.0, 0.9)), roughness=float(rng.uniform(0.15, 0.6)))
    body, glass, det = MeshBuilder(), MeshBuilder(), MeshBuilder()
    L2, W2 = spec.length / 2, spec.width / 2
    z0, z1 = spec.body_z
    cb = city.tex.car_body.rects
    side = cb[f"{shape}_side"]
    plain, front = cb["plain"], cb["front"]
    # body: side panels carry seams/arches; +x side runs rear->front, -x side front->rear
    body.frustum((-W2, W2, -L2, L2, z0), (-W2 + 0.06, W2 - 0.06, -L2 + 0.08, L2 - 0.12, z1),
                 {"X": side, "x": (side[2], side[1], side[0], side[3]), "Y": front, "y": front, "Z": plain,
                  "z": plain}, faces="xXyYZz")
    # cabin: glass around, painted roof; pillars are implied by the glass tint
    cw0, cw1 = W2 - 0.1, W2 - 0.22
    (rb, fb), (rt, ft) = spec.cabin_bot, spec.cabin_top
    zc = z1 + spec.cabin_h
    ca = city.tex.cars.rects
    glass.frustum((-cw0, cw0, rb, fb, z1), (-cw1, cw1, rt, ft, zc),
                  {"x": ca["glass_side"], "X": ca["glass_side"], "y": ca["glass_front"], "Y": ca["glass_front"]},
                  faces="xXyY")
    body.frustum((-cw1 - 0.005, cw1 + 0.005, rt - 0.005, ft + 0.005, zc),
                 (-cw1 + 0.03, cw1 - 0.03, rt + 0.03, ft - 0.03, zc + 0.04), plain, faces="xXyYZ")
    # wheels (outer discs textured, tread dark)
    wr = ca[f"wheel{int(rng.integers(0, 3))}"]
    for ay in spec.axle:
        for sx in (-1, 1):
            Tw = translate(sx * (W2 - 0.16), ay, spec.wheel_r) @ rot_y(sx * np.pi / 2)
            det.cylinder(spec.wheel_r, 0.2, ca["tyre"], T=Tw, segments=12, cap_rect=wr, caps="t")
    # plates, lights, grille (slightly in front of the body)
    pr = ca[f"plate{idx % max(1, city.recipe.n_cars)}"]
    pw, ph = 0.52, 0.11
    zp = z0 + 0.12

    def fy(z):   # the slanted front / rear faces of the body at height z, plus a hair outward
        return L2 - 0.12 * (z - z0) / (z1 - z0) + 0.012

    def ry(z):
        return -L2 + 0.08 * (z - z0) / (z1 - z0) - 0.012

    def front_quad(xl, xr, za, zb, rect, builder):   # xl > xr: seen from the front, +x is on the left
        builder.quad4((xl, fy(za), za), (xr, fy(za), za), (xr, fy(zb), zb), (xl, fy(zb), zb), rect)

    def rear_quad(xl, xr, za, zb, rect, builder):
        builder.quad4((xl, ry(za), za), (xr, ry(za), za), (xr, ry(zb), zb), (xl, ry(zb), zb), rect)

    front_quad(pw / 2, -pw / 2, zp, zp + ph, pr, det)
    rear_quad(-pw / 2, pw / 2, zp, zp + ph, pr, det)
    zl = z1 - 0.2
    on = moving and city.recipe.night
    lights_b = MeshBuilder()
    for sx in (-1, 1):
        xa, xb = sorted((sx * (W2 - 0.12), sx * (W2 - 0.45)))
        front_quad(xb, xa, zl, zl + 0.13, (0.0, 0.0, 1.0, 1.0) if on else ca["headlight"], lights_b if on else det)
        rear_quad(xa, xb, zl, zl + 0.13, ca["taillight"], det)
    front_quad(0.35, -0.35, zl - 0.05, zl + 0.1, ca["grille"], det)
    parts = [MeshPart(body.mesh(), paint), MeshPart(glass.mesh(), city.mats.car_glass),
             MeshPart(det.mesh(), city.mats.car_details)]
    if on:
        parts.append(MeshPart(lights_b.mesh(), city.mats.headlight))
        city.lights.append(_headlight(pose, (0.0, L2 + 0.1, zl + 0.06)))
    if city.snow and not moving:
        sb = MeshBuilder()
        sr = city.tex.props.rects["snow"]
        sb.box((-cw1 + 0.02, rt + 0.02, zc + 0.04), (cw1 - 0.02, ft - 0.02, zc + 0.1), sr, faces="xXyYZ")
        sb.box((-W2 + 0.1, fb + 0.1, z1), (W2 - 0.1, L2 - 0.2, z1 + 0.04), sr, faces="xXyYZ")
        parts.append(MeshPart(sb.mesh(), city.mats.snow_props))
    return DynamicObject(name=f"car{idx}_{shape}", kind="car", parts=parts, pose=pose)


def _headlight(pose, at) -> Light:
    """A spot light at ``at`` (3,) in car coordinates, shining forward and slightly down."""
    local = np.eye(4)
    fwd = np.array([0.0, 1.0, -0.12])
    fwd /= np.linalg.norm(fwd)
    zax = -fwd
    xax = np.array([1.0, 0.0, 0.0])
    yax = np.cross(zax, xax)
    local[:3, :3] = np.column_stack([xax, yax, zax])
    local[:3, 3] = at
    return Light("spot", pose(0.0) @ local, color=(1.0, 0.95, 0.85), intensity=20.0, range=40.0,
                 pose_fn=lambda t, P=pose, M=local: P(t) @ M)
