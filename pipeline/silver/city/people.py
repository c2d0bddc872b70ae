"""People: sitting on benches, walking along the sidewalks (down onto the road across the
crossings) or standing at facades, next to benches or on the sidewalk. Each is articulated: 8 parts (head,
torso, 2 arms, 2 thighs, 2 shins) with ``articulated(t)`` giving one part-to-object matrix
per part (world = ``pose(t) @ articulated(t)[i]``); all share one material."""

from __future__ import annotations

import numpy as np

from pipeline.silver.city.context import City
from pipeline.silver.mesh import MeshBuilder, heading_to_yaw, rot_x, rot_y, rot_z, translate
from pipeline.silver.textures.people import SKIN
from pipeline.silver.world import DynamicObject, MeshPart


def build_people(city: City) -> None:
    """``recipe.n_people`` people, ``sitting_fraction`` of them on bench seats (as far as there
    are seats), the rest walking (55 %) or standing.

    Parameters
    ----------
    city : City
        Adds to ``dynamic`` and ``counts``.
    """
    r, rng = city.recipe, city.rng_people
    n = int(r.n_people)
    seats = [(bx, by, s, ln, k) for (bx, by, s, ln) in city.benches for k in (-1, 1)]
    order = rng.permutation(len(seats)) if seats else []
    n_sit = min(int(round(n * float(np.clip(r.sitting_fraction, 0, 1)))), len(seats))
    sitting = walking = standing = 0
    half, S, kh = city.half, city.sidewalk, city.kh
    fronts = [bld for bld in city.buildings if not bld.back_row and any(f in "xX" for f in bld.front)]
    for i in range(n):
        if i < n_sit:
            bx, by, s, ln, k = seats[int(order[i])]
            y = by + k * ln * 0.25 + float(rng.uniform(-0.1, 0.1))
            yaw = heading_to_yaw(-s, 0.0)
            P = translate(bx, y, kh) @ rot_z(yaw) @ translate(0, -0.05, 0)
            city.dynamic.append(_person(city, i, "sit", lambda t, P=P: P))
            sitting += 1
            continue
        if rng.random() < 0.55:
            s = int(rng.choice([1, -1]))
            x = s * (half + max(S * 0.62, min(S - 0.3, 1.75)) + float(rng.uniform(-0.1, 0.1)))
            d = int(rng.choice([1, -1]))
            v = float(rng.uniform(0.9, 1.6))
            y0 = float(rng.uniform(-8.0, city.length + 25.0))
            yaw = 0.0 if d > 0 else np.pi

            def pose(t, x=x, y0=y0, d=d, v=v, yaw=yaw):
                y = y0 + d * v * t
                z = 0.0 if city.in_crossing_road(y) else kh
                return translate(x, y, z) @ rot_z(yaw)

            city.dynamic.append(_person(city, i, "walk", pose, speed=v))
            walking += 1
        else:
            if city.benches and rng.random() < 0.2:   # next to a bench
                bx, by, s, ln = city.benches[int(rng.integers(0, len(city.benches)))]
                x = bx + s * 0.3
                y = by + float(rng.choice([-1, 1])) * (ln / 2 + 0.45)
            elif fronts and rng.random() < 0.75:
                bld = fronts[int(rng.integers(0, len(fronts)))]
                s = 1 if bld.lo[0] > 0 else -1
                fx = bld.lo[0] if s > 0 else bld.hi[0]
                x = fx - s * float(rng.uniform(0.35, 0.8))
                y = float(rng.uniform(bld.lo[1] + 0.5, bld.hi[1] - 0.5))
            else:
                s = int(rng.choice([1, -1]))
                x = s * (half + S * float(rng.uniform(0.4, 0.9)))
                y = float(rng.uniform(-5.0, city.length + 20.0))
            if city.in_crossing_road(y, 0.5):
                y += 8.0
            yaw = heading_to_yaw(-s, 0.0) + float(rng.normal(0, 0.8))
            P = translate(x, y, kh) @ rot_z(yaw)
            city.dynamic.append(_person(city, i, "stand", lambda t, P=P: P))
            standing += 1
    city.counts.update(people=sitting + walking + standing, sitting=sitting, walking=walking, standing=standing)


