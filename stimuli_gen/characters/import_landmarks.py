"""The 68 landmark vertices of an imported character (``landmarks.json``)."""

from __future__ import annotations

import numpy as np

__all__ = ["landmark_vertices_of", "rig_layout"]

# Which ARKit setup poses move each part (the first that the rig has and that moves
# something the camera sees is used).
_EYE = {"R": ("eyeLookOutRight", "eyeBlinkRight"), "L": ("eyeLookOutLeft", "eyeBlinkLeft")}
_BROW = {
    "R": ("browOuterUpRight", "browDownRight", "browInnerUp"),
    "L": ("browOuterUpLeft", "browDownLeft", "browInnerUp"),
}
_MOUTH = ("mouthFunnel", "mouthPucker", "mouthSmileLeft", "mouthSmileRight", "jawOpen")


def landmark_vertices_of(ch) -> tuple[np.ndarray, str]:
    """68 vertices: the tracker's landmarks on a neutral render, else placed from the parts
    the rig moves (:func:`rig_layout`), else our characters' layout (nova's landmarks where
    they fall in the same frame). Each is a vertex the camera sees within a few pixels of
    its point; for the inner face (brows, eyes, nose, lips) the one that moves most with the
    ARKit setup poses, since a landmark must follow its part (a lip corner on the lip, not
    on the cheek beside it)."""
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.landmarks import landmark_vertices
    from stimuli_gen.characters.visibility import id_pass
    from stimuli_gen.frontend.registration import definition_offset
    from stimuli_gen.frontend.tracker import FaceTracker, to68
    from stimuli_gen.render.renderer import Camera, Renderer

    mesh = ch.mesh
    pos = mesh.positions
    image = Renderer(512, samples=4).render(pos, mesh.colors, mesh.faces)
    with id_pass(Renderer(512, samples=0), mesh.faces, mesh.n_vertices) as draw:
        ids = draw(pos)
    cam = Camera(512)
    proj = cam.project(pos)
    seen = np.zeros(len(pos), dtype=bool)
    shown = np.unique(ids[(ids > 0) & (ids <= len(mesh.faces))]) - 1
    seen[mesh.faces[shown].reshape(-1)] = True
    motion = {
        a: np.linalg.norm(cam.project(ch.pose(pose)) - proj, axis=1)
        for a, pose in ch.arkit_poses.items()
    }
    face = FaceTracker().find(image)
    points, source = None, ""
    if face is not None:
        # The render is the study frame; the offset is where our landmark vertices sit
        # against the tracker's points (the contours are defined differently).
        p68 = to68(face.points) + definition_offset()
        if not np.isnan(p68).any():
            points, source = p68, "the face tracker on a neutral render"
    if points is None:
        points = rig_layout(proj, seen, motion)
        if points is not None:
            source = "the parts its rig moves (the face tracker found no face on its render)"
    if points is None:
        nova = character("nova")
        points = Camera(512).project(nova.mesh.positions[landmark_vertices(nova.mesh)])
        source = (
            "our characters' layout (the face tracker found no face on its render, and its "
            "rig moves no eyes and mouth to place them from)"
        )
    most = np.max(list(motion.values()), axis=0) if motion else np.zeros(len(pos))
    out = []
    for k, (x, y) in enumerate(points):
        d = np.linalg.norm(proj - (x, y), axis=1)
        near = np.flatnonzero(seen & (d <= 6.0))
        if not len(near):
            near = np.flatnonzero(seen) if seen.any() else np.arange(len(pos))
            out.append(int(near[np.argmin(d[near])]))
            continue
        score = d[near] - (0.5 * np.minimum(most[near], 8.0) if k >= 17 else 0.0)
        out.append(int(near[np.argmin(score)]))
    return np.array(out, dtype=np.int64), source


def _part(proj, seen, motion, names, side: float = 0.0, centre: float = 0.0):
    """The seen pixels that the first of ``names`` moves (more than half a pixel, and half
    its largest motion), on one side of ``centre`` (``side`` −1 image-left, +1 right)."""
    for a in names:
        if a not in motion:
            continue
        m = motion[a] * seen
        if side:
            m = m * (np.sign(proj[:, 0] - centre) == side)
        if m.max() > 0.5:
            return proj[m >= max(0.5, 0.5 * m.max())]
    return None


