"""The expression classification network (paper section 3.2): a small CNN on 64² grey faces.

Trained first on the human expression set, then fine-tuned on the characters' renders
(CED-2D), as the paper trains DeepExpr's network on HED and fine-tunes it on CED-2D. Its
outputs are the seven emotion probabilities (the Jensen–Shannon step of the two-step
filter) and the 512-d activation of its fully connected layer (the paper's "emotion feature
vector").

Layers: conv 5×5 ×16 → ReLU → max-pool 2 → conv 3×3 ×32 → ReLU → pool → conv 3×3 ×64 → ReLU
→ pool → FC 4096→512 → ReLU (the embedding) → FC 512→7 → softmax.

PyTorch (the ``train`` extra) trains it; ``export_onnx`` writes the graph by hand from the
weights, and :class:`stimuli_gen.methods.networks.ExpressionClassifier` runs it in
onnxruntime, which is all run time needs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_write_bytes
from emostudy.progress import Progress, track
from emostudy.vocabulary import EMOTIONS
from stimuli_gen.render.snapshots import INPUT_SIZE

__all__ = [
    "build_network",
    "train_classifier",
    "train_observer",
    "export_onnx",
    "torch_outputs",
    "fit",
    "EMBEDDING",
    "load_onnx",
    "finetune",
]

EMBEDDING = 512
_MEAN, _SD = 0.5, 0.25  # pixel standardisation (after /255), inside the graph


def build_network(seed: int = 0):
    """The untrained network (a ``torch.nn.Sequential``), seeded."""
    import torch
    from torch import nn

    torch.manual_seed(seed)
    return nn.Sequential(
        nn.Conv2d(1, 16, 5, padding=2),
        nn.ReLU(),
        nn.MaxPool2d(2),
        nn.Conv2d(16, 32, 3, padding=1),
        nn.ReLU(),
        nn.MaxPool2d(2),
        nn.Conv2d(32, 64, 3, padding=1),
        nn.ReLU(),
        nn.MaxPool2d(2),
        nn.Flatten(),
        nn.Linear(64 * (INPUT_SIZE // 8) ** 2, EMBEDDING),
        nn.ReLU(),
        nn.Linear(EMBEDDING, len(EMOTIONS)),
    )


def _tensor(images: np.ndarray):
    import torch

    x = torch.from_numpy(np.ascontiguousarray(images, dtype=np.float32) / 255.0)
    return ((x - _MEAN) / _SD).unsqueeze(1)


def fit(
    net,
    parameters,
    logits,
    x,
    labels: np.ndarray,
    epochs: int,
    lr: float,
    seed: int,
    progress: Progress | None,
    desc: str,
    penalty=None,
    flip: bool = False,
) -> list[float]:
    """Adam on cross-entropy (+ ``penalty()``), mini-batches of 64 in a seeded order, each
    batch shifted by up to 2 px (and mirrored half the time with ``flip``): the one
    training loop of the expression networks. ``logits(batch)`` is the network's output
    before the softmax; ``x`` a tensor whose last two axes are the image. Returns the mean
    loss per epoch."""
    import torch

    gen = torch.Generator().manual_seed(seed)
    y = torch.from_numpy(np.asarray(labels, dtype=np.int64))
    opt = torch.optim.Adam(parameters, lr=lr)
    loss_fn = torch.nn.CrossEntropyLoss()
    history = []
    for _ in track(range(epochs), progress, desc, epochs):
        net.train()
        order = torch.randperm(len(x), generator=gen)
        total = 0.0
        for s in range(0, len(x), 64):
            idx = order[s : s + 64]
            xb = x[idx]
            if flip and bool(torch.rand(1, generator=gen) < 0.5):  # faces mirror well
                xb = torch.flip(xb, dims=(-1,))
            # Shifts of up to 2 px: the faces are framed alike, but not to the pixel.
            dx, dy = (int(v) for v in torch.randint(-2, 3, (2,), generator=gen))
            xb = torch.roll(xb, shifts=(dy, dx), dims=(-2, -1))
            opt.zero_grad()
            loss = loss_fn(logits(xb), y[idx])
            if penalty is not None:
                loss = loss + penalty()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        history.append(total / len(x))
    net.eval()
    return history


def _fit(
    net,
    images: np.ndarray,
    labels: np.ndarray,
    epochs: int,
    lr: float,
    seed: int,
    progress: Progress | None,
    desc: str,
) -> list[float]:
    return fit(
        net, net.parameters(), net, _tensor(images), labels, epochs, lr, seed, progress, desc
    )


def train_classifier(
    human_images: np.ndarray,
    human_labels: np.ndarray,
    character_images: np.ndarray,
    character_labels: np.ndarray,
    seed: int = 0,
    epochs: tuple[int, int] = (8, 4),
    progress: Progress | None = None,
):
    """Train on the human set, then fine-tune on character renders (lower rate).

    Returns ``(network, {"pretrain": losses, "finetune": losses})``.
    """
    import torch

    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    net = build_network(seed)
    hist = {
        "pretrain": _fit(
            net,
            human_images,
            human_labels,
            epochs[0],
            1e-3,
            seed,
            progress,
            "classifier: human set",
        )
    }
    hist["finetune"] = _fit(
        net,
        character_images,
        character_labels,
        epochs[1],
        3e-4,
        seed + 1,
        progress,
        "classifier: fine-tune on CED-2D",
    )
    return net, hist


def train_observer(
    images: np.ndarray,
    labels: np.ndarray,
    seed: int = 1,
    epochs: int = 6,
    progress: Progress | None = None,
):
    """A second classifier, from scratch on character renders only (for ``stimuli
    metrics``: an observer that had no part in making the stimuli)."""
    import torch

    torch.use_deterministic_algorithms(True)
    net = build_network(seed)
    _fit(net, images, labels, epochs, 1e-3, seed, progress, "observer classifier")
    return net


def load_onnx(path: str | Path):
    """The network of an ONNX file written by :func:`export_onnx`, back in PyTorch (to
    fine-tune it: ``emostudy train --character``)."""
    import onnx
    import torch
    from onnx import numpy_helper

    weights = {t.name: numpy_helper.to_array(t) for t in onnx.load(str(path)).graph.initializer}
    net = build_network(0)
    layers = [m for m in net if m.__class__.__name__ in ("Conv2d", "Linear")]
    names = [("cw0", "cb0"), ("cw1", "cb1"), ("cw2", "cb2"), ("fw1", "fb1"), ("fw2", "fb2")]
    with torch.no_grad():
        for layer, (w, b) in zip(layers, names, strict=True):
            layer.weight.copy_(torch.from_numpy(weights[w].copy()))
            layer.bias.copy_(torch.from_numpy(weights[b].copy()))
    net.eval()
    return net


def finetune(
    net,
    images: np.ndarray,
    labels: np.ndarray,
    seed: int,
    epochs: int,
    lr: float = 3e-4,
    progress: Progress | None = None,
    desc: str = "fine-tune",
) -> list[float]:
    """More epochs of ``net`` on ``images`` (the fine-tuning step's rate)."""
    import torch

    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    return _fit(net, images, labels, epochs, lr, seed, progress, desc)


def torch_outputs(net, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(probabilities, embeddings) computed by PyTorch (to check the ONNX export)."""
    import torch

    with torch.no_grad():
        x = _tensor(images)
        emb = net[:-1](x)
        probs = torch.softmax(net[-1](emb), dim=1)
    return probs.numpy(), emb.numpy()


def export_onnx(net, path: str | Path) -> Path:
    """The trained network as ONNX: input ``image`` (N × 64 × 64 grey levels 0–255, float),
    outputs ``probs`` (N × 7) and ``embedding`` (N × 512)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    layers = [m for m in net if m.__class__.__name__ in ("Conv2d", "Linear")]
    inits, nodes = [], []

    def const(name: str, a, dtype=np.float32) -> str:
        inits.append(numpy_helper.from_array(np.asarray(a, dtype=dtype), name))
        return name

    nodes += [
        helper.make_node("Unsqueeze", ["image", const("axes", [1], np.int64)], ["x4"]),
        helper.make_node("Mul", ["x4", const("inv255", 1 / 255.0)], ["x01"]),
        helper.make_node("Sub", ["x01", const("mean", _MEAN)], ["xc"]),
        helper.make_node("Div", ["xc", const("sd", _SD)], ["h0"]),
    ]
    h = "h0"
    for k, conv in enumerate(layers[:3]):
        w = conv.weight.detach().numpy()
        pad = conv.padding[0]
        nodes += [
            helper.make_node(
                "Conv",
                [h, const(f"cw{k}", w), const(f"cb{k}", conv.bias.detach().numpy())],
                [f"c{k}"],
                kernel_shape=list(w.shape[2:]),
                pads=[pad] * 4,
            ),
            helper.make_node("Relu", [f"c{k}"], [f"r{k}"]),
            helper.make_node("MaxPool", [f"r{k}"], [f"p{k}"], kernel_shape=[2, 2], strides=[2, 2]),
        ]
        h = f"p{k}"
    fc1, fc2 = layers[3], layers[4]
    nodes += [
        helper.make_node("Flatten", [h], ["flat"], axis=1),
        helper.make_node(
            "Gemm",
            [
                "flat",
                const("fw1", fc1.weight.detach().numpy()),
                const("fb1", fc1.bias.detach().numpy()),
            ],
            ["f1"],
            transB=1,
        ),
        helper.make_node("Relu", ["f1"], ["embedding"]),
        helper.make_node(
            "Gemm",
            [
                "embedding",
                const("fw2", fc2.weight.detach().numpy()),
                const("fb2", fc2.bias.detach().numpy()),
            ],
            ["logits"],
            transB=1,
        ),
        helper.make_node("Softmax", ["logits"], ["probs"], axis=1),
    ]
    graph = helper.make_graph(
        nodes,
        "expression_classifier",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [None, INPUT_SIZE, INPUT_SIZE])],
        [
            helper.make_tensor_value_info("probs", TensorProto.FLOAT, [None, len(EMOTIONS)]),
            helper.make_tensor_value_info("embedding", TensorProto.FLOAT, [None, EMBEDDING]),
        ],
        inits,
    )
    model = helper.make_model(
        graph, producer_name="emostudy", opset_imports=[helper.make_opsetid("", 17)]
    )
    model.ir_version = 8
    onnx.checker.check_model(model)
    return atomic_write_bytes(path, model.SerializeToString())
