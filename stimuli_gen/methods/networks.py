"""The trained networks at run time: ONNX graphs in onnxruntime (nothing else is needed).

``OnnxModel`` runs any exported graph (the MLPs of :mod:`stimuli_gen.training.mlp`, the
face tracker's and the regressor's); ``ExpressionClassifier`` is the expression CNN of
:mod:`stimuli_gen.training.classifier`: 64² grey faces → (probabilities, embedding).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stimuli_gen.render.snapshots import INPUT_SIZE

__all__ = ["OnnxModel", "ExpressionClassifier"]


class OnnxModel:
    """An exported network, run by onnxruntime on the CPU (one thread: deterministic)."""

    def __init__(self, path: str | Path):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        self.input = self.session.get_inputs()[0].name
        self.outputs = [o.name for o in self.session.get_outputs()]

    def run(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Every output of the graph, by name."""
        x = np.asarray(x, dtype=np.float32)
        return dict(zip(self.outputs, self.session.run(None, {self.input: x}), strict=True))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The first output, for a batch (or one row) of inputs."""
        return self.run(np.atleast_2d(np.asarray(x, dtype=np.float32)))[self.outputs[0]]


class ExpressionClassifier:
    """The exported classifier in onnxruntime: grey 64² faces → (probabilities, embedding).

    >>> import numpy as np
    >>> from emostudy.vocabulary import EMOTIONS
    >>> from stimuli_gen.characters.assets_io import character
    >>> from stimuli_gen.render.snapshots import character_snapshots
    >>> nova = character("nova")
    >>> poses = np.stack([nova.rig.vector(nova.key_poses[e]) for e in ("happiness", "fear")])
    >>> images, _ = character_snapshots("nova", poses)             # 64² grey renders
    >>> probs, emb = ExpressionClassifier("stimuli_gen/models/classifier.onnx")(images)
    >>> [EMOTIONS[k] for k in probs.argmax(1)], emb.shape
    (['happiness', 'fear'], (2, 512))
    """

    def __init__(self, path: str | Path):
        self.model = OnnxModel(path)

    def __call__(self, images: np.ndarray, batch: int = 256) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(images, dtype=np.float32)
        if x.ndim == 2:
            x = x[None]
        if x.shape[1:] != (INPUT_SIZE, INPUT_SIZE):
            raise ValueError(
                f"expected N × {INPUT_SIZE} × {INPUT_SIZE} grey images, got "
                f"{x.shape}; use snapshots.classifier_input (characters) or "
                "face_input (human faces) first"
            )
        probs, emb = [], []
        for s in range(0, len(x), batch):
            out = self.model.run(x[s : s + batch])
            probs.append(out["probs"])
            emb.append(out["embedding"])
        return np.concatenate(probs), np.concatenate(emb)
