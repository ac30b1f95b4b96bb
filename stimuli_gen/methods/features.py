"""The paper's geometric feature vector (section 3.2) from facial landmarks.

Landmarks are first registered to a reference frontal face by the least-squares affine map
of their 49 points, so that position, scale, in-plane rotation and shear drop out. Then
nine distances are measured, in units of the reference's inter-ocular distance:

==  ===================  ====================================================================
0   mouth width          outer lip corners 48–54
1   closed mouth height  inner lips 62–66 (0 when the lips meet)
2   nose width           nose base 31–35
3   right eyebrow height brow centre 19 above the right eye's centre
4   left eyebrow height  brow centre 24 above the left eye's centre
5   right eyelid height  mean opening 37–41, 38–40
6   left eyelid height   mean opening 43–47, 44–46
7   right lip height     right corner 48 above the inner lips' centre (up in a smile)
8   left lip height      left corner 54 above the inner lips' centre
==  ===================  ====================================================================

The paper names the nine; the exact points are our reading of them (docs/methods.md).
Image coordinates: x right, y down; "above" is −y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stimuli_gen.characters.landmarks import SUBSET_49

__all__ = [
    "FEATURE_NAMES",
    "register_affine",
    "geometric_features",
    "FeatureSpace",
    "TrackedFeatures",
    "fit_tracked_map",
]

FEATURE_NAMES = (
    "mouth_width",
    "closed_mouth_height",
    "nose_width",
    "right_brow_height",
    "left_brow_height",
    "right_lid_height",
    "left_lid_height",
    "right_lip_height",
    "left_lip_height",
)


def register_affine(
    points: np.ndarray, reference: np.ndarray, use: tuple[int, ...] = SUBSET_49
) -> np.ndarray:
    """``points`` (68 × 2, or batch × 68 × 2) mapped by the least-squares affine transform
    that takes their ``use`` points onto the reference's."""
    pts = np.asarray(points, dtype=np.float64)
    single = pts.ndim == 2
    pts = pts[None] if single else pts
    ref = np.asarray(reference, dtype=np.float64)[list(use)]
    out = np.empty_like(pts)
    for b, p in enumerate(pts):
        src = np.c_[p[list(use)], np.ones(len(use))]
        m, *_ = np.linalg.lstsq(src, ref, rcond=None)  # 3 × 2
        out[b] = np.c_[p, np.ones(len(p))] @ m
    return out[0] if single else out


def geometric_features(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The nine features (batch × 9, or 9) of 68-point landmarks, after registration."""
    p = register_affine(points, reference)
    single = p.ndim == 2
    p = p[None] if single else p
    ref = np.asarray(reference, dtype=np.float64)
    iod = np.linalg.norm(ref[36:42].mean(0) - ref[42:48].mean(0))

    def dist(a, b):
        return np.linalg.norm(p[:, a] - p[:, b], axis=1)

    eye_r, eye_l = p[:, 36:42].mean(1), p[:, 42:48].mean(1)
    centre = (p[:, 62] + p[:, 66]) / 2
    f = (
        np.stack(
            [
                dist(48, 54),
                np.maximum(p[:, 66, 1] - p[:, 62, 1], 0.0),
                dist(31, 35),
                eye_r[:, 1] - p[:, 19, 1],
                eye_l[:, 1] - p[:, 24, 1],
                (dist(37, 41) + dist(38, 40)) / 2,
                (dist(43, 47) + dist(44, 46)) / 2,
                centre[:, 1] - p[:, 48, 1],
                centre[:, 1] - p[:, 54, 1],
            ],
            axis=1,
        )
        / iod
    )
    return f[0] if single else f


@dataclass(frozen=True)
class FeatureSpace:
    """Normalised features of one kind of face: ``(features - centre) / scale``.

    The paper normalises the nine distances without saying how. Ours: the centre is the
    neutral face's features, the scale their SD over the face's database, so that a human
    and a character with other proportions meet in units of their own variation (a wide
    stylized eye and a narrow human one both read 0 at rest). For humans the reference and
    centre are the human set's mean neutral face; for a character, its own neutral face.
    """

    reference: np.ndarray  # 68 × 2 landmarks that points are registered to
    centre: np.ndarray  # 9
    scale: np.ndarray  # 9

    @classmethod
    def fit(cls, points: np.ndarray, neutral: np.ndarray) -> FeatureSpace:
        """From a database's landmarks (N × 68 × 2) and its neutral face(s) (K × 68 × 2)."""
        # Rounded as stored (to_dict), so that a reloaded space gives the same numbers.
        reference = np.asarray(neutral, dtype=np.float64).reshape(-1, 68, 2).mean(0).round(4)
        centre = geometric_features(reference, reference)
        scale = geometric_features(points, reference).std(0)
        return cls(reference, centre, np.maximum(scale, 1e-6))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return (geometric_features(points, self.reference) - self.centre) / self.scale

    def to_dict(self) -> dict:
        return {
            "reference": self.reference.tolist(),
            "centre": self.centre.tolist(),
            "scale": self.scale.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> FeatureSpace:
        return cls(
            np.asarray(d["reference"], float),
            np.asarray(d["centre"], float),
            np.asarray(d["scale"], float),
        )


def fit_tracked_map(tracked: np.ndarray, rendered: np.ndarray, ridge: float = 1e-2) -> np.ndarray:
    """The linear map (10 × 9: nine weights and a bias per feature) that takes the
    normalised features of the tracker's points (N × 9) to those of the same faces'
    landmark vertices (N × 9), by ridge regression."""
    x = np.c_[tracked, np.ones(len(tracked))]
    penalty = ridge * np.eye(x.shape[1])
    penalty[-1, -1] = 0.0  # the bias is not shrunk
    return np.linalg.solve(x.T @ x + penalty, x.T @ rendered)


@dataclass(frozen=True)
class TrackedFeatures:
    """The human features of a *tracked* face, as the landmark vertices of our renders
    would give them. The tracker's points move otherwise than our vertices under an
    expression (in a smile its lip corners rise a third as far), so a space fitted on
    renders misreads them; ``map`` (from :func:`fit_tracked_map`, fitted on tracked
    renders of the human set) corrects that."""

    space: FeatureSpace
    map: np.ndarray  # 10 × 9

    def __call__(self, points: np.ndarray) -> np.ndarray:
        z = self.space(points)
        return z @ self.map[:-1] + self.map[-1]
