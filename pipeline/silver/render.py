"""Offscreen rendering of a :class:`~.world.World` with pyrender (the project's only pyrender
import).

One :class:`Renderer` per world: static parts become pyrender meshes once (one per part;
``scene`` merges them per material, draw calls dominate), dynamic objects are merged per
material and re-posed per frame, lights are pooled (see below), and the camera is a
pyrender ``IntrinsicsCamera`` built from the OpenCV ``K`` of :mod:`.world`.
:class:`RenderOptions` picks pyrender's own paths instead of the faster ones below (the
tests' references); the shader edits are in :mod:`.gl_hooks`.

Pixel convention. pyrender's ``IntrinsicsCamera`` puts pixel ``i``'s centre at ``i + 0.5``
(pixel edges at integers); :mod:`.world` puts centres at integers. The camera is therefore
given ``cx + 0.5, cy + 0.5``; then depth/colour pixel ``[v, u]`` is the ray through the
OpenCV pixel centre ``(u, v)`` of :func:`.world.pixel_rays`.

Anti-aliasing and depth (``RenderOptions.msaa=False``, the default). Colour and depth come from one pass
into a single-sample framebuffer: every fragment is shaded and depth-tested at the pixel
centre, so the depth is the depth at the pixel centre up to the 24-bit depth buffer's
quantisation, and silhouettes are not anti-aliased. The colour then goes through a light
Gaussian blur of ``optics_sigma_px`` (:data:`OPTICS_SIGMA_PX`): the optics and sensor blur
of a real camera, which also softens the stair-stepped edges. On llvmpipe (Mesa's CPU
rasteriser) the pass costs about a third of the CPU time of pyrender's 4x multisampled one
(which also needed the second depth pass below). Against the multisampled image it differs
by 0.9 grey levels on average and has the same fine detail (high-pass energy within 2 %,
mean gradient within 3 %; docs/datasets.md, "Rendering").

``msaa=True`` is pyrender's path: colour from a 4x multisampled framebuffer (no blur). That
framebuffer's depth is resolved with a nearest-sample blit, i.e. the depth at one
*sub-sample* position (not the centre): on slanted surfaces it is off by a fraction of a
pixel's footprint, and at silhouettes it can come from the wrong surface. Depth therefore
comes from a second, cheap pass with multisampling off (pyrender's segmentation path), the
depth-only pass :meth:`Renderer.render_depth` takes. Depth is metres along the
optical axis, 0 where nothing was hit (sky).

Sun shadows. pyrender fits the directional shadow map to the whole scene (a 200 m street
gets ~25 cm texels and a depth range of kilometres, whose bias erases the shadows of
anything lower than ~0.5 m). Here the shadow map covers a square of
``2 * SHADOW_EXTENT_M`` metres centred ahead of the camera, snapped to whole texels (no
shimmering as the camera moves), with a depth range of a few hundred metres; outside it
nothing is shadowed (clamped to a border of "far"). Static parts that lie entirely below
``RECEIVER_ONLY_BELOW_M`` (roads, pavements) are left out of the shadow pass: they only
receive shadows. With ``cache_static_shadows`` (the default) the map moves in steps of
``SHADOW_SNAP_M`` instead of single texels (the same texel grid; the covered square lags
the camera by up to 2 m): while it stays put, the static casters' depth is kept in a
second texture and each frame only copies it back and draws the moving people and cars
over it, which gives the map a full pass over every caster would (the depth test keeps the
nearest). On llvmpipe sun shadows still cost about a third of a frame, mostly the shadow
filtering in the main pass: pass ``shadows=False`` where there is no sun (overcast, night).

Moving objects. The people and cars posed at each frame are merged per material
(:func:`posed_dynamic_parts`); with ``rewrite_dynamic`` (the default) the merged meshes are
built once and each frame only rewrites their vertex buffers. Meshes are drawn in a fixed
order (pyrender's order depended on node memory addresses for the merged static meshes, all
at the origin, so coplanar surfaces could resolve differently from one renderer to the
next): the same frame renders the same in any renderer, process or run.

Lights. pyrender picks at most ``MAX_N_LIGHTS`` lights of each kind, and when there are
more it sorts them by distance to each *mesh node* (meaningless for merged static geometry
at the origin). Here point and spot lights go through a pool of ``MAX_LIGHTS`` nodes per
kind; each frame the pool takes the lamps nearest a point ``LAMP_REFERENCE_AHEAD_M`` ahead
of the camera, each dimmed smoothly to zero
between ``light_fade_m[0]`` and ``light_fade_m[1]`` metres (no popping as lamps enter or
leave the pool, as long as fewer than ``MAX_LIGHTS`` lie within the outer radius). Lamps
farther away show only their (emissive) bulbs. Intensities pass through unchanged
(pyrender units: a sun of 3-5 with ambient ~0.3 by day; point/spot lights fall off as
1/d^2, and street lamps of 15-40 at 5-6 m height light a street well at night with
ambient ~0.02; headlights as spots of ~40-80).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import cv2
import numpy as np

if not hasattr(np, "infty"):  # pyrender 0.1.45 uses np.infty (removed in numpy 2)
    np.infty = np.inf

import pyrender  # noqa: E402
import pyrender.renderer as _pyr_renderer  # noqa: E402

import trimesh  # noqa: E402

from pipeline.silver.gl_hooks import (  # noqa: E402
    copy_depth_texels,
    gather_pcf_shader,
    gl_major_version,
    install_shader_edits,
    install_uniform_cache,
    new_depth_texture,
    read_depth_texture,
    world_space_vertex_shader,
)
from pipeline.silver.mesh import posed_dynamic_parts  # noqa: E402
from pipeline.silver.world import Light, Material, MeshPart, World  # noqa: E402

MAX_LIGHTS = 16  # lamps of each kind in the scene at once (pools; see the module docstring)
_pyr_renderer.MAX_N_LIGHTS = max(_pyr_renderer.MAX_N_LIGHTS, MAX_LIGHTS)
SHADOW_MAP_SIZE = int(_pyr_renderer.SHADOW_TEX_SZ)  # pyrender's (2048); one size per process
_LIVE: set[int] = set()  # open renderers (they share one EGL display)
LAMP_REFERENCE_AHEAD_M = 6.0  # lamps are ranked by distance from this far ahead of the camera
RECEIVER_ONLY_BELOW_M = 0.25  # static parts entirely below this height cast no sun shadows
SHADOW_SNAP_M = 4.0  # with cached static shadows the sun's shadow map moves in steps of this
SHADOW_EXTENT_M = 60.0  # the sun's shadow map covers a square of twice this, ahead of the camera
ZNEAR_M = 0.1  # the camera's near plane
_GL_FLOAT = 0x1406
_IDENTITY = np.eye(4)
OPTICS_SIGMA_PX = 0.42  # the Gaussian optics blur of single-sample renders (pixels)
_GL_CLAMP_TO_BORDER = 33069  # the border of a depth texture is 1.0 = "not in shadow"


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


@dataclass(frozen=True)
class RenderOptions:
    """How a :class:`Renderer` draws. Every default is the production path; the other values
    select pyrender's own paths, the references the tests compare the fast paths against.

    Attributes
    ----------
    msaa : pyrender's 4x multisampled colour (no optics blur) instead of the single-sample pass.
    optics_sigma_px : the optics blur (pixels); ``None``: :data:`OPTICS_SIGMA_PX`, or 0 with ``msaa``.
    light_fade_m : lamps dim from full to nothing between these distances (metres).
    gather_shadows : the sun's PCF by ``textureGather`` (:func:`.gl_hooks.gather_pcf_shader`; GL >= 4).
    bind_lights_once : bind the lights once per program and pass, not per primitive.
    cull_unlit_lamps : leave lamps dimmed to zero out of the scene.
    rewrite_dynamic : rewrite the moving objects' vertex buffers instead of rebuilding their meshes.
    cache_static_shadows : keep the static casters' sun-shadow depth between frames.
    """

    msaa: bool = False
    optics_sigma_px: float | None = None
    light_fade_m: tuple[float, float] = (16.0, 28.0)
    gather_shadows: bool = True
    bind_lights_once: bool = True
    cull_unlit_lamps: bool = True
    rewrite_dynamic: bool = True
    cache_static_shadows: bool = True


class Renderer:
    """Renders frames of one world. Use as a context manager (or call :meth:`close`).

    ``render(pose, t) -> (bgr uint8 (H, W, 3), depth float32 (H, W))``;
    ``render_depth(pose, t) -> depth``. ``pose`` is a 4x4 camera-to-world (OpenGL) matrix,
    ``t`` the time in seconds (dynamic objects and moving lights). ``shadows``: sun shadows
    (where the world has a sun); ``options``: the drawing paths (:class:`RenderOptions`).
    """

    def __init__(self, world: World, K: np.ndarray, width: int, height: int, *, shadows: bool = True,
                 options: RenderOptions = RenderOptions()):
        self.world, self.width, self.height = world, int(width), int(height)
        self.K = np.asarray(K, dtype=np.float64)
        self.options = options
        self.msaa = bool(options.msaa)
        # the blur stands in for multisampling: none on top of pyrender's 4x MSAA by default
        self.optics_sigma_px = float((0.0 if self.msaa else OPTICS_SIGMA_PX) if options.optics_sigma_px is None
                                     else options.optics_sigma_px)
        self.light_fade_m = (float(options.light_fade_m[0]), float(options.light_fade_m[1]))
        self.cull_unlit_lamps = bool(options.cull_unlit_lamps)
        self.rewrite_dynamic = bool(options.rewrite_dynamic)
        self.scene = pyrender.Scene(bg_color=np.r_[np.asarray(world.background, float)[:3], 1.0],
                                    ambient_light=np.asarray(world.ambient, dtype=np.float64))
        self._add_static_meshes()
        self._add_lights()
        self._add_camera()
        self._flags = pyrender.RenderFlags.NONE
        if shadows and self._directional:
            self._flags |= pyrender.RenderFlags.SHADOWS_DIRECTIONAL
        sun_shadows = bool(self._flags & pyrender.RenderFlags.SHADOWS_DIRECTIONAL)
        self.cache_static_shadows = bool(options.cache_static_shadows) and sun_shadows
        # the shadow map's steps (metres; None: single texels): cached static shadows need it
        # to stay put for a while
        self.shadow_snap_m: float | None = SHADOW_SNAP_M if self.cache_static_shadows else None
        self._sun_key: bytes | None = None
        self._static_shadow: dict[int, list] = {}   # id(light node) -> [texture name, key of its contents]
        self._restore_shadow: tuple[int, int, list | None] | None = None
        self._moving_footprint: dict[int, list | None] = {}  # id(light node) -> _caster_rects of the last frame
        self._dynamic_boxes: np.ndarray | None = None   # (objects, 2, 3) world boxes of the posed movers
        self._r = pyrender.OffscreenRenderer(self.width, self.height)
        _LIVE.add(id(self))
        self._install_hooks(self._r._renderer)
        if sun_shadows:
            self._install_sun_shadows(self._r._renderer)

    # ------------------------------------------------------------------ the scene
    def _add_static_meshes(self) -> None:
        """One pyrender mesh per static part; the moving objects are merged per material at
        their first frame (:meth:`_replace_merged_dynamic`: few draw calls, because pyrender's
        per-primitive Python overhead dominated render time)."""
        self._materials = _MaterialCache()
        self._static_meshes: list[tuple[pyrender.Node, bool]] = []   # (node, receives shadows only)
        for part in self.world.static_parts:
            node = self.scene.add(_pyr_mesh(part, self._materials), name=part.material.name)
            self._static_meshes.append((node, bool(part.mesh.bounds[1][2] < RECEIVER_ONLY_BELOW_M)))
        self._merged_nodes: list[pyrender.Node] = []
        self._merged_layout: list[dict] | None = None   # see _merged_dynamic_layout
        self._merged_dirty = False
        self._seg_map = {node: 255 for node, _ in self._static_meshes}
        self._static_nodes = {node for node, _ in self._static_meshes}
        self._draw_rank: dict[pyrender.Node, int] = {node: i for i, (node, _) in enumerate(self._static_meshes)}

    def _add_lights(self) -> None:
        """Directional lights as they are; point and spot lights through per-kind pools of
        at most :data:`MAX_LIGHTS` nodes (:meth:`_update` fills them per frame)."""
        self._directional: list[tuple[Light, pyrender.Node]] = []
        self._lamps: dict[str, list[Light]] = {"point": [], "spot": []}
        for light in self.world.lights:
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
            for _ in range(min(len(lamps), MAX_LIGHTS)):
                proto = Light(kind=kind, pose=np.eye(4), intensity=0.0)
                pool.append(self.scene.add(_pyr_light(proto), pose=np.eye(4)))
            self._pools[kind] = pool

    def _add_camera(self) -> None:
        """pyrender's camera from ``K`` (pixel centres at ``+ 0.5``, see the module docstring),
        its far plane twice the static scene's diagonal (at least 50 m)."""
        lo, hi = self.scene.bounds if self._static_meshes else (np.zeros(3), np.ones(3))
        self.znear = ZNEAR_M
        self.zfar = float(max(2.0 * np.linalg.norm(np.asarray(hi) - np.asarray(lo)), 50.0))
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        cam = pyrender.IntrinsicsCamera(fx=fx, fy=fy, cx=cx + 0.5, cy=cy + 0.5, znear=self.znear,
                                        zfar=self.zfar)
        self._cam_node = self.scene.add(cam, pose=np.eye(4))

    def _install_hooks(self, inner) -> None:
        """This module's fast paths in pyrender's renderer (each one's method says what it does)."""
        if not self.msaa:
            self._install_single_sample(inner)
        self.gather_shadows = bool(self.options.gather_shadows) and gl_major_version() >= 4
        # every mesh node sits at the origin (its vertices are in world coordinates), so the
        # vertex shader can skip the normal matrix
        edits: dict[str, Callable[[str], str]] = {"mesh.vert": world_space_vertex_shader}
        if self.gather_shadows:
            edits["mesh.frag"] = gather_pcf_shader
        install_shader_edits(inner, edits)
        self._lighting_bound: dict[int, int] | None = {} if self.options.bind_lights_once else None
        if self.options.bind_lights_once:
            self._install_light_binding_once(inner)
        if self.rewrite_dynamic:
            self._install_dynamic_upload(inner)
        self._install_stable_draw_order(inner)
        install_uniform_cache(inner)

    def _install_sun_shadows(self, inner) -> None:
        """The sun's shadow map: fitted around the view (:meth:`_sun_matrices`), without the
        ground-level receivers, and with the static casters' depth cached
        (``cache_static_shadows``; see the module docstring)."""
        border = pyrender.Sampler(wrapS=_GL_CLAMP_TO_BORDER, wrapT=_GL_CLAMP_TO_BORDER)
        for _, node in self._directional:
            node.light.shadow_texture = pyrender.Texture(
                width=SHADOW_MAP_SIZE, height=SHADOW_MAP_SIZE, source_channels="D",
                data_format=_GL_FLOAT, sampler=border)
        original = inner._get_light_cam_matrices

        def light_cam_matrices(scene, light_node, flags):
            if isinstance(light_node.light, pyrender.DirectionalLight):
                return self._sun_matrices(scene.get_pose(light_node))
            return original(scene, light_node, flags)

        inner._get_light_cam_matrices = light_cam_matrices
        # flat ground-level parts (roads, pavements) only receive shadows: leaving them out
        # of the shadow pass saves most of its fill
        receivers = [node for node, receiver in self._static_meshes if receiver]
        static_casters = [node for node, receiver in self._static_meshes if not receiver]
        original_pass = inner._shadow_mapping_pass

        def pass_without(scene, light_node, flags, hidden):
            for node in hidden:
                node.mesh.is_visible = False
            try:
                return original_pass(scene, light_node, flags)
            finally:
                for node in hidden:
                    node.mesh.is_visible = True

        def shadow_pass(scene, light_node, flags):
            if not (self.cache_static_shadows and isinstance(light_node.light, pyrender.DirectionalLight)):
                return pass_without(scene, light_node, flags, receivers)
            # The static casters' depth is kept in a second texture while the shadow map
            # stays put (it moves in SHADOW_SNAP_M steps): each frame restores it and
            # draws only the moving casters over it. The depth test keeps the nearest of
            # both, the depth a single pass over every caster leaves.
            # Only the texels the moving casters covered last frame are restored (their
            # boxes' footprints): the rest of the map still holds the static depth.
            V, P = self._sun_matrices(scene.get_pose(light_node))
            entry = self._static_shadow_entry(light_node)
            moving = [n for n in scene.mesh_nodes if n.mesh.is_visible and n not in self._static_nodes]
            shadow_map = light_node.light.shadow_texture._texid
            if entry[1] != self._sun_key:
                pass_without(scene, light_node, flags, receivers + moving)
                self._copy_depth(shadow_map, entry[0])
                entry[1] = self._sun_key
                stale: list | None = []  # the map holds exactly the static depth
            else:
                stale = self._moving_footprint.get(id(light_node))  # None: all of it
            self._restore_shadow = (entry[0], shadow_map, stale)
            try:
                return pass_without(scene, light_node, flags, receivers + static_casters)
            finally:
                self._restore_shadow = None
                self._moving_footprint[id(light_node)] = self._caster_rects(V, P)

        inner._shadow_mapping_pass = shadow_pass
        original_viewport = inner._configure_shadow_mapping_viewport

        def configure_shadow_mapping_viewport(light, flags):
            if self._restore_shadow is None or self._restore_shadow[2] is None:
                original_viewport(light, flags)  # (binds and clears the shadow map)
                if self._restore_shadow is not None:
                    self._copy_depth(*self._restore_shadow[:2])
                return
            from OpenGL.GL import GL_SCISSOR_TEST, glDisable, glEnable, glScissor
            static, shadow_map, stale = self._restore_shadow
            glEnable(GL_SCISSOR_TEST)  # an empty scissor box: pyrender's clear clears nothing
            glScissor(0, 0, 0, 0)
            try:
                original_viewport(light, flags)
            finally:
                glDisable(GL_SCISSOR_TEST)
            for rect in stale:
                self._copy_depth(static, shadow_map, rect)

        inner._configure_shadow_mapping_viewport = configure_shadow_mapping_viewport

    # ------------------------------------------------------------------ pyrender hooks
    def _static_shadow_entry(self, light_node) -> list:
        """[texture, key] holding the static casters' shadow depth of one sun (made once)."""
        entry = self._static_shadow.get(id(light_node))
        if entry is None:
            entry = self._static_shadow[id(light_node)] = [new_depth_texture(SHADOW_MAP_SIZE), None]
        return entry

    @staticmethod
    def _copy_depth(src: int, dst: int, rect: tuple[int, int, int, int] | None = None) -> None:
        """Copy a shadow map's texels ``[x0, x1) x [y0, y1)`` (all of them by default)."""
        copy_depth_texels(src, dst, rect or (0, 0, SHADOW_MAP_SIZE, SHADOW_MAP_SIZE))

    def _caster_rects(self, V: np.ndarray, P: np.ndarray) -> list[tuple[int, int, int, int]] | None:
        """Shadow-map texel rectangles ``(x0, y0, x1, y1)`` that hold every texel the moving
        casters posed this frame can have drawn: their boxes' footprints under the sun's
        orthographic projection, one texel wider on each side (None: not known)."""
        boxes = self._dynamic_boxes
        if boxes is None:
            return None
        if not len(boxes):
            return []
        corners = np.stack([boxes[:, [i & 1, (i >> 1) & 1, (i >> 2) & 1], [0, 1, 2]] for i in range(8)], axis=1)
        PV = P @ V
        clip = corners @ PV[:3, :3].T + PV[:3, 3]                     # orthographic: w = 1
        texel = (clip[..., :2] * 0.5 + 0.5) * SHADOW_MAP_SIZE         # (objects, 8, 2)
        lo = np.clip(np.floor(texel.min(axis=1)) - 1, 0, SHADOW_MAP_SIZE).astype(int)
        hi = np.clip(np.ceil(texel.max(axis=1)) + 1, 0, SHADOW_MAP_SIZE).astype(int)
        return [(int(a[0]), int(a[1]), int(b[0]), int(b[1])) for a, b in zip(lo, hi) if b[0] > a[0] and b[1] > a[1]]

    def _install_single_sample(self, inner) -> None:
        """Draw into a single-sample framebuffer and read it back directly.

        pyrender draws into its "multisampled" framebuffer and blits it into a plain one to
        read it. Here the multisampled framebuffer's two renderbuffers are given
        single-sample storage once they exist, and :meth:`_read_framebuffer` reads that
        framebuffer itself (no resolve blits)."""
        from OpenGL.GL import GL_DEPTH_COMPONENT24, GL_RENDERBUFFER, GL_RGBA8, glBindRenderbuffer, \
            glRenderbufferStorageMultisample

        original = inner._configure_main_framebuffer
        done: list = [None]

        def configure_main_framebuffer():
            original()
            key = (inner._main_fb_ms, inner._main_cb_ms, inner._main_db_ms, inner._main_fb_dims)
            if done[0] != key:
                w, h = inner._main_fb_dims
                for rb, fmt in ((inner._main_cb_ms, GL_RGBA8), (inner._main_db_ms, GL_DEPTH_COMPONENT24)):
                    glBindRenderbuffer(GL_RENDERBUFFER, rb)
                    glRenderbufferStorageMultisample(GL_RENDERBUFFER, 0, fmt, w, h)
                glBindRenderbuffer(GL_RENDERBUFFER, 0)
                done[0] = key

        inner._configure_main_framebuffer = configure_main_framebuffer
        inner._read_main_framebuffer = lambda scene, flags: self._read_framebuffer(inner, scene, flags)

    def _read_framebuffer(self, inner, scene, flags):
        """``pyrender``'s ``_read_main_framebuffer`` for the single-sample framebuffer: linear
        depth (0 = nothing drawn) and, unless depth only, BGR colour (not RGB)."""
        from OpenGL.GL import GL_BGRA, GL_DEPTH_COMPONENT, GL_FLOAT, GL_READ_FRAMEBUFFER, GL_UNSIGNED_BYTE, \
            glBindFramebuffer, glReadPixels

        w, h = inner._main_fb_dims
        glBindFramebuffer(GL_READ_FRAMEBUFFER, inner._main_fb_ms)
        z = np.frombuffer(glReadPixels(0, 0, w, h, GL_DEPTH_COMPONENT, GL_FLOAT), dtype=np.float32)
        z = z.reshape(h, w)[::-1]
        camera = scene.main_camera_node.camera
        n, f = float(camera.znear), float(camera.zfar)
        with np.errstate(divide="ignore"):
            # window depth z in [0, 1] -> NDC 2z - 1 -> eye depth (pyrender's formula)
            depth = (2.0 * n * f) / ((f + n) - (2.0 * z - 1.0) * (f - n))
        depth = np.where(z < 1.0, depth, np.float32(0.0)).astype(np.float32, copy=False)
        if flags & pyrender.RenderFlags.DEPTH_ONLY:
            return depth
        bgra = np.frombuffer(glReadPixels(0, 0, w, h, GL_BGRA, GL_UNSIGNED_BYTE), dtype=np.uint8)
        bgr = cv2.cvtColor(cv2.flip(bgra.reshape(h, w, 4), 0), cv2.COLOR_BGRA2BGR)
        return bgr, depth

    def _install_stable_draw_order(self, inner) -> None:
        """pyrender draws opaque meshes back to front by their node's position, then the
        transparent ones, iterating over a set of nodes: the merged static meshes all sit at
        the origin, so their order (and which of two coplanar surfaces wins the depth test)
        changed from one renderer to the next with the nodes' memory addresses, a few pixels
        of some frames. Here ties keep the order in which this renderer added the nodes."""
        rank = self._draw_rank

        def sorted_mesh_nodes(scene):
            cam = scene.get_pose(scene.main_camera_node)[:3, 3]
            poses = {n: scene.get_pose(n) for n in scene.mesh_nodes}
            if not all(
                    np.array_equal(p, _IDENTITY) and all(q.poses is None for q in n.mesh.primitives)
                    for n, p in poses.items()):
                raise RuntimeError("a mesh node is not at the origin: the world-space vertex shader cannot draw it")
            keyed = [(bool(n.mesh.is_transparent), -float(np.linalg.norm(poses[n][:3, 3] - cam)),
                      rank.get(n, len(rank)), n.name or "", n) for n in scene.mesh_nodes]
            keyed.sort(key=lambda k: k[:4])
            return [k[4] for k in keyed]

        inner._sorted_mesh_nodes = sorted_mesh_nodes

    def _install_dynamic_upload(self, inner) -> None:
        """After pyrender's context update, write the posed crowd and cars into the vertex
        buffers their meshes already have (see :meth:`_replace_merged_dynamic`)."""
        original = inner._update_context

        def update_context(scene, flags):
            original(scene, flags)
            if self._merged_dirty and self._merged_layout is not None:
                from OpenGL.GL import GL_ARRAY_BUFFER, glBindBuffer, glBufferSubData
                for node, group in zip(self._merged_nodes, self._merged_layout):
                    primitive = node.mesh.primitives[0]
                    if primitive._buffers:  # (else pyrender has just uploaded this frame's data)
                        glBindBuffer(GL_ARRAY_BUFFER, primitive._buffers[0])
                        glBufferSubData(GL_ARRAY_BUFFER, 0, group["data"].nbytes, group["data"])
                glBindBuffer(GL_ARRAY_BUFFER, 0)
                self._merged_dirty = False

        inner._update_context = update_context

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
        inner = getattr(r, "_renderer", None)
        if self._static_shadow and plat is not None:
            from OpenGL.GL import glDeleteTextures
            plat.make_current()
            glDeleteTextures([entry[0] for entry in self._static_shadow.values()])
            self._static_shadow.clear()
        if _LIVE and plat is not None and hasattr(plat, "_egl_context"):
            from OpenGL.EGL import EGL_NO_CONTEXT, EGL_NO_SURFACE, eglDestroyContext, eglMakeCurrent
            plat.make_current()
            inner.delete()
            eglMakeCurrent(plat._egl_display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT)
            eglDestroyContext(plat._egl_display, plat._egl_context)
            plat._egl_context = plat._egl_display = None
            r._renderer = r._platform = None
        else:
            r.delete()
        if inner is not None:
            # pyrender's Renderer.__del__ deletes again, in whatever context is current when
            # the collector gets to it (the hooks above put it in reference cycles): its
            # shadow framebuffer's name is not reset, so another renderer's would go
            inner.delete = lambda: None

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
        centre = cam[:3, 3] + fwd * (0.6 * SHADOW_EXTENT_M)
        centre[2] = 0.0
        texel = 2.0 * SHADOW_EXTENT_M / SHADOW_MAP_SIZE
        local = R.T @ centre                       # snap in the light's own axes
        if self.shadow_snap_m:  # whole steps of texels, and the depth range too
            step = texel * max(1.0, round(self.shadow_snap_m / texel))
            local[:2] = np.round(local[:2] / step) * step
            local[2] = np.round(local[2] / self.shadow_snap_m) * self.shadow_snap_m
        else:
            local[:2] = np.round(local[:2] / texel) * texel
        self._sun_key = R.tobytes() + local.tobytes()
        back = 250.0
        pose = np.eye(4)
        pose[:3, :3] = R
        pose[:3, 3] = R @ local + R[:, 2] * back  # light looks down its -z
        V = np.linalg.inv(pose)
        e, far = SHADOW_EXTENT_M, 2.0 * back
        P = np.array([[1.0 / e, 0, 0, 0], [0, 1.0 / e, 0, 0],
                      [0, 0, -2.0 / (far - 1.0), -(far + 1.0) / (far - 1.0)], [0, 0, 0, 1.0]])
        return V, P

    # ------------------------------------------------------------------ per frame
    def _update(self, pose: np.ndarray, t: float, lights: bool) -> None:
        pose = np.asarray(pose, dtype=np.float64)
        self.scene.set_pose(self._cam_node, pose)
        self._replace_merged_dynamic(t)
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
        """The people and cars posed at ``t``, merged per material (:func:`posed_dynamic_parts`).

        The first time they become one pyrender mesh per material. After that, with
        ``rewrite_dynamic`` (the default), the meshes stay and only their vertex data is
        recomputed (the same positions and face normals ``Mesh.from_trimesh`` would give,
        the constant texture coordinates kept) and written into their vertex buffers:
        rebuilding the meshes, re-uploading them and merging the parts through trimesh cost
        more than a tenth of a frame."""
        if self._merged_nodes and getattr(self, "_merged_t", None) == t:
            return
        if self._merged_layout is not None:
            self._pose_merged_dynamic(t)
            self._merged_t = t
            return
        self._dynamic_boxes = None  # (the meshes below are built from trimesh parts)
        for node in self._merged_nodes:
            self.scene.remove_node(node)
            self._seg_map.pop(node, None)
            self._draw_rank.pop(node, None)
        parts = [part for part in posed_dynamic_parts(self.world, t) if len(part.mesh.faces)]
        self._merged_nodes = [self.scene.add(_shared_material_mesh(part, self._materials), name=part.material.name)
                              for part in parts]
        for node in self._merged_nodes:
            self._seg_map[node] = 255
            self._draw_rank[node] = len(self._static_meshes) + len(self._draw_rank)  # after the static ones
        if self.rewrite_dynamic:
            self._merged_layout = self._merged_dynamic_layout(parts)
        self._merged_t = t

    def _merged_dynamic_layout(self, parts: list[MeshPart]) -> list[dict] | None:
        """Per merged mesh: the (object, part) pieces in :func:`posed_dynamic_parts`' order,
        their faces and the interleaved vertex data pyrender uploaded (None: not this layout)."""
        groups: dict[int, dict] = {}
        for oi, obj in enumerate(self.world.dynamic):
            for pi, part in enumerate(obj.parts):
                g = groups.setdefault(id(part.material), {"pieces": [], "local": [], "faces": [], "n": 0})
                n = len(part.mesh.vertices)
                g["pieces"].append((oi, pi, g["n"], n))
                g["local"].append(np.asarray(part.mesh.vertices, dtype=np.float64))  # (n, 3) object coordinates
                g["faces"].append(np.asarray(part.mesh.faces) + g["n"])
                g["n"] += n
        layout = [g for g in groups.values() if sum(len(f) for f in g["faces"])]
        if len(layout) != len(parts):
            return None
        for g, part, node in zip(layout, parts, self._merged_nodes):
            g["faces"] = np.concatenate(g["faces"])
            primitive = node.mesh.primitives[0]
            if (len(node.mesh.primitives) != 1 or not np.array_equal(g["faces"], part.mesh.faces)
                    or primitive.normals is None or primitive.tangents is not None or primitive.indices is not None):
                return None
            columns = [a for a in (primitive.positions, primitive.normals, primitive.texcoord_0, primitive.texcoord_1,
                                   primitive.color_0) if a is not None]   # pyrender's interleaving
            g["data"] = np.ascontiguousarray(np.hstack(columns).astype(np.float32))
            # the pieces with vertices: their first vertex and object (the movers' boxes)
            filled = [(start, oi) for oi, _, start, n in g["pieces"] if n]
            g["box_starts"] = np.array([start for start, _ in filled], dtype=np.intp)
            g["box_objects"] = np.array([oi for _, oi in filled], dtype=np.intp)
        return layout

    def _pose_merged_dynamic(self, t: float) -> None:
        posed = []
        for obj in self.world.dynamic:
            P = obj.pose(t)
            local = obj.articulated(t) if obj.articulated is not None else None
            posed.append((P, local))
        boxes = np.empty((len(posed), 2, 3))
        boxes[:, 0], boxes[:, 1] = np.inf, -np.inf
        for g in self._merged_layout:
            vertices = np.empty((g["n"], 3))
            for (oi, pi, start, n), piece in zip(g["pieces"], g["local"]):
                P, local = posed[oi]
                M = P if local is None else P @ local[pi]
                vertices[start:start + n] = piece @ M[:3, :3].T + M[:3, 3]
            if len(g["box_starts"]):  # per-piece extremes in one pass, then per object
                np.minimum.at(boxes[:, 0], g["box_objects"], np.minimum.reduceat(vertices, g["box_starts"]))
                np.maximum.at(boxes[:, 1], g["box_objects"], np.maximum.reduceat(vertices, g["box_starts"]))
            triangles = vertices[g["faces"]]
            normals, valid = trimesh.triangles.normals(triangles=triangles, crosses=trimesh.triangles.cross(triangles))
            if not valid.all():  # degenerate faces: zero normals, as trimesh's face_normals
                padded = np.zeros((len(triangles), 3))
                padded[valid] = normals
                normals = padded
            data = g["data"]
            data[:, 0:3] = triangles.reshape(-1, 3)
            data[:, 3:6] = np.repeat(normals, 3, axis=0)
        self._dynamic_boxes = boxes[np.isfinite(boxes).all(axis=(1, 2))]
        self._merged_dirty = True

    def render(self, pose: np.ndarray, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Colour (BGR uint8) and depth (float32 metres along the optical axis, 0 = sky)."""
        self._update(pose, t, lights=True)
        if self._lighting_bound is not None:
            self._lighting_bound.clear()  # light values changed: bind again in this pass
        colour, depth = self._r.render(self.scene, flags=self._flags)
        if self.msaa:
            bgr = np.ascontiguousarray(colour[..., 2::-1])  # pyrender's RGB
            depth = self._exact_depth()  # (the multisampled depth is one sub-sample's)
        else:
            bgr = colour  # single-sample: this depth is already at the pixel centres
        if self.optics_sigma_px > 0:
            bgr = cv2.GaussianBlur(bgr, (0, 0), self.optics_sigma_px, borderType=cv2.BORDER_REPLICATE)
        return bgr, np.ascontiguousarray(depth, dtype=np.float32)

    def sun_shadow_map(self) -> np.ndarray | None:
        """The first sun's shadow map as the last frame left it: (S, S) float32 window depth
        (1 = nothing), row 0 at the map's -y edge; None without sun shadows."""
        if not (self._flags & pyrender.RenderFlags.SHADOWS_DIRECTIONAL) or not self._directional:
            return None
        texture = self._directional[0][1].light.shadow_texture
        if texture is None or texture._texid is None:
            return None
        self._r._platform.make_current()
        return read_depth_texture(texture._texid, SHADOW_MAP_SIZE)

    def render_depth(self, pose: np.ndarray, t: float = 0.0) -> np.ndarray:
        """Depth only (much faster): exact pixel-centre depth, float32 metres, 0 = sky."""
        self._update(pose, t, lights=False)
        return self._exact_depth()

    def _exact_depth(self) -> np.ndarray:
        # The segmentation path disables multisampling: depth is rasterised at pixel centres.
        flags = pyrender.RenderFlags.DEPTH_ONLY | pyrender.RenderFlags.SEG
        depth = self._r.render(self.scene, flags=flags, seg_node_map=self._seg_map)
        return np.ascontiguousarray(depth, dtype=np.float32)
