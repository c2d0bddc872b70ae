"""Offscreen rendering of a :class:`~.world.World` with pyrender (the project's only pyrender
import).

One :class:`Renderer` per world: static parts become pyrender meshes once (one per part;
``scene`` merges them per material, draw calls dominate), dynamic objects become nodes
whose poses are updated per frame, lights are pooled (see below), and the camera is a
pyrender ``IntrinsicsCamera`` built from the OpenCV ``K`` of :mod:`.world`.

Pixel convention. pyrender's ``IntrinsicsCamera`` puts pixel ``i``'s centre at ``i + 0.5``
(pixel edges at integers); :mod:`.world` puts centres at integers. The camera is therefore
given ``cx + 0.5, cy + 0.5``; then depth/colour pixel ``[v, u]`` is the ray through the
OpenCV pixel centre ``(u, v)`` of :func:`.world.pixel_rays`.

Depth exactness. pyrender draws into a 4x multisampled framebuffer and resolves depth with
a nearest-sample blit, so its depth at a pixel is the depth at one *sub-sample* position
(not the centre): on slanted surfaces that is off by a fraction of a pixel's footprint,
and at silhouettes it can come from the wrong surface. :meth:`Renderer.render` therefore
takes depth from a second, cheap pass with multisampling off (pyrender's segmentation
path), whose depth is the depth at the pixel centre up to the 24-bit depth buffer's
quantisation (``exact_depth=True``, the default; ``False`` returns the multisampled depth).
Depth is metres along the optical axis, 0 where nothing was hit (sky).

Sun shadows. pyrender fits the directional shadow map to the whole scene (a 200 m street
gets ~25 cm texels and a depth range of kilometres, whose bias erases the shadows of
anything lower than ~0.5 m). Here the shadow map covers a square of
``2 * shadow_extent_m`` metres centred ahead of the camera, snapped to whole texels (no
shimmering as the camera moves), with a depth range of a few hundred metres; outside it
nothing is shadowed (clamped to a border of "far"). Static parts that lie entirely below
``RECEIVER_ONLY_BELOW_M`` (roads, pavements) are left out of the shadow pass: they only
receive shadows. On the CPU rasteriser (llvmpipe) sun shadows cost ~2.5x per frame, mostly
the shadow filtering in the main pass: pass ``shadows=False`` where there is no sun
(overcast, night).

Lights. pyrender picks at most ``MAX_N_LIGHTS`` lights of each kind, and when there are
more it sorts them by distance to each *mesh node* (meaningless for merged static geometry
at the origin). Here point and spot lights go through a pool of ``max_lights`` nodes per
kind; each frame the pool takes the lamps nearest a point ``LAMP_REFERENCE_AHEAD_M`` ahead
of the camera, each dimmed smoothly to zero
between ``light_fade_m[0]`` and ``light_fade_m[1]`` metres (no popping as lamps enter or
leave the pool, as long as fewer than ``max_lights`` lie within the outer radius). Lamps
farther away show only their (emissive) bulbs. Intensities pass through unchanged
(pyrender units: a sun of 3-5 with ambient ~0.3 by day; point/spot lights fall off as
1/d^2, and street lamps of 15-40 at 5-6 m height light a street well at night with
ambient ~0.02; headlights as spots of ~40-80).
"""

from __future__ import annotations

import os
import re

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np

if not hasattr(np, "infty"):  # pyrender 0.1.45 uses np.infty (removed in numpy 2)
    np.infty = np.inf

import pyrender  # noqa: E402
import pyrender.renderer as _pyr_renderer  # noqa: E402

from pipeline.silver.mesh import posed_dynamic_parts  # noqa: E402
from pipeline.silver.world import DynamicObject, Light, Material, MeshPart, World  # noqa: E402

_MAX_LIGHTS = 16
_pyr_renderer.MAX_N_LIGHTS = max(_pyr_renderer.MAX_N_LIGHTS, _MAX_LIGHTS)
SHADOW_MAP_SIZE = int(_pyr_renderer.SHADOW_TEX_SZ)  # pyrender's (2048); one size per process
_LIVE: set[int] = set()  # open renderers (they share one EGL display)
LAMP_REFERENCE_AHEAD_M = 6.0  # lamps are ranked by distance from this far ahead of the camera
RECEIVER_ONLY_BELOW_M = 0.25  # static parts entirely below this height cast no sun shadows
_GL_FLOAT = 0x1406
_GL_CLAMP_TO_BORDER = 33069  # the border of a depth texture is 1.0 = "not in shadow"


