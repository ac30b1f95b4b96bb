"""What every method shares: a human take, one frame of a face, and the method interface.

A method drives characters from a human face. It is one object with two ways in (river's
shape): ``start()`` then ``step(frame)`` per frame of a stream (``emostudy live``), and
``run(take)`` for a whole recorded take (``stimuli build``, the metrics, the benchmarks).
Both give ``{character id: controller values}``, clamped to the rigs' ranges.

A new method is one subclass with a ``name``, in a module of this package: it registers
itself in :data:`METHOD_CLASSES`, where the build, ``live`` and the benchmarks find it (for
a protocol to use it, its name must be one of the study's words,
``emostudy.vocabulary.METHODS``).
"""

from __future__ import annotations

import importlib
import pkgutil
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = [
    "Take",
    "Frame",
    "Method",
    "METHOD_CLASSES",
    "OUTPUT_FPS",
    "output_frames",
    "make_method",
    "available_methods",
]

OUTPUT_FPS = 24.0


@dataclass
class Take:
    """One human recording as the methods read it.

    ``inputs(indices)`` gives the human-face classifier's 64² grey face inputs of those
    source frames (``snapshots.face_input``: from a decoded video, or rendered);
    ``landmarks`` are the 68 points per source frame, in the 512² study frame.
    """

    weights: np.ndarray  # T × 52 ARKit weights at ``fps``
    landmarks: np.ndarray  # T × 68 × 2 pixels (512² frame)
    inputs: Callable[[np.ndarray], np.ndarray]  # frame indices → K × 64 × 64 uint8 faces
    fps: float
    name: str = ""
    tracked: bool = False  # landmarks from the face tracker, not from a render

    @property
    def duration(self) -> float:
        return len(self.weights) / self.fps


@dataclass
class Frame:
    """One frame of a face, as a stream gives it: what a method's ``step`` reads.

    A method says which fields it needs in ``Method.reads``; a caller may leave the others
    ``None`` (the live pipeline registers the image only for methods that read it).
    """

    weights: np.ndarray  # 52 ARKit weights
    landmarks: np.ndarray | None = None  # 68 × 2 points in the 512² study frame
    image: np.ndarray | None = None  # 64 × 64 grey face input (snapshots.face_input)
    tracked: bool = False  # landmarks from the face tracker


def output_frames(n_source: int, source_fps: float, fps: float = OUTPUT_FPS) -> np.ndarray:
    """Times (s) of the output frames of a take of ``n_source`` frames: 0, 1/fps, … up to
    its last frame (the grid ``BlendshapeTrack.resample`` uses)."""
    last = (n_source - 1) / source_fps
    return np.arange(int(np.floor(last * fps + 1e-9)) + 1) / fps


METHOD_CLASSES: dict[str, type[Method]] = {}
"""Every method by its name (filled as the method classes are defined)."""


class Method(ABC):
    """The interface of a method; see the module docstring.

    ``models`` are the trained networks (:class:`stimuli_gen.methods.Models`),
    ``characters`` the characters to drive (default: the models' primary and secondaries),
    ``fps`` the output rate of ``run``.
    """

    name: ClassVar[str]
    reads: ClassVar[frozenset[str]] = frozenset({"weights"})

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:
            # A method with a name is a concrete one: it fails here, where it is defined,
            # not when a build first calls what it lacks.
            missing = [
                m
                for m in ("step", "run")
                if getattr(getattr(cls, m), "__isabstractmethod__", False)
            ]
            if missing:
                raise TypeError(
                    f"method {cls.name!r} ({cls.__qualname__}) does not define "
                    f"{' or '.join(missing)}"
                )
            METHOD_CLASSES[cls.name] = cls

    def __init__(self, models, characters: Sequence[str] | None = None, fps: float = OUTPUT_FPS):
        self.models = models
        self.characters = list(characters or [models.primary, *models.secondaries])
        self.fps = fps

    @classmethod
    def from_settings(cls, models, characters: Sequence[str] | None, settings) -> Method:
        """The method as a build's settings ask for it (``settings.fps``, options)."""
        return cls(models, characters, fps=settings.fps)

    def start(self) -> None:  # noqa: B027 (optional: a method without state keeps none)
        """Begin a stream: forget what earlier frames left (history, smoothing)."""

    @abstractmethod
    def step(self, frame: Frame) -> dict[str, np.ndarray]:
        """One frame → each character's controller vector."""

    @abstractmethod
    def run(self, take: Take) -> dict[str, np.ndarray]:
        """A whole take → each character's T × C controllers at ``fps``."""


def make_method(
    name: str, models, characters: Sequence[str] | None = None, settings=None
) -> Method:
    """The method called ``name`` (a key of :data:`METHOD_CLASSES`)."""
    if name not in METHOD_CLASSES:
        _import_every_method()
    if name not in METHOD_CLASSES:
        raise ValueError(f"unknown method {name!r} (one of {', '.join(METHOD_CLASSES)})")
    cls = METHOD_CLASSES[name]
    if settings is None:
        return cls(models, characters)
    return cls.from_settings(models, characters, settings)


def available_methods() -> list[str]:
    """The names of every method this package defines, in the study's order."""
    from emostudy.vocabulary import METHODS

    _import_every_method()
    order = {m: k for k, m in enumerate(METHODS)}
    return sorted(METHOD_CLASSES, key=lambda m: (order.get(m, len(order)), m))


def _import_every_method() -> None:
    # Each module of this package that defines a Method subclass registers it on import.
    package = __name__.rsplit(".", 1)[0]
    for info in pkgutil.iter_modules(importlib.import_module(package).__path__):
        importlib.import_module(f"{package}.{info.name}")
