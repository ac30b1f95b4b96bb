"""Headless toon rendering on the CPU (OpenGL 3.3 through EGL on Mesa's llvmpipe).

A fixed camera and light; banded (cel) diffuse shading, a soft rim light and ink outlines
(the inverted-hull trick: the back faces of a slightly inflated copy, drawn black). Same
inputs give the same bytes: the pose is computed with numpy, the rasteriser is llvmpipe.
Needs Debian's libegl1, libgl1-mesa-dri and libegl-mesa0 (``make sysdeps``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from stimuli_gen.characters.mesh import vertex_normals

__all__ = ["Camera", "Renderer", "look_at", "perspective", "shared_renderer"]

_VERTEX = """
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
_INK = """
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
_BT601 = (
    np.array([[65.481, 128.553, 24.966], [-37.797, -74.203, 112.0], [112.0, -93.786, -18.214]])
    / 255.0
)
_BT601_OFFSET = np.array([16.0, 128.0, 128.0]) / 255.0
LAYOUTS = ("rgb", "i420")
_YCC_OUT = "layout(location = 0) out float luma;\nlayout(location = 1) out vec2 chroma;"
# A 2 × 2 block's chroma mean: one bilinear fetch at the block's centre.
_FULL_SCREEN = """
#version 330
void main() {
    gl_Position = vec4((gl_VertexID & 1) * 4 - 1, (gl_VertexID & 2) * 2 - 1, 0.0, 1.0);
}
"""
_HALVE = """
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


def _surface_shader(eye) -> str:
    """The shaded pass's fragment shader (RGB) for a camera at ``eye``."""
    return _FRAGMENT.replace("LIGHT", _glsl(LIGHT)).replace("EYE", _glsl(eye))


