"""A stylized head built from parameters, with the morph targets and joints faces need.

Every character is this builder with its own proportions, colours and hair or headwear
(``FaceParams``). The mesh carries one vocabulary of *shapes*: morph targets such as
``smile_L`` or ``browInnerUp_R`` and joints ``jaw``, ``lidUpper_L`` … A character's rig
(``rig.py``) maps its own controllers onto these shapes. Side ``_L`` is the character's
left, which the camera sees on the right (+x).

The face is 2.5-D where that reads best from the fixed frontal camera: brows, lids, lips and
the mouth opening are parts laid on the skin, and the opening grows as the jaw drops.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stimuli_gen.characters.mesh import Joint, Mesh, ellipsoid, merge

__all__ = ["FaceParams", "build_face", "SHAPES", "JOINTS"]

SIDES = ("L", "R")
SHAPES = tuple(
    [
        f"{s}_{side}"
        for s in (
            "browInnerUp",
            "browOuterUp",
            "browDown",
            "cheekRaise",
            "noseSneer",
            "smile",
            "frown",
            "stretch",
            "upperLipUp",
            "lowerLipDown",
        )
        for side in SIDES
    ]
    + ["pucker", "funnel", "press", "mouthOpen"]
)
JOINTS = (
    "jaw",
    "lidUpper_L",
    "lidUpper_R",
    "lidLower_L",
    "lidLower_R",
    "eyeYaw_L",
    "eyeYaw_R",
    "eyePitch_L",
    "eyePitch_R",
    "headPitch",
    "headYaw",
    "headRoll",
)


@dataclass(frozen=True)
class FaceParams:
    head: tuple[float, float, float] = (1.0, 1.15, 0.95)  # ellipsoid radii
    jaw_width: float = 0.85  # lower face narrowing (1 = none)
    skin: tuple[float, float, float] = (0.96, 0.80, 0.68)
    hair: tuple[float, float, float] = (0.35, 0.20, 0.12)
    iris: tuple[float, float, float] = (0.20, 0.45, 0.75)
    lips: tuple[float, float, float] = (0.80, 0.40, 0.42)
    brow_color: tuple[float, float, float] = (0.28, 0.17, 0.10)
    eye_radius: float = 0.24
    eye_spacing: float = 0.36  # half distance between eye centres
    eye_height: float = 0.12
    brow_thickness: float = 0.05
    nose: tuple[float, float, float] = (0.10, 0.13, 0.12)
    mouth_width: float = 0.30  # half width
    mouth_height: float = -0.45  # y of the lip line
    hair_style: str = "bob"  # bob | bun | short | beanie
    extras: dict = field(default_factory=dict)


def _surface_z(p: FaceParams, x: float, y: float) -> float:
    rx, ry, rz = p.head
    t = 1 - (x / rx) ** 2 - (y / ry) ** 2
    return rz * np.sqrt(max(t, 0.0))


def _head_shape(p: FaceParams):
    def shape(d: np.ndarray) -> np.ndarray:
        # Narrow the lower face towards the chin (a stylized jaw line).
        low = np.clip(-d[:, 1], 0, 1)
        return 1 - (1 - p.jaw_width) * low**1.5 * (np.abs(d[:, 0]) + 0.2)

    return shape


def _eye_colors(p: FaceParams):
    def color(d: np.ndarray) -> np.ndarray:
        c = d[:, 2]  # how far a point of the eyeball faces forward
        out = np.tile([0.98, 0.98, 0.98], (len(d), 1))
        out[c > 0.86] = p.iris
        out[c > 0.955] = (0.05, 0.05, 0.07)
        out[(c > 0.985) & (d[:, 1] > 0.0)] = (1.0, 1.0, 1.0)  # a catch light
        return out

    return color


def _front(min_z: float):
    """Keep the directions facing the camera more than ``min_z`` (the rest is never seen:
    behind the silhouette even with the head turned 20°)."""
    return lambda d: d[:, 2] > min_z


def _gauss(pos: np.ndarray, center, sigma) -> np.ndarray:
    d = (pos - np.asarray(center)) / np.asarray(sigma)
    return np.exp(-0.5 * np.sum(d * d, axis=1))


def build_face(p: FaceParams) -> Mesh:
    """The head mesh with the shapes of :data:`SHAPES` and joints of :data:`JOINTS`."""
    rx, ry, rz = p.head
    parts: dict[str, Mesh] = {}
    parts["skin"] = ellipsoid(
        (0, 0, 0), p.head, 72, 54, p.skin, shape=_head_shape(p), keep=_front(-0.45)
    )
    er = p.eye_radius
    ez = {}
    for side, sx in (("L", 1), ("R", -1)):
        cx, cy = sx * p.eye_spacing, p.eye_height
        cz = _surface_z(p, cx, cy) - 0.45 * er
        ez[side] = np.array([cx, cy, cz])
        parts[f"eye_{side}"] = ellipsoid(
            ez[side], (er, er, er), 40, 28, _eye_colors(p), keep=_front(-0.6)
        )
        # Lids: caps of a slightly larger sphere; rotating them about the eye's centre
        # closes or opens the eye.
        parts[f"lidUpper_{side}"] = ellipsoid(
            ez[side], (er * 1.07,) * 3, 40, 14, p.skin, v_range=(0.0, np.radians(62))
        )
        parts[f"lidLower_{side}"] = ellipsoid(
            ez[side], (er * 1.05,) * 3, 40, 8, p.skin, v_range=(np.radians(140), np.pi)
        )
        by = cy + er * 1.25
        parts[f"brow_{side}"] = ellipsoid(
            (cx, by, _surface_z(p, cx, by) + 0.01),
            (er * 1.05, p.brow_thickness, 0.05),
            24,
            10,
            p.brow_color,
        )
        parts[f"ear_{side}"] = ellipsoid(
            (sx * rx * 0.97, -0.02, -0.1), (0.1, 0.2, 0.14), 16, 10, tuple(np.array(p.skin) * 0.95)
        )
    ny = p.eye_height - er * 1.2
    parts["nose"] = ellipsoid(
        (0, ny, _surface_z(p, 0, ny) + 0.02), p.nose, 24, 16, tuple(np.array(p.skin) * 0.97)
    )
    my, mw = p.mouth_height, p.mouth_width
    mz = _surface_z(p, 0, my)
    parts["mouthInside"] = ellipsoid(
        (0, my, mz + 0.005), (mw * 0.92, 0.03, 0.01), 32, 10, (0.35, 0.08, 0.1)
    )
    parts["teeth"] = ellipsoid(
        (0, my + 0.01, mz + 0.012), (mw * 0.72, 0.035, 0.01), 32, 8, (0.98, 0.98, 0.95)
    )
    parts["lipUpper"] = ellipsoid((0, my + 0.035, mz + 0.02), (mw, 0.04, 0.05), 36, 12, p.lips)
    parts["lipLower"] = ellipsoid(
        (0, my - 0.04, mz + 0.015), (mw * 0.9, 0.045, 0.05), 36, 12, p.lips
    )
    _add_hair(parts, p)
    mesh = merge(parts)
    _add_shapes(mesh, p, ez)
    return mesh


def _add_hair(parts: dict[str, Mesh], p: FaceParams) -> None:
    rx, ry, rz = p.head
    grow = 1.06
    if p.hair_style == "beanie":
        parts["hat"] = ellipsoid(
            (0, 0.1, -0.02),
            (rx * grow, ry * grow, rz * grow),
            64,
            30,
            p.hair,
            v_range=(0, np.radians(56)),
        )
        parts["brim"] = ellipsoid(
            (0, ry * 0.58, -0.02),
            (rx * 0.98, 0.09, rz * 0.93),
            64,
            8,
            tuple(np.array(p.hair) * 0.8),
        )
        parts["pompom"] = ellipsoid(
            (0, ry * 1.13, -0.05),
            (0.2, 0.18, 0.2),
            20,
            14,
            tuple(np.minimum(np.array(p.hair) * 1.4, 1)),
        )
        return
    reach = {"bob": 118, "bun": 72, "short": 64}[p.hair_style]
    parts["hair"] = ellipsoid(
        (0, 0.04, -0.05),
        (rx * grow, ry * grow, rz * grow),
        64,
        36,
        p.hair,
        v_range=(0, np.radians(reach)),
        shape=_fringe(p.hair_style),
        keep=_front(-0.65),
    )
    if p.hair_style == "bun":
        parts["bun"] = ellipsoid((0, ry * 1.08, -0.35), (0.34, 0.3, 0.32), 28, 18, p.hair)


def _fringe(style: str):
    def shape(d: np.ndarray) -> np.ndarray:
        # Lift the hair off the face: shorter at the front so the forehead shows.
        front = np.clip(d[:, 2], 0, 1)
        cut = {"bob": 0.55, "bun": 0.35, "short": 0.3}[style]
        r = np.ones(len(d))
        r[(front > cut) & (d[:, 1] < 0.75)] = 0.9  # tucked behind the face's surface
        return r

    return shape


def _add_shapes(mesh: Mesh, p: FaceParams, eye_centers: dict[str, np.ndarray]) -> None:
    """The face's blend shapes and joints. The shapes are made in a fixed order (the glb
    stores them in it, and the built assets must come out byte for byte the same)."""
    pos = mesh.positions.astype(np.float64)
    zero = np.zeros_like(pos)

    def target(name: str, idx: np.ndarray, delta: np.ndarray) -> None:
        t = mesh.targets.setdefault(name, zero.copy())
        t[idx] += delta

    _side_shapes(target, pos, mesh.groups, p, eye_centers)
    _mouth_shapes(target, pos, mesh.groups, p)
    _add_joints(mesh, pos, p, eye_centers)
    for name in SHAPES:
        mesh.targets.setdefault(name, zero.copy())
    # float32 throughout, so that a .glb round trip gives the same bits.
    mesh.targets = {k: v.astype(np.float32) for k, v in mesh.targets.items()}
    for j in mesh.joints.values():
        j.weights = j.weights.astype(np.float32)


def _side_shapes(
    target, pos: np.ndarray, g: dict, p: FaceParams, eye_centers: dict[str, np.ndarray]
) -> None:
    """Each side's brows, cheek, nose and lip corners."""
    er = p.eye_radius
    for side, sx in (("L", 1), ("R", -1)):
        b = g[f"brow_{side}"]
        bx = (pos[b, 0] - sx * p.eye_spacing) * sx / er  # −1 inner … +1 outer
        inner = np.clip(0.5 - 0.5 * bx, 0, 1)[:, None]
        outer = np.clip(0.5 + 0.5 * bx, 0, 1)[:, None]
        target(f"browInnerUp_{side}", b, inner * [0, 0.16, 0.0])
        target(f"browOuterUp_{side}", b, outer * [0, 0.13, 0.0])
        # Lowered and drawn together, the inner ends most: the V of anger. They come
        # forward as they drop, to stay in front of the upper lid.
        target(
            f"browDown_{side}",
            b,
            np.c_[
                -sx * 0.07 * inner[:, 0],
                -0.03 - 0.17 * inner[:, 0] ** 1.5,
                0.04 + 0.14 * inner[:, 0],
            ],
        )
        # Cheeks rise under the eye; the lower lid follows.
        s = g["skin"]
        c = eye_centers[side]
        w = _gauss(pos[s], (c[0], c[1] - er * 1.5, c[2] + er), (er * 1.1, er * 0.6, er))
        target(f"cheekRaise_{side}", s, w[:, None] * [0, 0.07, 0.03])
        target(f"cheekRaise_{side}", g[f"lidLower_{side}"], [0, 0.03, 0.0])
        n = g["nose"]
        target(f"noseSneer_{side}", n, [0, 0.025, 0.0])
        w = _gauss(pos[s], (sx * 0.12, p.eye_height - er * 1.1, 0), (0.1, 0.12, 10))
        target(f"noseSneer_{side}", s, w[:, None] * [0, 0.05, 0.01])
        # The lips' corners: smile (up, out, back), frown (down), stretch (out).
        for lip in ("lipUpper", "lipLower", "mouthInside", "teeth"):
            v = g[lip]
            corner = np.clip(pos[v, 0] * sx / p.mouth_width, 0, 1)[:, None] ** 2
            scale = 0.6 if lip == "teeth" else 1.0
            target(f"smile_{side}", v, scale * corner * [sx * 0.06, 0.12, -0.03])
            target(f"frown_{side}", v, scale * corner * [sx * 0.02, -0.11, 0.0])
            target(f"stretch_{side}", v, scale * corner * [sx * 0.1, -0.02, -0.02])
        half = np.clip(pos[g["lipUpper"], 0] * sx / p.mouth_width + 0.3, 0, 1)[:, None]
        target(f"upperLipUp_{side}", g["lipUpper"], half * [0, 0.1, 0.01])
        target(
            f"upperLipUp_{side}",
            g["mouthInside"],
            np.clip(pos[g["mouthInside"], 0] * sx / p.mouth_width + 0.3, 0, 1)[:, None]
            * [0, 0.04, 0],
        )
        half = np.clip(pos[g["lipLower"], 0] * sx / p.mouth_width + 0.3, 0, 1)[:, None]
        target(f"lowerLipDown_{side}", g["lipLower"], half * [0, -0.07, 0.01])