def _person(city: City, idx: int, mode: str, pose, speed: float = 1.2) -> DynamicObject:
    """A random person (size, clothes, skin) at ``pose(t)``; ``mode`` in sit / walk / stand
    picks the animation (walking at ``speed`` m/s)."""
    rng = city.rng_people
    pa = city.tex.people.rects
    s = float(rng.uniform(0.88, 1.08))
    head_r = pa[f"head{int(rng.integers(0, city.tex.n_heads))}"]
    top = pa[f"cloth{int(rng.integers(0, city.tex.n_cloth))}"]
    muted = rng.random() < 0.7   # trousers mostly in muted colours
    bottom = pa[f"cloth{int(rng.choice([0, 2, 6, 11, 5, 3]) if muted else rng.integers(0, city.tex.n_cloth))}"]
    skin = pa[f"skin{int(rng.integers(0, len(SKIN)))}"]
    shoe = pa["shoe" if rng.random() < 0.75 else "shoe_w"]
    short_sleeves = rng.random() < 0.3
    wide = float(rng.uniform(0.9, 1.15))
    # part meshes in local coordinates, pivot at the joint
    hb = MeshBuilder()
    hb.sphere((0, 0.0, 0.13 * s), (0.095 * s, 0.105 * s, 0.12 * s), head_r, segments=10, rings=7)
    hb.box((-0.04 * s, -0.04 * s, -0.02 * s), (0.04 * s, 0.04 * s, 0.04 * s), skin)
    tb = MeshBuilder()
    tb.frustum((-0.16 * s * wide, 0.16 * s * wide, -0.1 * s, 0.1 * s, 0.0),
               (-0.2 * s * wide, 0.2 * s * wide, -0.11 * s, 0.11 * s, 0.56 * s), top, faces="xXyYZz")
    tb.box((-0.16 * s * wide, -0.1 * s, -0.05 * s), (0.16 * s * wide, 0.1 * s, 0.02 * s), bottom, faces="xXyYz")
    arms = []
    for _ in (-1, 1):
        ab = MeshBuilder()
        sleeve = 0.25 if short_sleeves else 0.5
        ab.box((-0.045 * s, -0.05 * s, -sleeve * s), (0.045 * s, 0.05 * s, 0.02 * s), top, faces="xXyYZ")
        ab.box((-0.04 * s, -0.045 * s, -0.62 * s), (0.04 * s, 0.045 * s, -sleeve * s), skin, faces="xXyYz")
        arms.append(ab)
    thighs, shins = [], []
    for _ in (-1, 1):
        th = MeshBuilder()
        th.box((-0.075 * s, -0.08 * s, -0.45 * s), (0.075 * s, 0.08 * s, 0.02 * s), bottom, faces="xXyYZz")
        thighs.append(th)
        sh = MeshBuilder()
        sh.box((-0.06 * s, -0.065 * s, -0.42 * s), (0.06 * s, 0.065 * s, 0.0), bottom, faces="xXyY")
        sh.box((-0.055 * s, -0.08 * s, -0.47 * s), (0.055 * s, 0.16 * s, -0.4 * s), shoe, faces="xXyYZz")
        shins.append(sh)
    meshes = [hb, tb, arms[0], arms[1], thighs[0], thighs[1], shins[0], shins[1]]
    parts = [MeshPart(m.mesh(), city.mats.people) for m in meshes]
    hip_h = 0.92 * s
    sh_w = 0.22 * s * wide
    phase0 = float(rng.uniform(0, 2 * np.pi))
    freq = speed / (1.4 * s)                # one gait cycle per ~1.4 m
    look = float(rng.normal(0, 0.3))
    gesture = rng.random() < 0.3

    def articulated(t: float, mode=mode) -> list[np.ndarray]:
        if mode == "walk":
            ph = 2 * np.pi * freq * t + phase0
            hip = [0.42 * np.sin(ph), 0.42 * np.sin(ph + np.pi)]
            knee = [0.65 * max(0.0, np.sin(ph + 1.2)), 0.65 * max(0.0, np.sin(ph + np.pi + 1.2))]
            arm = [-0.35 * np.sin(ph), -0.35 * np.sin(ph + np.pi)]
            bob = 0.025 * s * abs(np.cos(ph))
            lean, z_hip, head_yaw = 0.05, hip_h + bob - 0.02 * s, 0.2 * np.sin(0.3 * t + look)
        elif mode == "sit":
            hip = [np.pi / 2 - 0.05, np.pi / 2 + 0.05]
            knee = [np.pi / 2, np.pi / 2 - 0.1]
            arm = [0.55, 0.5 + 0.05 * np.sin(0.7 * t + phase0)]
            lean, z_hip = -0.12, 0.47
            head_yaw = look + 0.4 * np.sin(0.25 * t + phase0)
            bob = 0.0
        else:
            sway = 0.02 * np.sin(0.8 * t + phase0)
            hip = [sway, -sway]
            knee = [0.03, 0.03]
            arm = [0.05 + sway, (0.9 + 0.3 * np.sin(2.0 * t + phase0)) if gesture else 0.05 - sway]
            lean, z_hip = 0.0, hip_h
            head_yaw = look + 0.5 * np.sin(0.3 * t + phase0)
            bob = 0.0
        torso = translate(0, 0, z_hip) @ rot_x(lean)
        head = torso @ translate(0, 0, 0.58 * s) @ rot_z(head_yaw)
        out = [head, torso]
        for k, sx in enumerate((-1, 1)):
            out.append(torso @ translate(sx * sh_w, 0, 0.52 * s) @ rot_x(arm[k]) @ rot_y(sx * 0.06))
        thigh_m = []
        for k, sx in enumerate((-1, 1)):
            m = translate(sx * 0.1 * s * wide, 0, z_hip) @ rot_x(hip[k])
            thigh_m.append(m)
            out.append(m)
        for k in range(2):
            out.append(thigh_m[k] @ translate(0, 0, -0.45 * s) @ rot_x(-knee[k]))
        return out

    return DynamicObject(name=f"person{idx}_{mode}", kind="person", parts=parts, pose=pose, articulated=articulated)