# pyrender's PCF: the mean of 3x3 bilinearly interpolated comparisons, 36 nearest-texel
# fetches per shaded fragment and sun, most of the sun-shadow cost on llvmpipe. The same
# sum is a 4x4 texel block with separable weights (1 - f, 1, 1, f): four textureGather
# calls (GLSL 4.00) fetch exactly those 16 texels (the border "far" included).
_PYRENDER_PCF = re.compile(r"float PCF\(sampler2D depths, vec2 size, vec2 uv, float compare\)\{.*?\n\}\n", re.S)
_GATHER_PCF = """float PCF(sampler2D depths, vec2 size, vec2 uv, float compare){
    // = sum over x, y in -1..1 of texture2DShadowLerp(depths, size, uv + vec2(x, y) / size, compare) / 9
    vec2 p = uv * size + 0.5;
    vec2 f = fract(p);
    vec2 k = floor(p);  // the centroid texel of texture2DShadowLerp (offset 0)
    vec2 g = 1.0 - f;
    vec4 c;
    vec4 cmp = vec4(compare);
    float result = 0.0;
    // textureGather at (k + d) / size returns texels (k+d-1, k+d) in x and y as (x0 y1, x1 y1, x1 y0, x0 y0)
    c = vec4(greaterThan(cmp, textureGather(depths, (k + vec2(0.0, 0.0)) / size, 0)));
    result += dot(c, vec4(g.x, 1.0, g.y, g.x * g.y));
    c = vec4(greaterThan(cmp, textureGather(depths, (k + vec2(2.0, 0.0)) / size, 0)));
    result += dot(c, vec4(1.0, f.x, f.x * g.y, g.y));
    c = vec4(greaterThan(cmp, textureGather(depths, (k + vec2(0.0, 2.0)) / size, 0)));
    result += dot(c, vec4(g.x * f.y, f.y, 1.0, g.x));
    c = vec4(greaterThan(cmp, textureGather(depths, (k + vec2(2.0, 2.0)) / size, 0)));
    result += dot(c, vec4(f.y, f.x * f.y, f.x, 1.0));
    return result / 9.0;
}
"""


def _gather_pcf_shader(text: str) -> str:
    """pyrender's ``mesh.frag`` with :data:`_GATHER_PCF` for its PCF (GLSL 4.00)."""
    if "#version 330 core" not in text or not _PYRENDER_PCF.search(text):
        raise RuntimeError("pyrender's mesh.frag changed: cannot swap in the gathered PCF")
    return _PYRENDER_PCF.sub(lambda _: _GATHER_PCF, text.replace("#version 330 core", "#version 400 core", 1), 1)


def _gl_major_version() -> int:
    from OpenGL.GL import GL_VERSION, glGetString
    raw = glGetString(GL_VERSION) or b"0"
    m = re.match(rb"\s*(\d+)", raw)
    return int(m.group(1)) if m else 0


def _smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - edge0) / max(edge1 - edge0, 1e-9), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _texture(image: np.ndarray | None) -> pyrender.Texture | None:
    if image is None:
        return None
    img = np.ascontiguousarray(image[..., :3], dtype=np.uint8)
    return pyrender.Texture(source=img, source_channels="RGB",
                            sampler=pyrender.Sampler(magFilter=pyrender.constants.GLTF.LINEAR,
                                                     minFilter=pyrender.constants.GLTF.LINEAR_MIPMAP_LINEAR))


def _pyr_material(m: Material) -> pyrender.MetallicRoughnessMaterial:
    tex = _texture(m.texture)
    emissive_tex = _texture(getattr(m, "emissive_texture", None))  # lit windows at night
    alpha = float(m.base_color[3]) if len(m.base_color) > 3 else 1.0
    return pyrender.MetallicRoughnessMaterial(
        name=m.name, baseColorFactor=np.asarray(m.base_color, dtype=np.float64),
        baseColorTexture=tex, metallicFactor=float(m.metallic), roughnessFactor=float(m.roughness),
        emissiveFactor=np.asarray(m.emissive, dtype=np.float64), emissiveTexture=emissive_tex,
        alphaMode="BLEND" if alpha < 1.0 else "OPAQUE", doubleSided=False)


class _MaterialCache:
    """One pyrender material (and GPU texture) per world Material object."""

    def __init__(self):
        self._by_id: dict[int, pyrender.MetallicRoughnessMaterial] = {}

    def __call__(self, m: Material):
        key = id(m)
        if key not in self._by_id:
            self._by_id[key] = _pyr_material(m)
        return self._by_id[key]


