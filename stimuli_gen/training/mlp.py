"""Small fully connected networks: trained with numpy, exported to ONNX, run in onnxruntime.

The paper's multi-character adaptation network (section 3.4) is an MLP with two hidden ReLU
layers trained with mini-batch SGD (batch 10, learning rate 0.01) on a square loss; the
blendshape adaptation network (section 4) is the same kind of model on other inputs; the 3D
expression transfer network (section 3.3) too, with the loss of the paper's eq. 2
(``loss="eq2"``: −Σ a′ᵢ log softmax(aᵢ), the targets a′ scaled to 0..1 by the controllers'
ranges). All are this class. Training needs nothing beyond numpy; inference at run time
goes through onnxruntime only (:class:`stimuli_gen.methods.networks.OnnxModel`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from emostudy.progress import Progress, track

__all__ = ["MLP"]


@dataclass
class MLP:
    """``sizes`` = (inputs, hidden…, outputs); ReLU between layers, linear output.

    Inputs and outputs are standardised with the training data's mean and SD, and the
    standardisation is part of the exported graph, so callers pass raw values.

    With ``loss="eq2"`` the outputs are logits whose softmax is fitted to the targets'
    proportions; eq. 2 says nothing of their sum, so the prediction is the softmax times
    the training targets' mean sum (``mass``), mapped back to the controllers' ranges.
    """

    sizes: Sequence[int]
    seed: int = 0
    loss: str = "mse"
    mass: float | None = None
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
                self.weights.append(rng.normal(0, np.sqrt(2 / a), (a, b)))  # He init
                self.biases.append(np.zeros(b))

    def scales(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x_mean, x_sd, y_mean, y_sd), which ``fit`` sets."""
        if self.x_mean is None or self.x_sd is None or self.y_mean is None or self.y_sd is None:
            raise RuntimeError("the network has not been fitted")
        return self.x_mean, self.x_sd, self.y_mean, self.y_sd

    def _forward(self, x: np.ndarray) -> list[np.ndarray]:
        acts = [x]
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            z = acts[-1] @ w + b
            acts.append(np.maximum(z, 0) if k < len(self.weights) - 1 else z)
        return acts

    def fit(
        self,
        x: np.ndarray,
        y: np.ndarray,
        epochs: int = 50,
        batch: int = 10,
        lr: float = 0.01,
        progress: Progress | None = None,
        y_range: tuple[np.ndarray, np.ndarray] | None = None,
        x_noise: np.ndarray | None = None,
        resume: int = 0,
    ) -> list[float]:
        """Mini-batch SGD on the loss; returns the loss after each epoch.

        ``y_range`` (lower, upper) is needed for eq. 2. ``x_noise`` (an SD per input,
        raw units) is added to the inputs of every batch (the blendshape network's history,
        so that it learns to recover from its own errors when run autoregressively).
        ``resume=k`` (k ≥ 1) goes on training this network on new data with its
        standardisation unchanged, with the k-th round's own shuffling (the rollout rounds of
        the blendshape network).
        """
        x, y = np.asarray(x, float), np.asarray(y, float)
        if resume:
            if self.x_mean is None or self.loss != "mse":
                raise ValueError("resume needs a network already trained on the mse loss")
            return self._sgd(
                x, (y - self.y_mean) / self.y_sd, epochs, batch, lr, progress, x_noise, resume
            )
        self.x_mean, self.x_sd = x.mean(0), _sd(x)
        if self.loss == "eq2":
            if y_range is None:
                raise ValueError("eq. 2 needs the controllers' ranges (y_range)")
            lo, hi = (np.asarray(v, float) for v in y_range)
            self.y_mean, self.y_sd = lo, np.maximum(hi - lo, 1e-8)
            ys = (y - self.y_mean) / self.y_sd
            self.mass = float(ys.sum(1).mean())
        elif self.loss == "mse":
            self.y_mean, self.y_sd = y.mean(0), _sd(y)
            ys = (y - self.y_mean) / self.y_sd
        else:
            raise ValueError(f"unknown loss {self.loss!r} (mse or eq2)")
        return self._sgd(x, ys, epochs, batch, lr, progress, x_noise)

    def _sgd(self, x, ys, epochs, batch, lr, progress, x_noise, round_: int = 0) -> list[float]:
        xs = (x - self.x_mean) / self.x_sd
        noise = None if x_noise is None else np.asarray(x_noise, float) / self.x_sd
        rng = np.random.default_rng(self.seed + 1 + 1000 * round_)
        history = []
        for _ in track(range(epochs), progress, "epochs"):
            order = rng.permutation(len(xs))
            for s in range(0, len(xs), batch):
                idx = order[s : s + batch]
                xb = (
                    xs[idx]
                    if noise is None
                    else xs[idx] + rng.normal(0, 1, (len(idx), len(noise))) * noise
                )
                acts = self._forward(xb)
                grad = self._grad(acts[-1], ys[idx]) / len(idx)
                for k in range(len(self.weights) - 1, -1, -1):
                    gw = acts[k].T @ grad
                    gb = grad.sum(0)
                    if k:
                        grad = (grad @ self.weights[k].T) * (acts[k] > 0)
                    self.weights[k] -= lr * gw
                    self.biases[k] -= lr * gb
            history.append(self._loss(self._forward(xs)[-1], ys))
            if not np.isfinite(history[-1]):
                raise FloatingPointError(
                    f"training diverged after {len(history)} epoch(s) "
                    f"(loss {history[-1]}); lower the learning rate"
                )
        return history

    def fit_rollout(
        self,
        weights: np.ndarray | Sequence[np.ndarray],
        targets: np.ndarray | Sequence[np.ndarray],
        history: int,
        start: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        epochs: int,
        lr: float,
        batch: int = 16,
        weights_noise: np.ndarray | None = None,
        smoothness: float = 0.0,
        progress: Progress | None = None,
    ) -> list[float]:
        """Train the network as it runs: on its own rollouts, by backpropagation through
        time (the loss of the whole rolled-out sequence, not of each step given the
        history it happens to have).

        ``weights`` K × T × W (a frame's ARKit weights) and ``targets`` K × T × N are K
        takes of one length, or lists of such arrays, one per length (each batch is taken
        from one of them; the batches of all come in a shuffled order; a list of one array
        trains as that array does). The rollout is that of ``mlp_onnx.rollout_graph``
        (``start`` before the first frame, each output clamped to [lower, upper] before it is fed
        back). The loss is the mean square error of the clamped outputs in the targets'
        standardised units, plus ``smoothness`` × that of their second difference. Adam
        (β 0.9, 0.999) on mini-batches of ``batch`` takes, the rate falling linearly to 0
        over the epochs (the held-out error moves from one epoch to the next at a fixed
        rate), the gradient's norm clipped at 1; ``weights_noise`` (an SD per ARKit input,
        raw units) is added to every batch's weights. The
        standardisation is kept. Returns the mean loss per epoch.
        """
        if self.x_mean is None or self.loss != "mse":
            raise ValueError("fit_rollout goes on training a network trained on the mse loss")
        one = isinstance(weights, np.ndarray)
        w_groups = [np.asarray(w, float) for w in ([weights] if one else weights)]
        y_groups = [np.asarray(y, float) for y in ([targets] if one else targets)]
        if len(w_groups) != len(y_groups):
            raise ValueError(f"{len(w_groups)} groups of weights, {len(y_groups)} of targets")
        n_out = self.sizes[-1]
        for w_all, y_all in zip(w_groups, y_groups, strict=True):
            k, t_len, n_w = w_all.shape
            if n_w + history * n_out != self.sizes[0] or y_all.shape != (k, t_len, n_out):
                raise ValueError(
                    f"{self.sizes[0]} inputs are not {n_w} weights and {history}"
                    f" × {n_out} history, or the targets are not K × T × {n_out}"
                )
        k_takes = sum(len(w) for w in w_groups)
        lower, upper = np.asarray(lower, float), np.asarray(upper, float)
        rng = np.random.default_rng(self.seed + 7919)
        params = [*self.weights, *self.biases]
        moments = [(np.zeros_like(p), np.zeros_like(p)) for p in params]
        beta1, beta2, step = 0.9, 0.999, 0
        n_steps = epochs * sum(-(-len(w) // batch) for w in w_groups)
        history_loss = []
        for _ in track(range(epochs), progress, "rollout epochs"):
            batches = [
                (g, order[s : s + batch])
                for g, order in enumerate(rng.permutation(len(w)) for w in w_groups)
                for s in range(0, len(order), batch)
            ]
            if len(w_groups) > 1:  # one length keeps the single array's draws
                batches = [batches[i] for i in rng.permutation(len(batches))]
            total = 0.0
            for group, idx in batches:
                w = w_groups[group][idx]
                if weights_noise is not None:
                    w = w + rng.normal(0, 1, w.shape) * weights_noise
                loss, grads = self._rollout_grad(
                    w, y_groups[group][idx], history, start, lower, upper, smoothness
                )
                total += loss * len(idx)
                norm = np.sqrt(sum(float(np.sum(g * g)) for g in grads))
                scale = min(1.0, 1.0 / max(norm, 1e-12))
                rate = lr * (1 - step / n_steps)
                step += 1
                for p, g, (m, v) in zip(params, grads, moments, strict=True):
                    g = g * scale
                    m *= beta1
                    m += (1 - beta1) * g
                    v *= beta2
                    v += (1 - beta2) * g * g
                    p -= rate * (m / (1 - beta1**step)) / (np.sqrt(v / (1 - beta2**step)) + 1e-8)
            history_loss.append(total / k_takes)
            if not np.isfinite(history_loss[-1]):
                raise FloatingPointError(
                    f"rollout training diverged after {len(history_loss)} epoch(s); lower the rate"
                )
        return history_loss

    def _rollout_grad(
        self,
        w: np.ndarray,
        y: np.ndarray,
        history: int,
        start: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        smoothness: float,
    ) -> tuple[float, list[np.ndarray]]:
        """(loss, its gradient for weights then biases) of one batch of rollouts."""
        x_mean, x_sd, y_mean, y_sd = self.scales()
        b, t_len, n_w = w.shape
        n_out = self.sizes[-1]
        past = [np.tile(np.asarray(start, float), (b, 1))] * history
        steps, outs = [], np.empty((b, t_len, n_out))
        for t in range(t_len):
            x = np.hstack([w[:, t], *past])
            acts = self._forward((x - x_mean) / x_sd)
            raw = acts[-1] * y_sd + y_mean
            out = np.clip(raw, lower, upper)
            steps.append((acts, (raw > lower) & (raw < upper)))
            outs[:, t] = out
            past = [out, *past[:-1]]
        # The loss in standardised units; d loss / d output per frame, before recurrence.
        err = (outs - y) / y_sd
        n = b * t_len * n_out
        loss = float(np.sum(err**2)) / n
        g_out = 2 * err / y_sd / n
        if smoothness and t_len > 2:
            d2 = (outs[:, 2:] - 2 * outs[:, 1:-1] + outs[:, :-2]) / y_sd
            loss += smoothness * float(np.sum(d2**2)) / n
            g2 = 2 * smoothness * d2 / y_sd / n
            g_out[:, 2:] += g2
            g_out[:, 1:-1] -= 2 * g2
            g_out[:, :-2] += g2
        gw = [np.zeros_like(a) for a in self.weights]
        gb = [np.zeros_like(a) for a in self.biases]
        for t in range(t_len - 1, -1, -1):
            acts, inside = steps[t]
            grad = g_out[:, t] * inside * y_sd  # d loss / d network output
            for k in range(len(self.weights) - 1, -1, -1):
                gw[k] += acts[k].T @ grad
                gb[k] += grad.sum(0)
                grad = grad @ self.weights[k].T
                if k:
                    grad *= acts[k] > 0
            g_x = grad / x_sd
            # Output t - j fed this step's j-th history slot.
            for j in range(1, history + 1):
                if t - j >= 0:
                    g_out[:, t - j] += g_x[:, n_w + (j - 1) * n_out : n_w + j * n_out]
        return loss, [*gw, *gb]

    def _grad(self, out: np.ndarray, target: np.ndarray) -> np.ndarray:
        """d loss / d output, per sample."""
        if self.loss == "eq2":
            return target.sum(1, keepdims=True) * _softmax(out) - target
        return 2 * (out - target)

    def _loss(self, out: np.ndarray, target: np.ndarray) -> float:
        if self.loss == "eq2":
            logp = out - out.max(1, keepdims=True)
            logp -= np.log(np.exp(logp).sum(1, keepdims=True))
            return float(np.mean(-(target * logp).sum(1)))
        return float(np.mean((out - target) ** 2))

    def predict(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        out = self._forward((x - self.x_mean) / self.x_sd)[-1]
        if self.loss == "eq2":
            out = _softmax(out) * self.mass
        return out * self.y_sd + self.y_mean

    def to_onnx(self, path: str | Path, name: str = "mlp") -> Path:
        """The network (with its standardisation) as an ONNX graph: input ``x`` → ``y``."""
        from stimuli_gen.training.mlp_onnx import mlp_graph

        return mlp_graph(self, path, name)


def _sd(a: np.ndarray) -> np.ndarray:
    """Column SDs for standardising; 1 for constant columns (centred, not blown up)."""
    sd = a.std(0)
    return np.where(sd < 1e-6, 1.0, sd)


def _softmax(z: np.ndarray) -> np.ndarray:
    e = np.exp(z - z.max(1, keepdims=True))
    return e / e.sum(1, keepdims=True)
