"""ARKit-52 weights from a tracked real face: MediaPipe's blendshape network.

The network of MediaPipe's Face Landmarker (Apache-2.0; converted once to ONNX by
``scripts/convert_mediapipe.py``) reads 146 of the face mesh's 478 points, in image pixels,
and gives the 52 ARKit weights. Google trained it on real faces, so it holds across real
identities where a regressor trained on our generated faces did not. It normalises the
points itself (centred on their mean, scaled by their mean distance from it), so where the
face is in the picture and its size do not matter; no neutral reference is needed, and a
single photo reads as well as a video. Its weights are absolute, as a capture's are: a
face at rest keeps some (eyeSquint 0.5–0.6 on a relaxed real face), which the Blendshape
network is trained to expect (docs/methods.md, "CBD").

>>> import numpy as np
>>> from matplotlib import cbook
>>> from PIL import Image
>>> from stimuli_gen.frontend.tracker import FaceTracker
>>> with cbook.get_sample_data("grace_hopper.jpg") as f:       # a real face
...     image = np.asarray(Image.open(f).convert("RGB"))
>>> weights = FaceBlendshapes()(FaceTracker().find(image).points)
>>> weights.shape, bool(0 <= weights.min() and weights.max() <= 1)
((52,), True)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stimuli_gen.frontend.tracker import MESH_POINTS, TRACKER_DIR
from stimuli_gen.humans.arkit import ARKIT_52, canonical_name

__all__ = ["FaceBlendshapes", "BLENDSHAPES_FILE", "MESH_SUBSET", "NETWORK_NAMES"]

BLENDSHAPES_FILE = "face_blendshapes.onnx"

# The mesh points the network reads, in its order (MediaPipe's face_blendshapes_graph).
MESH_SUBSET = np.array(
    [
        0,
        1,
        4,
        5,
        6,
        7,
        8,
        10,
        13,
        14,
        17,
        21,
        33,
        37,
        39,
        40,
        46,
        52,
        53,
        54,
        55,
        58,
        61,
        63,
        65,
        66,
        67,
        70,
        78,
        80,
        81,
        82,
        84,
        87,
        88,
        91,
        93,
        95,
        103,
        105,
        107,
        109,
        127,
        132,
        133,
        136,
        144,
        145,
        146,
        148,
        149,
        150,
        152,
        153,
        154,
        155,
        157,
        158,
        159,
        160,
        161,
        162,
        163,
        168,
        172,
        173,
        176,
        178,
        181,
        185,
        191,
        195,
        197,
        234,
        246,
        249,
        251,
        263,
        267,
        269,
        270,
        276,
        282,
        283,
        284,
        285,
        288,
        291,
        293,
        295,
        296,
        297,
        300,
        308,
        310,
        311,
        312,
        314,
        317,
        318,
        321,
        323,
        324,
        332,
        334,
        336,
        338,
        356,
        361,
        362,
        365,
        373,
        374,
        375,
        377,
        378,
        379,
        380,
        381,
        382,
        384,
        385,
        386,
        387,
        388,
        389,
        390,
        397,
        398,
        400,
        402,
        405,
        409,
        415,
        454,
        466,
        468,
        469,
        470,
        471,
        472,
        473,
        474,
        475,
        476,
        477,
    ]
)

# Its 52 outputs: MediaPipe's `_neutral`, then 51 ARKit names (no tongueOut), alphabetical.
NETWORK_NAMES = ("_neutral", *sorted(n for n in ARKIT_52 if n != "tongueOut"))


class FaceBlendshapes:
    """(478, ≥2) or (N, 478, ≥2) tracked points → (52,) or (N, 52) ARKit weights in [0, 1],
    in :data:`ARKIT_52` order. ``tongueOut`` is 0: the network has none."""

    def __init__(self, folder: str | Path = TRACKER_DIR):
        from stimuli_gen.methods.networks import OnnxModel

        path = Path(folder) / BLENDSHAPES_FILE
        if not path.is_file():
            raise FileNotFoundError(
                f"{path}: missing; it is committed with the project "
                "(re-create it with scripts/convert_mediapipe.py)"
            )
        self.model = OnnxModel(path)
        # output k of the network → its column in ARKIT_52
        self._columns = np.array([ARKIT_52.index(canonical_name(n)) for n in NETWORK_NAMES[1:]])

    def __call__(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float32)
        one = pts.ndim == 2
        pts = pts.reshape(-1, *pts.shape[-2:])
        if pts.shape[1] != MESH_POINTS:
            raise ValueError(
                f"the blendshape network needs the {MESH_POINTS}-point mesh "
                f"(irises included), got {pts.shape[1]} points"
            )
        out = np.zeros((len(pts), len(ARKIT_52)))
        for k, p in enumerate(pts):  # the graph takes one face at a time
            y = self.model(p[MESH_SUBSET, :2][None])
            out[k, self._columns] = np.asarray(y).reshape(-1)[1:]
        return np.clip(out[0] if one else out, 0.0, 1.0)
