"""OpenGL beneath pyrender: its GLSL programs edited, their uniforms uploaded faster, and the
depth textures of the cached sun shadows (PyOpenGL only; no pyrender import).

:mod:`pipeline.silver.render` (the only module that imports pyrender) hands its renderer's
program cache to :func:`install_shader_edits` and :func:`install_uniform_cache`; the edits
change no bit of what pyrender draws except where their docstrings say so:

- :func:`gather_pcf_shader`: the sun's percentage-closer filter as four ``textureGather``
  calls instead of 36 texel fetches (the same weighted sum of the same texels);
- :func:`world_space_vertex_shader`: no per-vertex inverse of the model matrix, for nodes
  whose model and instance matrices are the identity;
- :func:`install_uniform_cache`: each program's uniform locations looked up once.

:func:`new_depth_texture`, :func:`copy_depth_texels` and :func:`read_depth_texture` make,
copy and read square depth textures of the current context (shadow maps).
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable

import numpy as np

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


def gather_pcf_shader(text: str) -> str:
    """pyrender's ``mesh.frag`` with :data:`_GATHER_PCF` for its PCF (GLSL 4.00)."""
    if "#version 330 core" not in text or not _PYRENDER_PCF.search(text):
        raise RuntimeError("pyrender's mesh.frag changed: cannot swap in the gathered PCF")
    return _PYRENDER_PCF.sub(lambda _: _GATHER_PCF, text.replace("#version 330 core", "#version 400 core", 1), 1)


# pyrender's mesh.vert inverts the model matrix M times the instance matrix inst_m for
# every vertex, for the normals. Where both are the identity (every node of a merged
# renderer: the vertices are in world coordinates) the normal matrix is the identity too,
# and dropping it changes no bit of the result (positions keep pyrender's expressions, so
# depth and rasterisation are untouched) and saves a 4x4 inverse per vertex.
_MODEL_TERMS = (
    ("mat4 N = transpose(inverse(M * inst_m));", "const mat4 N = mat4(1.0);"),
    ("frag_normal = normalize(vec3(N * vec4(normal, 0.0)));", "frag_normal = normalize(normal);"),
)


def world_space_vertex_shader(text: str) -> str:
    """pyrender's ``mesh.vert`` without the normal matrix, for nodes whose model and instance
    matrices are the identity."""
    for old, new in _MODEL_TERMS:
        if old not in text:
            raise RuntimeError("pyrender's mesh.vert changed: cannot drop its model matrix")
        text = text.replace(old, new)
    return text


def gl_major_version() -> int:
    """The major OpenGL version of the current context (0 when it does not say)."""
    from OpenGL.GL import GL_VERSION, glGetString
    raw = glGetString(GL_VERSION) or b"0"
    m = re.match(rb"\s*(\d+)", raw)
    return int(m.group(1)) if m else 0


def install_shader_edits(inner, edits: dict[str, Callable[[str], str]]) -> None:
    """Compile pyrender's shader files through ``edits`` (file name -> text -> text)."""
    cache = inner._program_cache
    original_get = cache.get_program

    def get_program(vertex_shader, fragment_shader, geometry_shader=None, defines=None):
        program = original_get(vertex_shader, fragment_shader, geometry_shader=geometry_shader, defines=defines)
        if not program._in_context() and not getattr(program, "_synthstab_edits", False):
            load = program._load

            def edited_load(fn, _load=load):
                text = _load(fn)
                edit = edits.get(os.path.basename(fn))
                return edit(text) if edit else text

            program._load = edited_load
            program._synthstab_edits = True
        return program

    cache.get_program = get_program


def install_uniform_cache(inner) -> None:
    """Each program's uniform locations looked up once, not on every ``set_uniform``
    (pyrender asks GL for the location of ~200 uniforms a frame). Values are passed as
    pyrender passes them; uniforms a program lacks are skipped, as pyrender skips them."""
    from OpenGL.GL import GL_TRUE, glGetUniformLocation, glUniform1f, glUniform1i, glUniform1ui

    cache = inner._program_cache
    original_get = cache.get_program

    def fast_set_uniform(program):
        locations: dict[tuple[int, str], int] = {}
        table = program._FUNC_MAP

        def set_uniform(name, value, unsigned=False):
            key = (program._program_id, name)
            loc = locations.get(key)
            if loc is None:
                loc = locations[key] = int(glGetUniformLocation(program._program_id, name))
            if loc == -1:
                return
            if isinstance(value, np.ndarray):
                if value.ndim == 1:
                    if unsigned or np.issubdtype(value.dtype, np.unsignedinteger):
                        table[(value.shape[0], "u")](loc, 1, value.astype(np.uint32))
                    elif np.issubdtype(value.dtype, np.integer):
                        table[(value.shape[0], "i")](loc, 1, value.astype(np.int32))
                    else:
                        table[(value.shape[0], "f")](loc, 1, value.astype(np.float32))
                elif value.shape in table:
                    table[value.shape](loc, 1, GL_TRUE, value)
            elif isinstance(value, float):
                glUniform1f(loc, value)
            elif isinstance(value, int):  # (bools too)
                (glUniform1ui if unsigned else glUniform1i)(loc, int(value))

        return set_uniform

    def get_program(vertex_shader, fragment_shader, geometry_shader=None, defines=None):
        program = original_get(vertex_shader, fragment_shader, geometry_shader=geometry_shader, defines=defines)
        if "set_uniform" not in vars(program):
            program.set_uniform = fast_set_uniform(program)
        return program

    cache.get_program = get_program


def new_depth_texture(size: int) -> int:
    """A ``size`` x ``size`` float depth texture (a shadow map's format, pyrender's call),
    complete and copyable (nearest filtering); returns its GL name."""
    from OpenGL.GL import (
        GL_DEPTH_COMPONENT,
        GL_FLOAT,
        GL_NEAREST,
        GL_TEXTURE_2D,
        GL_TEXTURE_MAG_FILTER,
        GL_TEXTURE_MIN_FILTER,
        glBindTexture,
        glGenTextures,
        glTexImage2D,
        glTexParameteri,
    )
    tex = int(glGenTextures(1))
    glBindTexture(GL_TEXTURE_2D, tex)
    glTexImage2D(GL_TEXTURE_2D, 0, GL_DEPTH_COMPONENT, size, size, 0, GL_DEPTH_COMPONENT, GL_FLOAT, None)
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST)
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST)
    glBindTexture(GL_TEXTURE_2D, 0)
    return tex


def copy_depth_texels(src: int, dst: int, rect: tuple[int, int, int, int]) -> None:
    """Copy the texels ``[x0, x1) x [y0, y1)`` of texture ``src`` into ``dst`` (same place)."""
    from OpenGL.GL import GL_TEXTURE_2D, glCopyImageSubData
    x0, y0, x1, y1 = rect
    glCopyImageSubData(src, GL_TEXTURE_2D, 0, x0, y0, 0, dst, GL_TEXTURE_2D, 0, x0, y0, 0, x1 - x0, y1 - y0, 1)


def read_depth_texture(texture: int, size: int) -> np.ndarray:
    """A square depth texture's texels, (size, size) float32 window depth, row 0 first."""
    from OpenGL.GL import GL_DEPTH_COMPONENT, GL_FLOAT, GL_TEXTURE_2D, glBindTexture, glGetTexImage
    glBindTexture(GL_TEXTURE_2D, texture)
    data = glGetTexImage(GL_TEXTURE_2D, 0, GL_DEPTH_COMPONENT, GL_FLOAT)
    glBindTexture(GL_TEXTURE_2D, 0)
    return np.frombuffer(data, np.float32).reshape(size, size).copy()
