"""ONNX graphs of an :class:`~stimuli_gen.training.mlp.MLP`: the network with its
standardisation (``mlp_graph``), and the autoregressive rollout of a whole sequence in one
``Scan`` (``rollout_graph``). Opset 17, IR 8, checked by onnx before they are written."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from emostudy.atomic import atomic_write_bytes

if TYPE_CHECKING:
    from stimuli_gen.training.mlp import MLP

__all__ = ["mlp_graph", "rollout_graph"]


def _nodes(net: MLP, x: str, y: str, prefix: str = "") -> tuple[list, list]:
    """(nodes, initializers) computing ``y`` from ``x`` (standardisation included);
    every name they make starts with ``prefix``."""
    from onnx import helper, numpy_helper

    def n(name: str) -> str:
        return prefix + name

    def const(name: str, a: np.ndarray | float):
        return numpy_helper.from_array(np.asarray(a, dtype=np.float32), n(name))

    inits = [
        const(k, a) for k, a in zip(("x_mean", "x_sd", "y_mean", "y_sd"), net.scales(), strict=True)
    ]
    nodes = [
        helper.make_node("Sub", [x, n("x_mean")], [n("xc")]),
        helper.make_node("Div", [n("xc"), n("x_sd")], [n("h0")]),
    ]
    for k, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
        inits += [const(f"W{k}", w), const(f"b{k}", b)]
        nodes += [
            helper.make_node("MatMul", [n(f"h{k}"), n(f"W{k}")], [n(f"m{k}")]),
            helper.make_node("Add", [n(f"m{k}"), n(f"b{k}")], [n(f"z{k}")]),
        ]
        if k < len(net.weights) - 1:
            nodes.append(helper.make_node("Relu", [n(f"z{k}")], [n(f"h{k + 1}")]))
    last = len(net.weights) - 1
    if net.loss == "eq2":
        if net.mass is None:
            raise RuntimeError("an eq. 2 network has its mass from fit")
        inits.append(const("mass", net.mass))
        nodes += [
            helper.make_node("Softmax", [n(f"z{last}")], [n("sm")], axis=-1),
            helper.make_node("Mul", [n("sm"), n("mass")], [n(f"u{last}")]),
        ]
        last_out = n(f"u{last}")
    else:
        last_out = n(f"z{last}")
    nodes += [
        helper.make_node("Mul", [last_out, n("y_sd")], [n("ys")]),
        helper.make_node("Add", [n("ys"), n("y_mean")], [y]),
    ]
    return nodes, inits


def mlp_graph(net: MLP, path: str | Path, name: str = "mlp") -> Path:
    """The network (with its standardisation) as an ONNX graph: input ``x`` → ``y``."""
    from onnx import TensorProto, helper

    nodes, inits = _nodes(net, "x", "y")
    graph = helper.make_graph(
        nodes,
        name,
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, net.sizes[0]])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [None, net.sizes[-1]])],
        inits,
    )
    return _save(graph, path)


def rollout_graph(
    net: MLP,
    path: str | Path,
    history: int,
    lower: np.ndarray,
    upper: np.ndarray,
    start: np.ndarray,
    name: str = "rollout",
) -> Path:
    """The network run autoregressively over a whole sequence, in one ONNX Scan.

    The inputs of step t are ``[w_t, y_{t-1}, …, y_{t-history}]`` (newest first; before
    the sequence, ``start`` stands for the earlier outputs); each output is clamped to
    [lower, upper] before it is fed back. Input ``weights`` (T × W, T ≥ 1) → output
    ``y`` (T × N). One call per sequence keeps the per-frame cost to the arithmetic.
    """
    from onnx import TensorProto, helper, numpy_helper

    n_out = net.sizes[-1]
    n_w = net.sizes[0] - history * n_out
    if n_w <= 0:
        raise ValueError(
            f"{net.sizes[0]} inputs leave none for the weights beside {history} × {n_out} history"
        )

    def const(n: str, a, dtype=np.float32):
        return numpy_helper.from_array(np.asarray(a, dtype=dtype), n)

    def shift(state: str, new: str, tag: str, out: str) -> list:
        """``out`` = [new, state without its oldest entry] (newest first)."""
        return [
            helper.make_node("Slice", [state, "zero", f"keep{tag}", "axis0"], [f"older{tag}"]),
            helper.make_node("Concat", [new, f"older{tag}"], [out], axis=0),
        ]

    mlp_nodes, mlp_inits = _nodes(net, "x2", "yraw")
    body_nodes = [
        helper.make_node("Concat", ["w_t", "past_in"], ["x1"], axis=0),
        helper.make_node("Unsqueeze", ["x1", "axis0"], ["x2"]),
        *mlp_nodes,
        helper.make_node("Max", ["yraw", "lower"], ["ylo"]),
        helper.make_node("Min", ["ylo", "upper"], ["y2"]),
        helper.make_node("Squeeze", ["y2", "axis0"], ["y_t"]),
        *shift("past_in", "y_t", "", "past_out"),
        helper.make_node("Identity", ["y_t"], ["y_out"]),
    ]
    body_inits = [
        *mlp_inits,
        const("lower", lower),
        const("upper", upper),
        const("axis0", [0], np.int64),
        const("zero", [0], np.int64),
        const("keep", [(history - 1) * n_out], np.int64),
    ]
    n_past = history * n_out
    body = helper.make_graph(
        body_nodes,
        f"{name}_step",
        [
            helper.make_tensor_value_info("past_in", TensorProto.FLOAT, [n_past]),
            helper.make_tensor_value_info("w_t", TensorProto.FLOAT, [n_w]),
        ],
        [
            helper.make_tensor_value_info("past_out", TensorProto.FLOAT, [n_past]),
            helper.make_tensor_value_info("y_out", TensorProto.FLOAT, [n_out]),
        ],
        body_inits,
    )
    scan = helper.make_node(
        "Scan", ["past0", "weights"], ["past_end", "y"], body=body, num_scan_inputs=1
    )
    graph = helper.make_graph(
        [scan],
        name,
        [helper.make_tensor_value_info("weights", TensorProto.FLOAT, [None, n_w])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [None, n_out])],
        [const("past0", np.tile(np.asarray(start, float), history))],
    )
    return _save(graph, path)


def _save(graph, path: str | Path) -> Path:
    import onnx
    from onnx import helper

    model = helper.make_model(
        graph, producer_name="emostudy", opset_imports=[helper.make_opsetid("", 17)]
    )
    model.ir_version = 8
    onnx.checker.check_model(model)
    return atomic_write_bytes(path, model.SerializeToString())