def _pyr_mesh(part: MeshPart, materials: _MaterialCache) -> pyrender.Mesh:
    smooth = bool(part.mesh.metadata.get("smooth", False)) if part.mesh.metadata else False
    return pyrender.Mesh.from_trimesh(part.mesh, material=materials(part.material), smooth=smooth)


def _shared_material_mesh(part: MeshPart, materials: _MaterialCache) -> pyrender.Mesh:
    """``_pyr_mesh`` without pyrender's deep copy of the material: the mesh uses the cached
    material (and its GPU texture) itself. ``Mesh.from_trimesh`` copies the material, so a
    mesh rebuilt every frame (the merged people and cars) re-uploaded its textures and their
    mipmaps every frame. Same vertices, normals, UVs and material as ``from_trimesh``."""
    m = part.mesh
    smooth = bool(m.metadata.get("smooth", False)) if m.metadata else False
    material = materials(part.material)
    if smooth:
        positions, normals, indices = m.vertices.copy(), m.vertex_normals.copy(), m.faces.copy()
    else:
        positions = m.vertices[m.faces].reshape((3 * len(m.faces), 3))
        normals, indices = np.repeat(m.face_normals, 3, axis=0), None
    color_0, texcoord_0, _ = pyrender.Mesh._get_trimesh_props(m, smooth=smooth, material=material)
    return pyrender.Mesh(primitives=[pyrender.Primitive(
        positions=positions, normals=normals, texcoord_0=texcoord_0, color_0=color_0, indices=indices,
        material=material, mode=pyrender.constants.GLTF.TRIANGLES)])


def _pyr_light(light: Light):
    color = np.asarray(light.color, dtype=np.float64)
    if light.kind == "directional":
        return pyrender.DirectionalLight(color=color, intensity=float(light.intensity))
    if light.kind == "point":
        return pyrender.PointLight(color=color, intensity=float(light.intensity), range=light.range)
    if light.kind == "spot":
        return pyrender.SpotLight(color=color, intensity=float(light.intensity), range=light.range,
                                  innerConeAngle=np.deg2rad(light.inner_cone_deg),
                                  outerConeAngle=np.deg2rad(light.outer_cone_deg))
    raise ValueError(f"unknown light kind {light.kind!r}")


