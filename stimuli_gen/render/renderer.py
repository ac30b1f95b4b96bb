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
from stimuli_gen.render.shaders import (
    BT601,
    BT601_OFFSET,
    FULL_SCREEN,
    HALVE,
    INK,
    VERTEX,
    surface_shader,
    ycc_shaders,
)

__all__ = ["Camera", "Renderer", "look_at", "perspective", "shared_renderer"]

LAYOUTS = ("rgb", "i420")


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
            *ycc_shaders(r.eye), mvp=np.diag([1.0, -1.0, 1.0, 1.0]) @ r.mvp
        )
        self.luma = ctx.texture((n, n), 1)
        self.chroma = ctx.texture((n, n), 2)
        self.chroma.filter = (ctx.LINEAR, ctx.LINEAR)
        self.target = ctx.framebuffer([self.luma, self.chroma], ctx.depth_renderbuffer((n, n)))
        # glClear gives every target one colour: each plane is cleared through its own.
        self.clear_luma, self.clear_chroma = (
            ctx.framebuffer([t]) for t in (self.luma, self.chroma)
        )
        self.background = BT601 @ np.asarray(r.background) + BT601_OFFSET
        self.halved = ctx.framebuffer(
            [ctx.renderbuffer((n // 2, n // 2), 1), ctx.renderbuffer((n // 2, n // 2), 1)]
        )
        halve = ctx.program(vertex_shader=FULL_SCREEN, fragment_shader=HALVE)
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
        self.vertex_shader = VERTEX
        self.prog, self.ink_prog = self.programs(surface_shader(self.eye), INK, self.mvp)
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
            self.ctx.program(vertex_shader=VERTEX, fragment_shader=f) for f in (surface, ink)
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
