"""Real faces in: MediaPipe's face detector and 478-point face mesh, run in onnxruntime.

The detector comes from the ``mediapipe==0.10.21`` wheel, the mesh (with irises) from the
Face Landmarker's ``face_landmarker.task`` (both Apache-2.0), converted once to ONNX by
``scripts/convert_mediapipe.py`` and committed in ``stimuli_gen/frontend/models/``
(``SOURCE.json`` gives their hashes and the check against LiteRT). Nothing is downloaded.

- :meth:`FaceTracker.detect`: BlazeFace short range on a 128² letterboxed copy (faces
  within about 2 m of the camera): boxes, six keypoints, scores; weighted non-maximum
  suppression as MediaPipe does.
- :meth:`FaceTracker.landmarks`: the face mesh on a 256² crop, rotated so that the eyes are
  level, 1.5 times the box; 478 points (x, y in image pixels, z relative: the 468 of the
  face mesh, then 5 per iris) and a face-presence probability.
- :meth:`FaceTracker.track`: frames of a video; each frame's crop comes from the previous
  frame's points, and the detector runs again only when the face is lost.
- :func:`to68`: the mesh's points as the 68-point convention of
  :mod:`stimuli_gen.characters.landmarks`.

>>> import numpy as np
>>> from matplotlib import cbook
>>> from PIL import Image
>>> with cbook.get_sample_data("grace_hopper.jpg") as f:       # a real face
...     image = np.asarray(Image.open(f).convert("RGB"))
>>> face = FaceTracker().find(image)
>>> face.points.shape, to68(face.points).shape
((478, 3), (68, 2))
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "Detection",
    "Face",
    "FaceTracker",
    "IRIS_CENTRES",
    "MESH_POINTS",
    "MESH_TO_68",
    "TRACKER_DIR",
    "eye_centres",
    "to68",
    "warp",
]

TRACKER_DIR = Path(__file__).resolve().parent / "models"
MESH_POINTS, CROP = 478, 256  # the Face Landmarker's mesh: its points and input side

# The 68-point convention (iBUG order, subject's right first) as face-mesh vertices. Each
# vertex was chosen as the mesh's point on the same facial feature; tests measure the
# distance to the true 68 points on our rendered actors (docs/frontend.md).
MESH_TO_68 = np.array(
    [
        127,
        234,
        93,
        132,
        58,
        172,
        136,
        150,
        152,
        379,
        365,
        397,
        288,
        361,
        323,
        454,
        356,  # jaw
        70,
        63,
        105,
        66,
        107,  # right brow, outer -> inner
        336,
        296,
        334,
        293,
        300,  # left brow, inner -> outer
        168,
        197,
        5,
        4,  # nose bridge, top -> tip
        98,
        97,
        2,
        326,
        327,  # nose base, right -> left
        33,
        160,
        158,
        133,
        153,
        144,  # right eye
        362,
        385,
        387,
        263,
        373,
        380,  # left eye
        61,
        39,
        37,
        0,
        267,
        269,
        291,  # upper outer lip, right -> left
        405,
        314,
        17,
        84,
        181,  # lower outer lip, left -> right
        78,
        82,
        13,
        312,
        308,  # upper inner lip
        317,
        14,
        87,  # lower inner lip, left -> right
    ]
)
assert len(MESH_TO_68) == 68


IRIS_CENTRES = (468, 473)  # the subject's right, then left iris centre


def eye_centres(points: np.ndarray) -> np.ndarray:
    """(478, ≥2) mesh points → (2, 2): the iris centres, the subject's right eye first.
    They frame a face for the human-face classifier: the mesh's eye contours sit a little
    inside the eye (3.5 % of the eye distance narrower than the 468-point mesh's), and the
    classifier, trained on crops framed by true eye centres, reads a real video's faces
    framed by the contours worse (sadness 8 of 12 samples against 9 with the irises)."""
    return np.asarray(points)[list(IRIS_CENTRES), :2]


def to68(points: np.ndarray) -> np.ndarray:
    """(478 or 468, ≥2) face-mesh points → (68, 2) in the 68-point order."""
    return np.asarray(points)[MESH_TO_68, :2]


@dataclass(frozen=True)
class Detection:
    box: np.ndarray  # x0, y0, x1, y1 in image pixels
    keypoints: np.ndarray  # 6 × 2: right eye, left eye, nose, mouth, right ear, left ear
    score: float


@dataclass(frozen=True)
class Face:
    points: np.ndarray  # 478 × 3: x, y in image pixels; z in the crop's pixel scale
    presence: float  # the mesh network's face probability
    detected: bool  # True when this frame ran the detector


def _anchors() -> np.ndarray:
    """BlazeFace short-range SSD anchors (centres in [0, 1]): 2 per cell of the 16² grid,
    6 per cell of the 8² grid, 896 in all (MediaPipe's SsdAnchorsCalculator options)."""
    out = []
    for grid, per_cell in ((16, 2), (8, 6)):
        c = (np.arange(grid) + 0.5) / grid
        yy, xx = np.meshgrid(c, c, indexing="ij")
        cells = np.stack([xx.ravel(), yy.ravel()], 1)
        out.append(np.repeat(cells, per_cell, axis=0))
    return np.concatenate(out)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(np.asarray(x, dtype=np.float64), -100, 100)))


