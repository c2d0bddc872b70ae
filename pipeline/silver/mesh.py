"""Mesh-building primitives: 4x4 transforms, :class:`MeshBuilder` (boxes, frusta, cylinders,
spheres, blobs with per-vertex UVs) and the per-material merge of posed dynamic objects."""

from __future__ import annotations

import numpy as np
import trimesh

from pipeline.silver.world import Material, MeshPart, World

# --------------------------------------------------------------------------- transforms

_IDENTITY4 = np.eye(4)  # copied, not rebuilt: these run thousands of times a frame (people's joints)


def translate(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    """Translation by ``(x, y, z)``.

    Returns
    -------
    np.ndarray
        (4, 4) homogeneous matrix.
    """
    m = _IDENTITY4.copy()
    m[:3, 3] = (x, y, z)
    return m


def _plane_rotation(i: int, j: int, a: float) -> np.ndarray:
    """(4, 4) rotation by ``a`` radians turning axis ``i`` towards axis ``j``."""
    m = _IDENTITY4.copy()
    c, s = np.cos(a), np.sin(a)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def rot_x(a: float) -> np.ndarray:
    """(4, 4) rotation by ``a`` radians about x."""
    return _plane_rotation(1, 2, a)


def rot_y(a: float) -> np.ndarray:
    """(4, 4) rotation by ``a`` radians about y."""
    return _plane_rotation(2, 0, a)


def rot_z(a: float) -> np.ndarray:
    """(4, 4) rotation by ``a`` radians about z."""
    return _plane_rotation(0, 1, a)


def heading_to_yaw(dx: float, dy: float) -> float:
    """Yaw about z (radians) that turns an object's +y axis to the direction ``(dx, dy)``."""
    return float(np.arctan2(-dx, dy))


def look_along(direction) -> np.ndarray:
    """A pose whose -z axis points along ``direction`` (lights shine down their -z).

    Parameters
    ----------
    direction : array_like
        (3,) direction, any length.

    Returns
    -------
    np.ndarray
        (4, 4) rotation (no translation).
    """
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    z = -d
    ref = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.95 else np.array([0.0, 1.0, 0.0])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, :3] = np.column_stack([x, y, z])
    return m


def tile_breaks(a: float, b: float, step: float, extra=()) -> np.ndarray:
    """Cut positions of ``[a, b]`` into tiles of ``step`` (the last one shorter), plus ``extra`` cuts.

    Returns
    -------
    np.ndarray
        (K,) sorted positions from ``a`` to ``b`` inclusive (rounded to 1e-6).
    """
    pts = set(np.round(np.arange(a, b, step), 6).tolist()) | {round(b, 6)}
    pts |= {round(e, 6) for e in extra if a < e < b}
    return np.asarray(sorted(pts))


# --------------------------------------------------------------------------- builder

#: Box face -> (p0, du, dv) from corners lo/hi; du x dv points outward, dv is up on walls.
BOX_FACES = {
    "X": lambda lo, hi: ((hi[0], lo[1], lo[2]), (0, hi[1] - lo[1], 0), (0, 0, hi[2] - lo[2])),
    "x": lambda lo, hi: ((lo[0], hi[1], lo[2]), (0, lo[1] - hi[1], 0), (0, 0, hi[2] - lo[2])),
    "Y": lambda lo, hi: ((hi[0], hi[1], lo[2]), (lo[0] - hi[0], 0, 0), (0, 0, hi[2] - lo[2])),
    "y": lambda lo, hi: ((lo[0], lo[1], lo[2]), (hi[0] - lo[0], 0, 0), (0, 0, hi[2] - lo[2])),
    "Z": lambda lo, hi: ((lo[0], lo[1], hi[2]), (hi[0] - lo[0], 0, 0), (0, hi[1] - lo[1], 0)),
    "z": lambda lo, hi: ((lo[0], hi[1], lo[2]), (hi[0] - lo[0], 0, 0), (0, lo[1] - hi[1], 0)),
}