def _ycc_shaders(eye) -> tuple[str, str]:
    """(surface, ink) fragment shaders that write Y' and (Cb, Cr) instead of RGB."""
    surface = (
        _surface_shader(eye)
        .replace("out vec4 color;", _YCC_OUT)
        .replace(
            "    color = vec4(min(c, vec3(1.0)), 1.0);",
            f"    vec3 ycc = mat3({_glsl(_BT601.T)}) * min(c, vec3(1.0))\n"
            f"               + vec3({_glsl(_BT601_OFFSET)});\n"
            "    luma = ycc.x;\n    chroma = ycc.yz;",
        )
    )
    y, cb, cr = _BT601 @ np.array([0.08, 0.07, 0.09]) + _BT601_OFFSET
    ink = (
        f"#version 330\n{_YCC_OUT}\n"
        f"void main() {{ luma = {y:.9g}; chroma = vec2({cb:.9g}, {cr:.9g}); }}\n"
    )
    assert "luma = ycc.x" in surface
    return surface, ink


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    f = 1.0 / np.tan(np.radians(fov_y_deg) / 2)
    return np.array(
        [
            [f / aspect, 0, 0, 0],
            [0, f, 0, 0],
            [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
            [0, 0, -1, 0],
        ]
    )


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    f = target - eye
    f = f / np.linalg.norm(f)
    s = np.cross(f, up)
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


class Camera:
    """The fixed study camera: a pinhole looking at the head from the front.

    Projection needs no GL context, so landmarks of many poses are cheap (CED-2D).
    """

    def __init__(
        self, size: int = 512, eye=(0.0, 0.15, 6.2), target=(0.0, 0.0, 0.0), fov: float = 30.0
    ):
        self.size, self.fov = size, float(fov)
        self.eye = np.asarray(eye, dtype=np.float64)
        self.target = np.asarray(target, dtype=np.float64)
        self.view = look_at(self.eye, self.target, np.array([0.0, 1.0, 0.0]))
        self.proj = perspective(fov, 1.0, 0.5, 50.0)
        self.mvp = self.proj @ self.view

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (x right, y down) of world points (N × 3, or B × N × 3)."""
        pts = np.asarray(points, dtype=np.float64)
        p = pts @ self.mvp[:3, :3].T + self.mvp[:3, 3]
        w = pts @ self.mvp[3, :3] + self.mvp[3, 3]
        ndc = p[..., :2] / w[..., None]
        return np.stack(
            [(ndc[..., 0] + 1) / 2 * self.size, (1 - ndc[..., 1]) / 2 * self.size], axis=-1
        )


def _uniform(prog: Any, name: str) -> Any:
    # A program's member by name (moderngl types it as any of uniform, block, attribute).
    return prog[name]


@dataclass
class _Buffers:
    """One mesh's GL objects: a vertex buffer rewritten per frame, the index buffer and a
    vertex array per pass."""

    faces: np.ndarray
    n_vertices: int
    visible: Any  # a Visibility, or None
    vbo: Any  # moderngl objects, from here down
    ibo: Any
    surface: Any  # vertex array of the shaded pass
    ink: Any  # vertex array of the outline pass
    n_surface: int  # indices of each pass in the index buffer
    n_ink: int
    ycc: tuple = ()  # the two passes' vertex arrays for I420, made when needed

    def release(self) -> None:
        for obj in (self.surface, self.ink, *self.ycc, self.vbo, self.ibo):
            obj.release()


def _pass_arrays(ctx, surface, ink, vbo, ibo) -> tuple:
    """The vertex arrays of the shaded and the outline pass over one mesh's buffers (the
    outline reads positions and normals only)."""
    return (
        ctx.vertex_array(
            surface, [(vbo, "3f 3f 3f", "in_pos", "in_normal", "in_color")], index_buffer=ibo
        ),
        ctx.vertex_array(ink, [(vbo, "3f 3f 12x", "in_pos", "in_normal")], index_buffer=ibo),
    )


class _I420Passes:
    """A renderer's I420 drawing: Y' and (Cb, Cr) targets at full size, drawn upside down
    (the projection's y negated) so that GL's bottom-first rows read top first, then the
    chroma halved by one bilinear fetch per 2 × 2 block. Each plane is read straight into
    the frame: no copy, no conversion in ffmpeg."""

    def __init__(self, r: Renderer):
        ctx, n = r.ctx, r.size
        self.surface, self.ink = r.programs(
            *_ycc_shaders(r.eye), mvp=np.diag([1.0, -1.0, 1.0, 1.0]) @ r.mvp
        )
        self.luma = ctx.texture((n, n), 1)
        self.chroma = ctx.texture((n, n), 2)
        self.chroma.filter = (ctx.LINEAR, ctx.LINEAR)
        self.target = ctx.framebuffer([self.luma, self.chroma], ctx.depth_renderbuffer((n, n)))
        # glClear gives every target one colour: each plane is cleared through its own.
        self.clear_luma, self.clear_chroma = (
            ctx.framebuffer([t]) for t in (self.luma, self.chroma)
        )
        self.background = _BT601 @ np.asarray(r.background) + _BT601_OFFSET
        self.halved = ctx.framebuffer(
            [ctx.renderbuffer((n // 2, n // 2), 1), ctx.renderbuffer((n // 2, n // 2), 1)]
        )
        halve = ctx.program(vertex_shader=_FULL_SCREEN, fragment_shader=_HALVE)
        _uniform(halve, "two_over_size").value = 2.0 / n
        self.halve = ctx.vertex_array(halve, [])

    def draw(self, r: Renderer, b: _Buffers, out: np.ndarray) -> None:
        """Draw ``b``'s mesh (its vertex buffer written) into ``out``, (n · 3/2) × n."""
        ctx, n = r.ctx, r.size
        if not b.ycc:
            b.ycc = _pass_arrays(ctx, self.surface, self.ink, b.vbo, b.ibo)
        self.target.clear(depth=1.0)
        y, cb, cr = self.background
        self.clear_luma.clear(y, 0.0, 0.0, 1.0)
        self.clear_chroma.clear(cb, cr, 0.0, 1.0)
        self.target.use()
        ctx.enable(ctx.DEPTH_TEST | ctx.CULL_FACE)
        # Mirrored, so each pass's front faces wind the other way.
        ctx.front_face = "cw"
        b.ycc[0].render(vertices=b.n_surface)
        ctx.front_face = "ccw"
        b.ycc[1].render(vertices=b.n_ink, first=b.n_surface)
        ctx.disable(ctx.DEPTH_TEST | ctx.CULL_FACE)
        self.chroma.use(0)
        self.halved.use()
        self.halve.render(vertices=3)
        flat = out.reshape(-1)
        self.target.read_into(flat, components=1, attachment=0)
        self.halved.read_into(flat, components=1, attachment=0, write_offset=n * n)
        self.halved.read_into(flat, components=1, attachment=1, write_offset=n * n * 5 // 4)


class Renderer:
    """One GL context and framebuffer; ``render`` returns H × W × 3 uint8 (top row first).

    ``samples`` is the MSAA factor: 4 for stills; 0 halves the cost (for long clips, where
    H.264 softens the edges anyway).

    >>> from stimuli_gen.characters.mesh import ellipsoid
    >>> img = Renderer(64).render_mesh(ellipsoid((0, 0, 0), (1, 1, 1)))  # doctest: +SKIP
    """

    def __init__(
        self,
        size: int = 512,
        samples: int = 4,
        eye=(0.0, 0.15, 6.2),
        target=(0.0, 0.0, 0.0),
        fov: float = 30.0,
        background=(0.93, 0.93, 0.90),
        outline: float = 0.018,
    ):
        import moderngl

        self.size, self.background, self.outline = size, tuple(background), outline
        self.camera = Camera(size, eye, target, fov)
        self.eye, self.mvp = self.camera.eye, self.camera.mvp
        self.samples = samples
        # (moderngl's stub types backend as a dict; it is the name, as its docs say.)
        self.ctx = moderngl.create_standalone_context(backend="egl")  # type: ignore[arg-type]
        self.vertex_shader = _VERTEX
        self.prog, self.ink_prog = self.programs(_surface_shader(self.eye), _INK, self.mvp)
        self.msaa = self.ctx.framebuffer(
            color_attachments=[self.ctx.renderbuffer((size, size), 4, samples=samples)],
            depth_attachment=self.ctx.depth_renderbuffer((size, size), samples=samples),
        )
        self.resolved = self.ctx.framebuffer(
            color_attachments=[self.ctx.renderbuffer((size, size), 4)]
        )
        self._cached: _Buffers | None = None
        self._i420: _I420Passes | None = None  # made on the first I420 frame
        # One readback buffer for every frame: RGBA is read without conversion, and a new
        # 1 MB buffer per frame would cost more in page faults than the read itself.
        self._rgba = np.empty((size, size, 4), dtype=np.uint8)

    def programs(self, surface: str, ink: str, mvp: np.ndarray) -> tuple:
        """The (shaded, outline) programs of two fragment shaders, with this renderer's
        projection (``mvp``) and outline."""
        progs = tuple(
            self.ctx.program(vertex_shader=_VERTEX, fragment_shader=f) for f in (surface, ink)
        )
        for prog in progs:
            _uniform(prog, "mvp").write(mvp.T.astype("f4").tobytes())
        _uniform(progs[0], "inflate").value = 0.0
        _uniform(progs[1], "inflate").value = self.outline
        return progs

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (x right, y down) of world points, as the camera sees them."""
        return self.camera.project(points)

    def _buffers(self, n_vertices: int, faces: np.ndarray, visible=None) -> _Buffers:
        """GPU buffers for a mesh, kept while the same faces array is drawn (one clip's
        frames; it must not change in place): one index buffer holding the surface pass's
        triangles, then the ink pass's."""
        if visible is not None and not visible.matches(self.camera, len(faces)):
            visible = None  # computed for another camera: draw everything
        b = self._cached
        if (
            b is not None
            and b.faces is faces
            and b.n_vertices == n_vertices
            and b.visible is visible
        ):
            return b
        if b is not None:
            b.release()
        surface, ink = (
            (faces, faces) if visible is None else (faces[visible.surface], faces[visible.ink])
        )
        vbo = self.ctx.buffer(reserve=n_vertices * 9 * 4, dynamic=True)
        ibo = self.ctx.buffer(
            np.ascontiguousarray(np.concatenate([surface, ink]), dtype="u4").tobytes()
        )
        vao, ink_vao = _pass_arrays(self.ctx, self.prog, self.ink_prog, vbo, ibo)
        self._cached = _Buffers(
            faces, n_vertices, visible, vbo, ibo, vao, ink_vao, 3 * len(surface), 3 * len(ink)
        )
        return self._cached

    def render(
        self,
        positions: np.ndarray,
        colors: np.ndarray,
        faces: np.ndarray,
        normals: np.ndarray | None = None,
        visible=None,
        out: np.ndarray | None = None,
        layout: str = "rgb",
    ) -> np.ndarray:
        """The size × size × 3 image (uint8, top row first), written into ``out`` when given
        (a clip's frames can then share one array).

        ``layout="i420"`` gives the frame as the H.264 encoder reads it instead: planar
        Y'CbCr 4:2:0, an (size · 3/2) × size array of the Y' rows, then Cb and Cr at half
        size, each the mean of a 2 × 2 block (as swscale, which takes the mean of two
        across and filters down).

        ``visible`` (a :class:`stimuli_gen.characters.visibility.Visibility`) limits each pass to
        the triangles this camera can see; normals still come from every face. A renderer
        made later in the process does not disturb this one: each call makes this
        renderer's GL context current."""
        n = self.size
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, not {layout!r}")
        if layout == "i420" and (n % 2 or self.samples):
            raise ValueError(
                f"an I420 frame needs an even size and no MSAA, not {n} with {self.samples} samples"
            )
        with self.ctx:
            b = self._buffers(len(positions), faces, visible)
            visible = b.visible  # None when computed for another camera
            if normals is None:
                normals = vertex_normals(
                    positions, faces, None if visible is None else visible.vertices(faces)
                )
            b.vbo.write(np.concatenate([positions, normals, colors], axis=1, dtype="f4"))
            if layout == "i420":
                if out is None:
                    out = np.empty((n * 3 // 2, n), dtype=np.uint8)
                elif (
                    out.shape != (n * 3 // 2, n)
                    or out.dtype != np.uint8
                    or not out.flags.c_contiguous
                ):
                    raise ValueError(
                        f"an I420 frame is read into a contiguous "
                        f"{n * 3 // 2} x {n} uint8 array, not {out.shape}"
                    )
                if self._i420 is None:
                    self._i420 = _I420Passes(self)
                self._i420.draw(self, b, out)
                return out
            self.msaa.use()
            red, green, blue = self.background
            self.ctx.clear(red, green, blue, 1.0)
            self.ctx.enable(self.ctx.DEPTH_TEST | self.ctx.CULL_FACE)
            # The surface first, then the inflated hull's back faces: where the surface is in
            # front, the depth test rejects the ink early (without MSAA a third faster than
            # ink first, and the same image).
            self.ctx.front_face = "ccw"
            b.surface.render(vertices=b.n_surface)
            self.ctx.front_face = "cw"
            b.ink.render(vertices=b.n_ink, first=b.n_surface)
            target = self.msaa
            if self.samples:
                self.ctx.copy_framebuffer(self.resolved, self.msaa)
                target = self.resolved
            target.read_into(self._rgba, components=4)
        if out is None:
            out = np.empty((n, n, 3), dtype=np.uint8)
        flipped = self._rgba[::-1]
        if out.flags.c_contiguous:
            # Channel by channel: six times faster than one copy of the 3-of-4-byte view.
            rows = out.reshape(n, 3 * n)
            for c in range(3):
                rows[:, c::3] = flipped[:, :, c]
        else:
            np.copyto(out, flipped[:, :, :3])
        return out

    def render_mesh(self, mesh, target_weights=None, joint_angles=None) -> np.ndarray:
        return self.render(mesh.pose(target_weights, joint_angles), mesh.colors, mesh.faces)


def shared_renderer(size: int, samples: int = 4) -> Renderer:
    """This process's renderer of that size and MSAA, made once (a worker keeps its GL
    context between jobs instead of making one per clip)."""
    from emostudy.cache import per_process

    return per_process(("renderer", size, samples), lambda: Renderer(size, samples=samples))
