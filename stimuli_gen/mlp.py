"""Small fully connected networks: trained with numpy, exported to ONNX, run in onnxruntime.

The paper's multi-character adaptation network (section 3.4) is an MLP with two hidden ReLU
layers trained with mini-batch SGD (batch 10, learning rate 0.01) on a square loss; the
blendshape adaptation network (section 4) is the same kind of model on other inputs. Both
are this class. Training needs nothing beyond numpy (so no training framework is a runtime
dependency); inference at run time goes through onnxruntime only (``OnnxModel``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from emostudy._io import atomic_write_bytes

__all__ = ["MLP", "OnnxModel"]


@dataclass
class MLP:
    """``sizes`` = (inputs, hidden…, outputs); ReLU between layers, linear output.

    Inputs and outputs are standardised with the training data's mean and SD, and the
    standardisation is part of the exported graph, so callers pass raw values.
    """

    sizes: Sequence[int]
    seed: int = 0
    weights: list[np.ndarray] = field(default_factory=list)
    biases: list[np.ndarray] = field(default_factory=list)
    x_mean: np.ndarray | None = None
    x_sd: np.ndarray | None = None
    y_mean: np.ndarray | None = None
    y_sd: np.ndarray | None = None

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        if not self.weights:
            for a, b in zip(self.sizes[:-1], self.sizes[1:], strict=True):
                self.weights.append(rng.normal(0, np.sqrt(2 / a), (a, b)))   # He init
                self.biases.append(np.zeros(b))

    def _forward(self, x: np.ndarray) -> list[np.ndarray]:
        acts = [x]
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            z = acts[-1] @ w + b
            acts.append(np.maximum(z, 0) if k < len(self.weights) - 1 else z)
        return acts

    def fit(self, x: np.ndarray, y: np.ndarray, epochs: int = 50, batch: int = 10,
            lr: float = 0.01, progress: Callable | None = None) -> list[float]:
        """Mini-batch SGD on the mean squared error; returns the loss after each epoch."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        self.x_mean, self.x_sd = x.mean(0), x.std(0) + 1e-8
        self.y_mean, self.y_sd = y.mean(0), y.std(0) + 1e-8
        xs, ys = (x - self.x_mean) / self.x_sd, (y - self.y_mean) / self.y_sd
        rng = np.random.default_rng(self.seed + 1)
        history = []
        for _ in progress(range(epochs)) if progress else range(epochs):
            order = rng.permutation(len(xs))
            for s in range(0, len(xs), batch):
                idx = order[s:s + batch]
                acts = self._forward(xs[idx])
                grad = 2 * (acts[-1] - ys[idx]) / len(idx)          # d MSE / d output
                for k in range(len(self.weights) - 1, -1, -1):
                    gw = acts[k].T @ grad
                    gb = grad.sum(0)
                    if k:
                        grad = (grad @ self.weights[k].T) * (acts[k] > 0)
                    self.weights[k] -= lr * gw
                    self.biases[k] -= lr * gb
            history.append(float(np.mean((self._forward(xs)[-1] - ys) ** 2)))
        return history

    def predict(self, x: np.ndarray) -> np.ndarray:
        xs = (np.asarray(x, float) - self.x_mean) / self.x_sd
        return self._forward(xs)[-1] * self.y_sd + self.y_mean

    def to_onnx(self, path: str | Path, name: str = "mlp") -> Path:
        """The network (with its standardisation) as an ONNX graph: input ``x`` → ``y``."""
        import onnx
        from onnx import TensorProto, helper, numpy_helper

        def const(n: str, a: np.ndarray):
            return numpy_helper.from_array(np.asarray(a, dtype=np.float32), n)

        inits = [const("x_mean", self.x_mean), const("x_sd", self.x_sd),
                 const("y_mean", self.y_mean), const("y_sd", self.y_sd)]
        nodes = [helper.make_node("Sub", ["x", "x_mean"], ["xc"]),
                 helper.make_node("Div", ["xc", "x_sd"], ["h0"])]
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            inits += [const(f"W{k}", w), const(f"b{k}", b)]
            nodes += [helper.make_node("MatMul", [f"h{k}", f"W{k}"], [f"m{k}"]),
                      helper.make_node("Add", [f"m{k}", f"b{k}"], [f"z{k}"])]
            if k < len(self.weights) - 1:
                nodes.append(helper.make_node("Relu", [f"z{k}"], [f"h{k + 1}"]))
        last = len(self.weights) - 1
        nodes += [helper.make_node("Mul", [f"z{last}", "y_sd"], ["ys"]),
                  helper.make_node("Add", ["ys", "y_mean"], ["y"])]
        graph = helper.make_graph(
            nodes, name,
            [helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, self.sizes[0]])],
            [helper.make_tensor_value_info("y", TensorProto.FLOAT, [None, self.sizes[-1]])],
            inits)
        model = helper.make_model(graph, producer_name="emostudy",
                                  opset_imports=[helper.make_opsetid("", 17)])
        model.ir_version = 8
        onnx.checker.check_model(model)
        return atomic_write_bytes(path, model.SerializeToString())


class OnnxModel:
    """An exported network, run by onnxruntime on the CPU (one thread: deterministic)."""

    def __init__(self, path: str | Path):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), opts,
                                            providers=["CPUExecutionProvider"])
        self.input = self.session.get_inputs()[0].name

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(np.asarray(x, dtype=np.float32))
        return self.session.run(None, {self.input: x})[0]