class Renderer:
    """Renders frames of one world. Use as a context manager (or call :meth:`close`).

    ``render(pose, t) -> (bgr uint8 (H, W, 3), depth float32 (H, W))``;
    ``render_depth(pose, t) -> depth``. ``pose`` is a 4x4 camera-to-world (OpenGL) matrix,
    ``t`` the time in seconds (dynamic objects and moving lights).
    """

    def __init__(self, world: World, K: np.ndarray, width: int, height: int, *, znear: float = 0.1,
                 zfar: float | None = None, shadows: bool = True, spot_shadows: bool = False,
                 exact_depth: bool = True, max_lights: int = _MAX_LIGHTS,
                 light_fade_m: tuple[float, float] = (16.0, 28.0), shadow_extent_m: float = 60.0,
                 merge_dynamic: bool = True, gather_shadows: bool = True, bind_lights_once: bool = True,
                 cull_unlit_lamps: bool = True):
        self.world, self.width, self.height = world, int(width), int(height)
        self.K = np.asarray(K, dtype=np.float64)
        self.exact_depth = bool(exact_depth)
        self.light_fade_m = (float(light_fade_m[0]), float(light_fade_m[1]))
        self.max_lights = int(min(max_lights, _pyr_renderer.MAX_N_LIGHTS))
        self.cull_unlit_lamps = bool(cull_unlit_lamps)
        self.scene = pyrender.Scene(bg_color=np.r_[np.asarray(world.background, float)[:3], 1.0],
                                    ambient_light=np.asarray(world.ambient, dtype=np.float64))
        materials = _MaterialCache()
        self._mesh_nodes: list[pyrender.Node] = []
        self._static_meshes: list[tuple[pyrender.Node, bool]] = []
        for part in world.static_parts:
            node = self.scene.add(_pyr_mesh(part, materials), name=part.material.name)
            self._mesh_nodes.append(node)
            self._static_meshes.append((node, bool(part.mesh.bounds[1][2] < RECEIVER_ONLY_BELOW_M)))
        # dynamic objects: either re-merged per frame and material (few draw calls: pyrender's
        # per-primitive Python overhead dominated render time), or a node per part
        self._materials = materials
        self.merge_dynamic = bool(merge_dynamic)
        self._merged_nodes: list[pyrender.Node] = []
        self._dynamic: list[tuple[DynamicObject, pyrender.Node, list[pyrender.Node]]] = []
        for obj in ([] if self.merge_dynamic else world.dynamic):
            parent = pyrender.Node(name=obj.name, matrix=np.asarray(obj.pose(0.0), dtype=np.float64))
            self.scene.add_node(parent)
            children = []
            for part in obj.parts:
                node = pyrender.Node(mesh=_pyr_mesh(part, materials), matrix=np.eye(4))
                self.scene.add_node(node, parent_node=parent)
                children.append(node)
                self._mesh_nodes.append(node)
            self._dynamic.append((obj, parent, children))
        self._seg_map = {n: 255 for n in self._mesh_nodes}
        # lights: directional ones as they are; point/spot through per-kind pools
        self._directional: list[tuple[Light, pyrender.Node]] = []
        self._lamps = {"point": [], "spot": []}
        for light in world.lights:
            if light.kind == "directional":
                node = self.scene.add(_pyr_light(light), pose=np.asarray(light.pose, float))
                self._directional.append((light, node))
            elif light.kind in self._lamps:
                self._lamps[light.kind].append(light)
            else:
                raise ValueError(f"unknown light kind {light.kind!r}")
        self._pools: dict[str, list[pyrender.Node]] = {}
        for kind, lamps in self._lamps.items():
            pool = []
            for _ in range(min(len(lamps), self.max_lights)):
                proto = Light(kind=kind, pose=np.eye(4), intensity=0.0)
                pool.append(self.scene.add(_pyr_light(proto), pose=np.eye(4)))
            self._pools[kind] = pool
        # camera
        if zfar is None:
            lo, hi = self.scene.bounds if self._mesh_nodes else (np.zeros(3), np.ones(3))
            zfar = float(max(2.0 * np.linalg.norm(np.asarray(hi) - np.asarray(lo)), 50.0))
        self.znear, self.zfar = float(znear), float(zfar)
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        cam = pyrender.IntrinsicsCamera(fx=fx, fy=fy, cx=cx + 0.5, cy=cy + 0.5, znear=self.znear,
                                        zfar=self.zfar)
        self._cam_node = self.scene.add(cam, pose=np.eye(4))
        self._flags = pyrender.RenderFlags.NONE
        if shadows and self._directional:
            self._flags |= pyrender.RenderFlags.SHADOWS_DIRECTIONAL
        if spot_shadows and self._pools.get("spot"):
            self._flags |= pyrender.RenderFlags.SHADOWS_SPOT
        self.shadow_extent_m = float(shadow_extent_m)
        self._r = pyrender.OffscreenRenderer(self.width, self.height)
        _LIVE.add(id(self))
        inner = self._r._renderer
        self.gather_shadows = bool(gather_shadows) and _gl_major_version() >= 4
        if self.gather_shadows:
            self._install_gather_pcf(inner)
        self._lighting_bound: dict[int, int] | None = {} if bind_lights_once else None
        if bind_lights_once:
            self._install_light_binding_once(inner)
        if self._flags & pyrender.RenderFlags.SHADOWS_DIRECTIONAL:
            border = pyrender.Sampler(wrapS=_GL_CLAMP_TO_BORDER, wrapT=_GL_CLAMP_TO_BORDER)
            for _, node in self._directional:
                node.light.shadow_texture = pyrender.Texture(
                    width=SHADOW_MAP_SIZE, height=SHADOW_MAP_SIZE, source_channels="D",
                    data_format=_GL_FLOAT, sampler=border)
            inner = self._r._renderer
            original = inner._get_light_cam_matrices

            def light_cam_matrices(scene, light_node, flags):
                if isinstance(light_node.light, pyrender.DirectionalLight):
                    return self._sun_matrices(scene.get_pose(light_node))
                return original(scene, light_node, flags)

            inner._get_light_cam_matrices = light_cam_matrices
            # flat ground-level parts (roads, pavements) only receive shadows: leaving them out
            # of the shadow pass saves most of its fill
            receivers = [m for m in self._static_meshes if m[1]]
            original_pass = inner._shadow_mapping_pass

            def shadow_pass(scene, light_node, flags):
                for node, _ in receivers:
                    node.mesh.is_visible = False
                try:
                    return original_pass(scene, light_node, flags)
                finally:
                    for node, _ in receivers:
                        node.mesh.is_visible = True

            inner._shadow_mapping_pass = shadow_pass


    # ------------------------------------------------------------------ pyrender hooks
    @staticmethod
    def _install_gather_pcf(inner) -> None:
        """Compile ``mesh.frag`` with the gathered PCF (same shadow values, 4 fetches not 36)."""
        cache = inner._program_cache
        original_get = cache.get_program

        def get_program(vertex_shader, fragment_shader, geometry_shader=None, defines=None):
            program = original_get(vertex_shader, fragment_shader, geometry_shader=geometry_shader, defines=defines)
            if (fragment_shader == "mesh.frag" and not program._in_context()
                    and not getattr(program, "_gather_pcf", False)):
                load = program._load
                program._load = lambda fn, _load=load: (_gather_pcf_shader(_load(fn)) if fn.endswith("mesh.frag")
                                                        else _load(fn))
                program._gather_pcf = True
            return program

        cache.get_program = get_program

    def _install_light_binding_once(self, inner) -> None:
        """Bind the lights once per shader program and forward pass, not once per primitive.

        pyrender's forward pass sets every light's uniforms (and the sun's shadow matrix) for
        each primitive; uniforms persist per program, so later primitives of the same
        program only skip the texture units the shadow maps hold (units 0..n-1, the same
        for every program since lights are bound in scene order). Per-node light sorting
        (more lights than pyrender's maximum) falls back to pyrender's binding."""
        original = inner._bind_lighting
        bound = self._lighting_bound

        def bind_lighting(scene, program, node, flags):
            key = id(program)
            if key in bound:
                inner._texture_alloc_idx += bound[key]
                return
            start = inner._texture_alloc_idx
            original(scene, program, node, flags)
            n_max = inner._compute_max_n_lights(flags)
            if (len(scene.directional_light_nodes) <= n_max[0] and len(scene.spot_light_nodes) <= n_max[1]
                    and len(scene.point_light_nodes) <= n_max[2]):
                bound[key] = inner._texture_alloc_idx - start

        inner._bind_lighting = bind_lighting

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Free the GL resources. pyrender's own ``delete`` terminates the EGL display, which
        every renderer of the process shares: that is left to the last one to close."""
        r, self._r = self._r, None
        if r is None:
            return
        _LIVE.discard(id(self))
        plat = getattr(r, "_platform", None)
        if _LIVE and plat is not None and hasattr(plat, "_egl_context"):
            from OpenGL.EGL import EGL_NO_CONTEXT, EGL_NO_SURFACE, eglDestroyContext, eglMakeCurrent
            plat.make_current()
            r._renderer.delete()
            eglMakeCurrent(plat._egl_display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT)
            eglDestroyContext(plat._egl_display, plat._egl_context)
            plat._egl_context = plat._egl_display = None
            r._renderer = r._platform = None
        else:
            r.delete()

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # best effort; prefer the context manager
        try:
            self.close()
        except Exception:
            pass

    def _sun_matrices(self, light_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """View and projection of a sun's shadow camera around the current view."""
        R = np.asarray(light_pose, float)[:3, :3]
        cam = self.scene.get_pose(self._cam_node)
        fwd = -cam[:3, 2].copy()
        fwd[2] = 0.0
        n = np.linalg.norm(fwd)
        fwd = fwd / n if n > 1e-6 else np.zeros(3)
        centre = cam[:3, 3] + fwd * (0.6 * self.shadow_extent_m)
        centre[2] = 0.0
        texel = 2.0 * self.shadow_extent_m / SHADOW_MAP_SIZE
        local = R.T @ centre                       # snap in the light's own axes
        local[:2] = np.round(local[:2] / texel) * texel
        back = 250.0
        pose = np.eye(4)
        pose[:3, :3] = R
        pose[:3, 3] = R @ local + R[:, 2] * back  # light looks down its -z
        V = np.linalg.inv(pose)
        e, far = self.shadow_extent_m, 2.0 * back
        P = np.array([[1.0 / e, 0, 0, 0], [0, 1.0 / e, 0, 0],
                      [0, 0, -2.0 / (far - 1.0), -(far + 1.0) / (far - 1.0)], [0, 0, 0, 1.0]])
        return V, P

    # ------------------------------------------------------------------ per frame
    def _update(self, pose: np.ndarray, t: float, lights: bool) -> None:
        pose = np.asarray(pose, dtype=np.float64)
        self.scene.set_pose(self._cam_node, pose)
        if self.merge_dynamic:
            self._replace_merged_dynamic(t)
        for obj, parent, children in self._dynamic:
            self.scene.set_pose(parent, np.asarray(obj.pose(t), dtype=np.float64))
            local = obj.articulated(t) if obj.articulated is not None else None
            for i, node in enumerate(children):
                self.scene.set_pose(node, np.asarray(local[i], float) if local is not None else np.eye(4))
        if not lights:
            return
        for light, node in self._directional:
            if light.pose_fn is not None:
                self.scene.set_pose(node, np.asarray(light.pose_fn(t), dtype=np.float64))
        # lamps are ranked by distance from a point a little ahead of the camera
        fwd = -pose[:3, 2].copy()
        fwd[2] = 0.0
        fwd /= max(np.linalg.norm(fwd), 1e-9)
        ref = pose[:3, 3] + LAMP_REFERENCE_AHEAD_M * fwd
        for kind, pool in self._pools.items():
            lamps = self._lamps[kind]
            if not pool:
                continue
            poses = [np.asarray(lp.pose_fn(t) if lp.pose_fn is not None else lp.pose, float) for lp in lamps]
            dist = np.array([np.linalg.norm(p[:3, 3] - ref) for p in poses])
            weight = 1.0 - _smoothstep(self.light_fade_m[0], self.light_fade_m[1], dist)
            order = np.argsort(-weight, kind="stable")[: len(pool)]
            for node, j in zip(pool, order):
                # a lamp dimmed to zero adds exactly nothing: leave it out of the scene, so the
                # shader does not loop over it (at night most of the pool is beyond the fade)
                lit = bool(weight[j] > 0.0) or not self.cull_unlit_lamps
                if lit != (node in self.scene.light_nodes):
                    (self.scene.add_node if lit else self.scene.remove_node)(node)
                if not lit:
                    continue
                lp = lamps[j]
                node.light.color = np.asarray(lp.color, dtype=np.float64)
                node.light.intensity = float(lp.intensity * weight[j])
                if kind == "spot":
                    node.light.range = lp.range
                    node.light.innerConeAngle = 0.0  # (pyrender checks inner <= outer)
                    node.light.outerConeAngle = float(np.deg2rad(lp.outer_cone_deg))
                    node.light.innerConeAngle = float(np.deg2rad(min(lp.inner_cone_deg, lp.outer_cone_deg)))
                self.scene.set_pose(node, poses[j])

    def _replace_merged_dynamic(self, t: float) -> None:
        if self._merged_nodes and getattr(self, "_merged_t", None) == t:
            return
        for node in self._merged_nodes:
            self.scene.remove_node(node)
            self._seg_map.pop(node, None)
        self._merged_nodes = [self.scene.add(_shared_material_mesh(part, self._materials), name=part.material.name)
                              for part in posed_dynamic_parts(self.world, t) if len(part.mesh.faces)]
        for node in self._merged_nodes:
            self._seg_map[node] = 255
        self._merged_t = t

    def render(self, pose: np.ndarray, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Colour (BGR uint8) and depth (float32 metres along the optical axis, 0 = sky)."""
        self._update(pose, t, lights=True)
        if self._lighting_bound is not None:
            self._lighting_bound.clear()  # light values changed: bind again in this pass
        rgb, depth = self._r.render(self.scene, flags=self._flags)
        if self.exact_depth:
            depth = self._exact_depth()
        bgr = np.ascontiguousarray(rgb[..., 2::-1])
        return bgr, np.ascontiguousarray(depth, dtype=np.float32)

    def render_depth(self, pose: np.ndarray, t: float = 0.0) -> np.ndarray:
        """Depth only (much faster): exact pixel-centre depth, float32 metres, 0 = sky."""
        self._update(pose, t, lights=False)
        return self._exact_depth()

    def _exact_depth(self) -> np.ndarray:
        # The segmentation path disables multisampling: depth is rasterised at pixel centres.
        flags = pyrender.RenderFlags.DEPTH_ONLY | pyrender.RenderFlags.SEG
        depth = self._r.render(self.scene, flags=flags, seg_node_map=self._seg_map)
        return np.ascontiguousarray(depth, dtype=np.float32)

    def _multisampled_depth(self, pose: np.ndarray, t: float = 0.0) -> np.ndarray:
        """pyrender's own depth-only path (4x multisampled, resolved by one sub-sample)."""
        self._update(pose, t, lights=False)
        return np.ascontiguousarray(self._r.render(self.scene, flags=pyrender.RenderFlags.DEPTH_ONLY),
                                    dtype=np.float32)