def rig_layout(proj: np.ndarray, seen: np.ndarray, motion: dict) -> np.ndarray | None:
    """68 points (pixels, iBUG order) placed from what the rig moves: each eye's opening
    (what its eye bone or blink moves), the brows above them, the lips (what the mouth
    shapes move), the nose between, and the jaw line round them; None without both eyes
    and the mouth. For stylised faces the face tracker does not find."""
    mouth = _part(proj, seen, motion, _MOUTH)
    if mouth is None:
        return None
    cx = float(np.median(mouth[:, 0]))
    # The subject's right eye is on the image's left (−1).
    eyes = {s: _part(proj, seen, motion, _EYE[s], sign, cx) for s, sign in (("R", -1), ("L", 1))}
    if eyes["R"] is None or eyes["L"] is None:
        return None
    pts = np.zeros((68, 2))
    boxes = {}
    for s, first in (("R", 36), ("L", 42)):
        e = eyes[s]
        (x0, y0), (x1, y1) = np.percentile(e, 5, axis=0), np.percentile(e, 95, axis=0)
        ym, h = (y0 + y1) / 2, max(y1 - y0, 1.0) / 2
        xs = np.linspace(x0, x1, 4)
        # corner, two upper, corner, two lower (clockwise from the image-left corner)
        pts[first : first + 6] = [
            (x0, ym), (xs[1], ym - h), (xs[2], ym - h),
            (x1, ym), (xs[2], ym + h), (xs[1], ym + h),
        ]  # fmt: skip
        boxes[s] = (x0, x1, ym, h)
    eye_y = (boxes["R"][2] + boxes["L"][2]) / 2
    span = boxes["L"][1] - boxes["R"][0]  # outer corner to outer corner
    for s, first, sign in (("R", 17, -1), ("L", 22, 1)):
        x0, x1, ym, h = boxes[s]
        b = _part(proj, seen, motion, _BROW[s], sign, cx)
        b = b[b[:, 1] < ym - h] if b is not None else None
        y = float(np.median(b[:, 1])) if b is not None and len(b) else ym - 2.5 * h - 0.08 * span
        pad = 0.15 * (x1 - x0)
        pts[first : first + 5] = np.c_[np.linspace(x0 - pad, x1 + pad, 5), np.full(5, y)]
    (mx0, my0), (mx1, my1) = np.percentile(mouth, 3, axis=0), np.percentile(mouth, 97, axis=0)
    my, mh = (my0 + my1) / 2, max(my1 - my0, 2.0) / 2
    half = (mx1 - mx0) / 2
    t = np.linspace(0, np.pi, 7)
    upper = np.c_[cx - half * np.cos(t), my - mh * np.sin(t)]  # 48 … 54, left to right
    lower = np.c_[cx + half * np.cos(t[1:-1]), my + mh * np.sin(t[1:-1])]  # 55 … 59
    pts[48:55], pts[55:60] = upper, lower
    inner = np.linspace(0, np.pi, 5)
    pts[60:65] = np.c_[cx - 0.7 * half * np.cos(inner), my - 0.3 * mh * np.sin(inner)]
    pts[65:68] = np.c_[cx + 0.7 * half * np.cos(inner[1:-1]), my + 0.3 * mh * np.sin(inner[1:-1])]
    tip = eye_y + 0.7 * (my0 - eye_y)
    pts[27:31] = np.c_[np.full(4, cx), np.linspace(eye_y, tip, 4)]
    pts[31:36] = np.c_[cx + np.linspace(-0.5, 0.5, 5) * half, np.full(5, tip + 0.08 * span)]
    chin = my1 + 0.9 * (my1 - tip)
    a = np.linspace(np.pi, 0, 17)  # the jaw line: a half ellipse from the eyes round the chin
    pts[0:17] = np.c_[cx + 0.55 * span * np.cos(a), eye_y + (chin - eye_y) * np.sin(a)]
    return pts