def _mouth_shapes(target, pos: np.ndarray, g: dict, p: FaceParams) -> None:
    """Pucker, funnel, press and the open mouth's inside."""
    my = p.mouth_height
    for lip, sign in (("lipUpper", 1), ("lipLower", -1)):
        v = g[lip]
        target(
            "pucker",
            v,
            np.c_[-pos[v, 0] * 0.45, np.full(len(v), -sign * 0.01), np.full(len(v), 0.08)],
        )
        target(
            "funnel",
            v,
            np.c_[-pos[v, 0] * 0.3, np.full(len(v), sign * 0.04), np.full(len(v), 0.06)],
        )
        target(
            "press",
            v,
            np.c_[np.zeros(len(v)), np.full(len(v), -sign * 0.015), np.full(len(v), -0.01)],
        )
    v = g["mouthInside"]
    below = (pos[v, 1] < my + 0.01)[:, None]
    target("mouthOpen", v, below * np.array([0.0, -0.02, 0.0]))
    target("pucker", v, np.c_[-pos[v, 0] * 0.45, np.zeros(len(v)), np.full(len(v), 0.07)])
    target("funnel", v, np.c_[-pos[v, 0] * 0.3, (pos[v, 1] - my) * 2.0, np.full(len(v), 0.06)])


def _add_joints(
    mesh: Mesh, pos: np.ndarray, p: FaceParams, eye_centers: dict[str, np.ndarray]
) -> None:
    """The jaw, lids, eyes and head as joints with per-vertex weights."""
    g, my = mesh.groups, p.mouth_height
    # The opening grows downwards with the jaw: its vertices below the lip line follow the
    # jaw fully, those above stay; the skin of the chin follows by distance.
    jaw_w = np.zeros(len(pos))
    jaw_w[g["lipLower"]] = 1.0
    inside = g["mouthInside"]
    jaw_w[inside] = np.clip((my + 0.03 - pos[inside, 1]) / 0.06, 0, 1)
    s = g["skin"]
    jaw_w[s] = np.clip((my - 0.02 - pos[s, 1]) / 0.25, 0, 1) * (pos[s, 2] > -0.2)
    mesh.joints["jaw"] = Joint(
        np.array([0.0, p.eye_height - 0.1, -0.35]), np.array([1.0, 0.0, 0.0]), jaw_w
    )
    for side in SIDES:
        c = eye_centers[side]
        for lid in ("lidUpper", "lidLower"):
            w = np.zeros(len(pos))
            w[g[f"{lid}_{side}"]] = 1.0
            mesh.joints[f"{lid}_{side}"] = Joint(c, np.array([1.0, 0.0, 0.0]), w)
    for side in SIDES:
        w = np.zeros(len(pos))
        w[g[f"eye_{side}"]] = 1.0
        mesh.joints[f"eyeYaw_{side}"] = Joint(eye_centers[side], np.array([0.0, 1.0, 0.0]), w)
        mesh.joints[f"eyePitch_{side}"] = Joint(
            eye_centers[side], np.array([-1.0, 0.0, 0.0]), w.copy()
        )
    neck = np.array([0.0, -p.head[1] * 0.9, -0.2])
    everything = np.ones(len(pos))
    for name, axis in (
        ("headPitch", (-1.0, 0, 0)),
        ("headYaw", (0, 1.0, 0)),
        ("headRoll", (0, 0, 1.0)),
    ):
        mesh.joints[name] = Joint(neck, np.array(axis), everything)