def _face_rect(rects, face: str):
    """``rects`` is one UV rect or a dict face -> rect (missing faces take the first one)."""
    return (rects.get(face) or next(iter(rects.values()))) if isinstance(rects, dict) else rects


class MeshBuilder:
    """Accumulates triangles with per-vertex UVs (unshared vertices: flat shading, exact UVs).

    A UV ``rect`` is ``(u0, v0, u1, v1)`` in [0, 1] (an atlas tile, v up); ``T`` an optional
    (4, 4) transform applied to the vertices.
    """

    def __init__(self) -> None:
        self._v: list[np.ndarray] = []
        self._f: list[np.ndarray] = []
        self._uv: list[np.ndarray] = []
        self._n = 0

    def __len__(self) -> int:
        return int(sum(len(f) for f in self._f))

    def add(self, verts, faces, uv, T: np.ndarray | None = None) -> None:
        """Append vertices (N, 3), triangles (F, 3) indexing them and UVs (N, 2)."""
        v = np.asarray(verts, np.float64).reshape(-1, 3)
        if T is not None:
            v = v @ T[:3, :3].T + T[:3, 3]
        self._v.append(v)
        self._f.append(np.asarray(faces, np.int64).reshape(-1, 3) + self._n)
        self._uv.append(np.asarray(uv, np.float64).reshape(-1, 2))
        self._n += len(v)

    def quad4(self, p0, p1, p2, p3, rect, T=None, k: int = 0, mirror: bool = False) -> None:
        """Quad with corners counter-clockwise seen from its front; ``rect`` (u0, v0, u1, v1)
        maps p0 -> (u0, v0), p1 -> (u1, v0), p2 -> (u1, v1), p3 -> (u0, v1), rolled by ``k``."""
        u0, v0, u1, v1 = rect
        uv = [(u1, v0), (u0, v0), (u0, v1), (u1, v1)] if mirror else [(u0, v0), (u1, v0), (u1, v1), (u0, v1)]
        k %= 4
        uv = uv[k:] + uv[:k]
        self.add([p0, p1, p2, p3], [[0, 1, 2], [0, 2, 3]], uv, T)

    def quad(self, p0, du, dv, rect, T=None, k: int = 0, mirror: bool = False) -> None:
        """Parallelogram from corner ``p0`` (3,) spanned by ``du`` (3,) and ``dv`` (3,)."""
        p0, du, dv = np.asarray(p0, float), np.asarray(du, float), np.asarray(dv, float)
        self.quad4(p0, p0 + du, p0 + du + dv, p0 + dv, rect, T, k, mirror)

    def box(self, lo, hi, rects, T=None, faces: str = "xXyYZ") -> None:
        """Axis-aligned box ``lo``..``hi``; ``rects`` a rect or a dict face -> rect
        (faces X/x = +x/-x, Y/y, Z top, z bottom)."""
        for f in faces:
            p0, du, dv = BOX_FACES[f](lo, hi)
            self.quad(p0, du, dv, _face_rect(rects, f), T)

    def frustum(self, bot, top, rects, T=None, faces: str = "xXyYZ") -> None:
        """A hexahedron from a bottom rectangle (x0, x1, y0, y1, z0) and a top one."""
        x0, x1, y0, y1, z0 = bot
        X0, X1, Y0, Y1, z1 = top
        b = {"00": (x0, y0, z0), "10": (x1, y0, z0), "11": (x1, y1, z0), "01": (x0, y1, z0)}
        t = {"00": (X0, Y0, z1), "10": (X1, Y0, z1), "11": (X1, Y1, z1), "01": (X0, Y1, z1)}
        quads = {"y": (b["00"], b["10"], t["10"], t["00"]), "X": (b["10"], b["11"], t["11"], t["10"]),
                 "Y": (b["11"], b["01"], t["01"], t["11"]), "x": (b["01"], b["00"], t["00"], t["01"]),
                 "Z": (t["00"], t["10"], t["11"], t["01"]), "z": (b["01"], b["11"], b["10"], b["00"])}
        for f in faces:
            self.quad4(*quads[f], _face_rect(rects, f), T)

    def cylinder(self, radius: float, height: float, rect, T=None, segments: int = 10, cap_rect=None,
                 radius_top: float | None = None, caps: str = "top") -> None:
        """Cylinder (or cone frustum) along local +z from z = 0; side UVs wrap once around.
        ``caps``: "t" (top) and / or "b" (bottom) in it close those ends with ``cap_rect``."""
        rt = radius if radius_top is None else radius_top
        a = np.linspace(0.0, 2 * np.pi, segments + 1)
        u0, v0, u1, v1 = rect
        verts, uvs, faces = [], [], []
        for i in range(segments + 1):
            c, s = np.cos(a[i]), np.sin(a[i])
            u = u0 + (u1 - u0) * i / segments
            verts += [(radius * c, radius * s, 0.0), (rt * c, rt * s, height)]
            uvs += [(u, v0), (u, v1)]
        for i in range(segments):
            j = 2 * i
            faces += [(j, j + 2, j + 3), (j, j + 3, j + 1)]
        self.add(verts, faces, uvs, T)
        cr = rect if cap_rect is None else cap_rect
        cu0, cv0, cu1, cv1 = cr
        for which in caps:
            z, r, sign = (height, rt, 1) if which == "t" else (0.0, radius, -1)
            if which not in "tb":
                continue
            ring = [(r * np.cos(x), r * np.sin(x), z) for x in a[:-1]]
            cverts = [(0.0, 0.0, z)] + ring
            cuv = [((cu0 + cu1) / 2, (cv0 + cv1) / 2)] + [
                (cu0 + (cu1 - cu0) * (0.5 + 0.5 * np.cos(x)), cv0 + (cv1 - cv0) * (0.5 + 0.5 * np.sin(x)))
                for x in a[:-1]]
            n = len(ring)
            cf = [(0, 1 + i, 1 + (i + 1) % n) if sign > 0 else (0, 1 + (i + 1) % n, 1 + i) for i in range(n)]
            self.add(cverts, cf, cuv, T)

    def sphere(self, center, radii, rect, T=None, segments: int = 10, rings: int = 7) -> None:
        """Lat-long ellipsoid; u = longitude with u = 0.5 facing +y, v = latitude (up)."""
        cx, cy, cz = center
        rx, ry, rz = radii
        u0, v0, u1, v1 = rect
        verts, uvs = [], []
        for i in range(rings + 1):
            lat = np.pi / 2 - np.pi * i / rings
            for j in range(segments + 1):
                fu = j / segments
                lon = 2 * np.pi * fu - np.pi / 2
                verts.append((cx + rx * np.cos(lat) * np.cos(lon), cy + ry * np.cos(lat) * np.sin(lon),
                              cz + rz * np.sin(lat)))
                uvs.append((u0 + (u1 - u0) * fu, v0 + (v1 - v0) * (1 - i / rings)))
        faces = []
        w = segments + 1
        for i in range(rings):
            for j in range(segments):
                a, b, c, d = i * w + j, (i + 1) * w + j, (i + 1) * w + j + 1, i * w + j + 1
                faces += [(a, b, c), (a, c, d)]
        faces = np.asarray(faces)
        verts = np.asarray(verts)
        # orient outward (test a mid-latitude face)
        f = faces[len(faces) // 2]
        n = np.cross(verts[f[1]] - verts[f[0]], verts[f[2]] - verts[f[0]])
        if np.dot(n, verts[f].mean(0) - np.asarray(center)) < 0:
            faces = faces[:, ::-1]
        self.add(verts, faces, uvs, T)

    def blob(self, rng: np.random.Generator, center, radius: float, rect, squash=(1.0, 1.0, 1.0),
             subdivisions: int = 2, bumpiness: float = 0.18, T=None) -> None:
        """A lumpy icosphere (foliage clump, trash bag); UVs are a planar projection into ``rect``."""
        ico = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
        d = np.asarray(ico.vertices)
        k = rng.normal(0, 1, (4, 3))
        ph = rng.uniform(0, 2 * np.pi, 4)
        bump = sum(np.sin(d @ k[i] * 2.0 + ph[i]) for i in range(4)) / 4.0
        v = d * (radius * (1.0 + bumpiness * bump))[:, None] * np.asarray(squash) + np.asarray(center)
        # per-face planar mapping along the face's dominant axis (no stretched streaks)
        tri = v[ico.faces]                                         # (F, 3, 3)
        n = np.abs(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
        axis = np.argmax(n, axis=1)
        rel = (tri - np.asarray(center)) / (2.0 * radius * (1 + bumpiness) * max(squash)) + 0.5
        pick = np.array([[1, 2], [0, 2], [0, 1]])[axis]            # the two other axes
        fu = np.take_along_axis(rel, pick[:, None, 0:1].repeat(3, 1), axis=2)[..., 0]
        fv = np.take_along_axis(rel, pick[:, None, 1:2].repeat(3, 1), axis=2)[..., 0]
        u0, v0, u1, v1 = rect
        uv = np.stack([u0 + (u1 - u0) * np.clip(fu, 0, 1), v0 + (v1 - v0) * np.clip(fv, 0, 1)], axis=-1)
        faces = np.arange(len(ico.faces) * 3).reshape(-1, 3)
        self.add(tri.reshape(-1, 3), faces, uv.reshape(-1, 2), T)

    def mesh(self) -> trimesh.Trimesh:
        """Everything added so far as one mesh with ``visual.uv`` (N, 2) clipped to [0, 1]."""
        v = np.concatenate(self._v) if self._v else np.zeros((0, 3))
        f = np.concatenate(self._f) if self._f else np.zeros((0, 3), np.int64)
        uv = np.concatenate(self._uv) if self._uv else np.zeros((0, 2))
        return _textured_mesh(v, f, np.clip(uv, 0.0, 1.0))


def _textured_mesh(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray) -> trimesh.Trimesh:
    m = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    m.visual = trimesh.visual.TextureVisuals(uv=uv)
    return m


# --------------------------------------------------------------------------- merging

def posed_dynamic_parts(world: World, t: float) -> list[MeshPart]:
    """All dynamic objects posed at time ``t``, merged per material (fewer draw calls).

    Vertices are transformed to world coordinates (``pose(t) @ articulated(t)[i]``); UVs are
    kept. People all share one material, so every person becomes part of one mesh; each car
    keeps its own paint material. Order is deterministic (first appearance of a material).

    Parameters
    ----------
    world : World
        Its ``dynamic`` objects are posed.
    t : float
        Time in seconds.

    Returns
    -------
    list of MeshPart
        One per distinct material (by identity), vertices (N, 3) in world coordinates, UVs
        (N, 2) (zeros for parts without UVs).
    """
    groups: dict[int, tuple[Material, list[np.ndarray], list[np.ndarray], list[np.ndarray]]] = {}
    n_vertices: dict[int, int] = {}  # vertices so far per group (a running offset, not a re-count)
    for d in world.dynamic:
        P = d.pose(t)
        local = d.articulated(t) if d.articulated is not None else [None] * len(d.parts)
        for part, L in zip(d.parts, local):
            M = P if L is None else P @ L
            v = np.asarray(part.mesh.vertices) @ M[:3, :3].T + M[:3, 3]
            key = id(part.material)
            if key not in groups:
                groups[key] = (part.material, [], [], [])
                n_vertices[key] = 0
            _, vs, fs, uvs = groups[key]
            base = n_vertices[key]
            n_vertices[key] += len(v)
            vs.append(v)
            fs.append(np.asarray(part.mesh.faces) + base)
            uv = getattr(part.mesh.visual, "uv", None)
            uvs.append(np.zeros((len(v), 2)) if uv is None else np.asarray(uv))
    return [MeshPart(_textured_mesh(np.concatenate(vs), np.concatenate(fs), np.concatenate(uvs)), mat)
            for mat, vs, fs, uvs in groups.values()]