def warp(image: np.ndarray, matrix: np.ndarray, size: int) -> np.ndarray:
    """A size² uint8 crop of ``image``: output pixel centre (u, v) samples the image
    (bilinear, Pillow) at ``matrix`` @ (u, v, 1), pixel centres at .5; outside is black."""
    from PIL import Image

    m = np.asarray(matrix, dtype=np.float64)
    # Pillow maps output pixel (x, y) to input (a x + b y + c, d x + e y + f), both in
    # pixel-edge coordinates, the same convention as ours.
    return np.asarray(
        Image.fromarray(np.ascontiguousarray(image)).transform(
            (size, size),
            Image.Transform.AFFINE,
            data=tuple(m.ravel()),
            resample=Image.Resampling.BILINEAR,
        )
    )


class FaceTracker:
    """The two networks and the logic between them; one onnxruntime session each."""

    def __init__(
        self,
        folder: str | Path = TRACKER_DIR,
        min_score: float = 0.5,
        min_presence: float = 0.5,
        threads: int = 1,
        spin: bool = True,
    ):
        """``threads`` per network; with ``spin`` off, onnxruntime's threads sleep between
        their parts of the work instead of spinning (costs a little when the cores are
        free, saves CPU when a browser shares them)."""
        import onnxruntime as ort

        folder = Path(folder)
        for f in ("face_detector.onnx", "face_landmarks.onnx"):
            if not (folder / f).is_file():
                raise FileNotFoundError(
                    f"{folder / f}: missing; it is committed with the project (re-create it "
                    "with scripts/convert_mediapipe.py)"
                )
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        if not spin:
            opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self._det = ort.InferenceSession(
            str(folder / "face_detector.onnx"), opts, providers=["CPUExecutionProvider"]
        )
        self._mesh = ort.InferenceSession(
            str(folder / "face_landmarks.onnx"), opts, providers=["CPUExecutionProvider"]
        )
        self.min_score, self.min_presence = min_score, min_presence
        self.anchors = _anchors()

    # -- detection -------------------------------------------------------------------
    def detect(self, image: np.ndarray) -> list[Detection]:
        """Faces in an H × W × 3 uint8 RGB image, best first."""
        h, w = image.shape[:2]
        side = max(h, w)
        # Letterbox: the square that holds the image, the image centred in it.
        ox, oy = (side - w) / 2, (side - h) / 2
        m = np.array([[side / 128, 0, -ox], [0, side / 128, -oy]])
        x = warp(image, m, 128) / 127.5 - 1.0
        reg, cls = self._det.run(None, {self._det.get_inputs()[0].name: x[None].astype(np.float32)})
        reg, scores = reg[0] / 128.0, _sigmoid(cls[0, :, 0])
        keep = np.flatnonzero(scores >= self.min_score)
        if len(keep) == 0:
            return []
        a = self.anchors[keep]
        r = reg[keep]
        cx, cy = r[:, 0] + a[:, 0], r[:, 1] + a[:, 1]
        boxes = np.stack(
            [cx - r[:, 2] / 2, cy - r[:, 3] / 2, cx + r[:, 2] / 2, cy + r[:, 3] / 2], 1
        )
        kps = r[:, 4:16].reshape(-1, 6, 2) + a[:, None, :]
        out = []
        for members, score in _weighted_nms(boxes, scores[keep]):
            wts = scores[keep][members][:, None]
            box = (boxes[members] * wts).sum(0) / wts.sum()
            kp = (kps[members] * wts[:, :, None]).sum(0) / wts.sum()
            to_px = np.array([side, side])
            shift = np.array([ox, oy])
            out.append(
                Detection(
                    np.r_[box[:2] * to_px - shift, box[2:] * to_px - shift],
                    kp * to_px - shift,
                    float(score),
                )
            )
        return out

    # -- the face mesh ---------------------------------------------------------------
    @staticmethod
    def _crop_from_detection(d: Detection) -> tuple[np.ndarray, float, float]:
        """(centre, side, rotation) of the mesh's crop: MediaPipe's rule, the box 1.5 times
        larger, square, rotated so that the eyes are level."""
        (rx, ry), (lx, ly) = d.keypoints[0], d.keypoints[1]
        angle = -np.arctan2(-(ly - ry), lx - rx)
        centre = (d.box[:2] + d.box[2:]) / 2
        side = 1.5 * max(d.box[2] - d.box[0], d.box[3] - d.box[1])
        return centre, side, angle

    @staticmethod
    def _crop_from_points(points: np.ndarray) -> tuple[np.ndarray, float, float]:
        """The next frame's crop from this frame's points (eye corners 33 and 263)."""
        (rx, ry), (lx, ly) = points[33, :2], points[263, :2]
        angle = -np.arctan2(-(ly - ry), lx - rx)
        c, s = np.cos(-angle), np.sin(-angle)
        rot = np.array([[c, -s], [s, c]])
        local = (points[:, :2] - points[:, :2].mean(0)) @ rot.T
        lo, hi = local.min(0), local.max(0)
        centre = points[:, :2].mean(0) + ((lo + hi) / 2) @ rot
        side = 1.5 * max(hi - lo)
        return centre, side, angle

    def _mesh_at(
        self, image: np.ndarray, centre: np.ndarray, side: float, angle: float
    ) -> tuple[np.ndarray, float]:
        c, s = np.cos(angle), np.sin(angle)
        scale = side / CROP
        # crop pixel (u, v) -> image: centre + R · (scale · ((u, v) − CROP / 2))
        rot = np.array([[c, -s], [s, c]]) * scale
        m = np.c_[rot, centre - rot @ np.array([CROP / 2, CROP / 2])]
        crop = warp(image, m, CROP) / 255.0
        pts, presence, _ = self._mesh.run(
            None, {self._mesh.get_inputs()[0].name: crop[None].astype(np.float32)}
        )
        p = pts.reshape(MESH_POINTS, 3)
        xy = p[:, :2] @ rot.T + m[:, 2]
        return np.c_[xy, p[:, 2] * scale], float(_sigmoid(presence.reshape(-1))[0])

    def landmarks(self, image: np.ndarray, detection: Detection) -> Face:
        pts, presence = self._mesh_at(image, *self._crop_from_detection(detection))
        return Face(pts, presence, True)

    def find(self, image: np.ndarray) -> Face | None:
        """The most confident face of one image, or None."""
        found = self.detect(image)
        if not found:
            return None
        face = self.landmarks(image, found[0])
        return face if face.presence >= self.min_presence else None

    def step(self, image: np.ndarray, previous: Face | None) -> Face | None:
        """One video frame: follow ``previous`` when there is one, else detect."""
        if previous is not None:
            pts, presence = self._mesh_at(image, *self._crop_from_points(previous.points))
            if presence >= self.min_presence:
                return Face(pts, presence, False)
        return self.find(image)


def _weighted_nms(boxes: np.ndarray, scores: np.ndarray, iou_min: float = 0.3):
    """Groups of overlapping boxes (IoU > ``iou_min``) around each best remaining one:
    [(member indices, best score)], best first (MediaPipe's WEIGHTED suppression)."""
    order = np.argsort(-scores, kind="stable")
    left = list(order)
    groups = []
    while left:
        best = left[0]
        b = boxes[best]
        rest = boxes[left]
        ix0, iy0 = np.maximum(b[0], rest[:, 0]), np.maximum(b[1], rest[:, 1])
        ix1, iy1 = np.minimum(b[2], rest[:, 2]), np.minimum(b[3], rest[:, 3])
        inter = np.clip(ix1 - ix0, 0, None) * np.clip(iy1 - iy0, 0, None)
        area = (rest[:, 2] - rest[:, 0]) * (rest[:, 3] - rest[:, 1])
        iou = inter / ((b[2] - b[0]) * (b[3] - b[1]) + area - inter + 1e-12)
        members = [i for i, v in zip(left, iou, strict=True) if v > iou_min or i == best]
        groups.append((np.array(members), float(scores[best])))
        left = [i for i in left if i not in set(members)]
    return groups
