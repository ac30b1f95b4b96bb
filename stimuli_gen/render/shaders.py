"""The renderer's GLSL: the toon surface (banded diffuse, a soft rim), the ink hull, and the
I420 variants that write Y' and (Cb, Cr) for the encoder. Light, eye and colour matrix are
folded into the programs' source as constants (see the comments)."""

from __future__ import annotations

import numpy as np

__all__ = [
    "VERTEX",
    "INK",
    "LIGHT",
    "BT601",
    "BT601_OFFSET",
    "FULL_SCREEN",
    "HALVE",
    "surface_shader",
    "ycc_shaders",
]

VERTEX = """
#version 330
uniform mat4 mvp;
uniform float inflate;
in vec3 in_pos;
in vec3 in_normal;
in vec3 in_color;
out vec3 v_normal;
out vec3 v_color;
out vec3 v_world;
void main() {
    vec3 p = in_pos + inflate * in_normal;
    v_normal = in_normal;
    v_color = in_color;
    v_world = p;
    gl_Position = mvp * vec4(p, 1.0);
}
"""

# The outline pass has a program of its own: with a uniform branch in the shaded program,
# llvmpipe paid for the shading in the ink pass too (the same pixels, 0.3 ms more per frame).
INK = """
#version 330
out vec4 color;
void main() { color = vec4(0.08, 0.07, 0.09, 1.0); }
"""

# The light and the eye are constants of the program, not uniforms, and the rim's cube a
# product, not pow: llvmpipe then takes a quarter less for the shaded pass (4.5 against
# 5.9 ms per 512² frame; docs/benchmarks.md). Folded constants give the same pixels as the
# uniforms; the product moved 1 pixel by 1 level in 336 test frames.
LIGHT = (0.45, 0.6, 0.9)
_FRAGMENT = """
#version 330
in vec3 v_normal;
in vec3 v_color;
in vec3 v_world;
out vec4 color;
void main() {
    vec3 n = normalize(v_normal);
    float d = max(dot(n, normalize(vec3(LIGHT))), 0.0);
    // Three bands: shadow, mid, lit (a cel look that reads at a glance).
    float band = d > 0.65 ? 1.0 : (d > 0.25 ? 0.78 : 0.56);
    vec3 view = normalize(vec3(EYE) - v_world);
    float r = 1.0 - max(dot(n, view), 0.0);
    float rim = r * r * r;
    vec3 c = v_color * band + 0.10 * smoothstep(0.55, 0.75, rim);
    color = vec4(min(c, vec3(1.0)), 1.0);
}
"""


# Clips go to the encoder as planar Y'CbCr 4:2:0 (I420), so that ffmpeg need not convert
# RGB: BT.601 studio range (Y' 16-235, Cb Cr 16-240), the matrix swscale applies to RGB
# by default. The surface and ink shaders write Y' to one target and (Cb, Cr) to another;
# the matrix and the ink's colour are constants of the program (as uniforms they cost
# llvmpipe 1.6 ms per 512² frame).
BT601 = (
    np.array([[65.481, 128.553, 24.966], [-37.797, -74.203, 112.0], [112.0, -93.786, -18.214]])
    / 255.0
)
BT601_OFFSET = np.array([16.0, 128.0, 128.0]) / 255.0
_YCC_OUT = "layout(location = 0) out float luma;\nlayout(location = 1) out vec2 chroma;"
# A 2 × 2 block's chroma mean: one bilinear fetch at the block's centre.
FULL_SCREEN = """
#version 330
void main() {
    gl_Position = vec4((gl_VertexID & 1) * 4 - 1, (gl_VertexID & 2) * 2 - 1, 0.0, 1.0);
}
"""
HALVE = """
#version 330
uniform sampler2D chroma_full;
uniform float two_over_size;
layout(location = 0) out float cb;
layout(location = 1) out float cr;
void main() {
    vec2 c = texture(chroma_full, gl_FragCoord.xy * two_over_size).rg;
    cb = c.r;
    cr = c.g;
}
"""


def _glsl(v) -> str:
    return ", ".join(f"{float(x):.9g}" for x in np.ravel(v))


def surface_shader(eye) -> str:
    """The shaded pass's fragment shader (RGB) for a camera at ``eye``."""
    return _FRAGMENT.replace("LIGHT", _glsl(LIGHT)).replace("EYE", _glsl(eye))


def ycc_shaders(eye) -> tuple[str, str]:
    """(surface, ink) fragment shaders that write Y' and (Cb, Cr) instead of RGB."""
    surface = (
        surface_shader(eye)
        .replace("out vec4 color;", _YCC_OUT)
        .replace(
            "    color = vec4(min(c, vec3(1.0)), 1.0);",
            f"    vec3 ycc = mat3({_glsl(BT601.T)}) * min(c, vec3(1.0))\n"
            f"               + vec3({_glsl(BT601_OFFSET)});\n"
            "    luma = ycc.x;\n    chroma = ycc.yz;",
        )
    )
    y, cb, cr = BT601 @ np.array([0.08, 0.07, 0.09]) + BT601_OFFSET
    ink = (
        f"#version 330\n{_YCC_OUT}\n"
        f"void main() {{ luma = {y:.9g}; chroma = vec2({cb:.9g}, {cr:.9g}); }}\n"
    )
    assert "luma = ycc.x" in surface
    return surface, ink
