"""What the steps of one training share: the run (where it writes, the settings, the
metrics), a network to fit as a job for the process pool, and the error measures."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from emostudy.atomic import atomic_write_text
from emostudy.parallel import run_jobs
from emostudy.progress import Progress
from stimuli_gen.training.mlp import MLP

if TYPE_CHECKING:
    from stimuli_gen.training.train import TrainConfig

__all__ = ["Run", "FitJob", "fit", "split", "controls_error", "PRIMARY", "SECONDARIES"]

# The characters the full training makes networks for: solution 1 transfers to the primary,
# the adaptation networks carry the primary's controllers to the secondaries.
PRIMARY = "nova"
SECONDARIES = ("tess", "bruno", "kip")


@dataclass(frozen=True)
class FitJob:
    """One MLP to train (picklable, for the process pool): its layer sizes, seed, data and
    the SGD settings of :meth:`MLP.fit`."""

    sizes: tuple[int, ...]
    seed: int
    x: np.ndarray
    y: np.ndarray
    epochs: int
    lr: float
    loss: str = "mse"
    batch: int = 10
    y_range: tuple[np.ndarray, np.ndarray] | None = None
    x_noise: np.ndarray | None = None


def fit(job: FitJob) -> MLP:
    """Worker: the job's network, trained."""
    net = MLP(job.sizes, seed=job.seed, loss=job.loss)
    net.fit(
        job.x,
        job.y,
        epochs=job.epochs,
        batch=job.batch,
        lr=job.lr,
        y_range=job.y_range,
        x_noise=job.x_noise,
    )
    return net


@dataclass
class Run:
    """One training in progress: its temporary models folder ``tmp``, the settings, what
    config.json holds so far (``config``; ``files`` are its file names) and the metrics."""

    tmp: Path
    cfg: TrainConfig
    progress: Progress | None
    log: Callable[[str], None]
    files: dict[str, str]
    metrics: dict[str, Any]
    config: dict[str, Any]

    def write_config(self) -> None:
        """config.json as it stands, so that :class:`Models` can load the folder mid-run."""
        atomic_write_text(self.tmp / "config.json", json.dumps(self.config))

    def fit(self, jobs: Sequence[FitJob]) -> list[MLP]:
        return run_jobs(fit, list(jobs), self.cfg.workers)

    def path(self, name: str) -> Path:
        return self.tmp / self.files[name]


def split(n: int, fraction: float) -> np.ndarray:
    """A boolean test mask: the last ``fraction`` of rows (samples are already shuffled)."""
    test = np.zeros(n, dtype=bool)
    test[int(round(n * (1 - fraction))) :] = True
    return test


def controls_error(
    pred: np.ndarray, true: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> dict[str, float]:
    """Errors in units of each controller's range: mean squared (the paper's "L2 test
    error" per controller) and RMS."""
    d = (pred - true) / np.maximum(upper - lower, 1e-9)
    return {"mse_per_controller": float(np.mean(d**2)), "rmse": float(np.sqrt(np.mean(d**2)))}
