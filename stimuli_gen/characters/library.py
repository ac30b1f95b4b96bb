"""A user's character library: imported characters in a folder of their own.

``LIBRARY/<id>/`` holds what ``emostudy characters import`` wrote (``character.yaml``,
``<id>.glb``, ``rig.json``, ``poses.yaml``, ``landmarks.json``, ``visible.json``) and, after
``emostudy train --character``, ``models/`` (its adaptation network and an observer that
reads it). :func:`use_library` makes a library visible to
:func:`stimuli_gen.characters.assets_io.character` in this process and in the worker
processes it starts (through the environment variable ``EMOSTUDY_CHARACTER_LIBRARY``), so
that every step of a build finds the same characters.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import yaml

from emostudy.errors import InputError
from emostudy.userfiles import MAX_YAML_BYTES, check_yaml_aliases, read_user_text

__all__ = [
    "use_library",
    "library_dirs",
    "find_character",
    "load_library_character",
    "character_models",
    "ENV",
]

ENV = "EMOSTUDY_CHARACTER_LIBRARY"


class LibraryError(InputError):
    """A library entry that is missing or does not read."""


def use_library(path: str | Path | None) -> None:
    """Make ``path`` the character library of this process and its workers (``None``:
    none)."""
    if path is None:
        os.environ.pop(ENV, None)
        return
    path = Path(path).resolve()
    if not path.is_dir():
        raise LibraryError(
            f"{path}: no such character library (a folder made by "
            "`emostudy characters import --library`)"
        )
    os.environ[ENV] = str(path)


def library_dirs() -> list[Path]:
    return [Path(p) for p in os.environ.get(ENV, "").split(os.pathsep) if p]


def find_character(cid: str) -> Path | None:
    """The folder of imported character ``cid`` in the libraries in use, or None."""
    for lib in library_dirs():
        d = lib / cid
        if (d / "character.yaml").is_file():
            return d
    return None


def character_models(cid: str) -> Path | None:
    """The trained models of an imported character (``models/``), or None."""
    d = find_character(cid)
    return d / "models" if d is not None and (d / "models" / "config.json").is_file() else None


def load_library_character(folder: str | Path):
    """The :class:`~stimuli_gen.characters.catalog.Character` of a library folder."""
    from stimuli_gen.characters.catalog import Character
    from stimuli_gen.characters.gltf import load_glb
    from stimuli_gen.characters.rig import Rig
    from stimuli_gen.characters.visibility import load_visibility

    d = Path(folder)

    def text(name: str) -> str:  # the user edits poses.yaml: a file of theirs, checked
        t = read_user_text(d / name, str(d / name), MAX_YAML_BYTES, LibraryError)
        check_yaml_aliases(t, str(d / name), LibraryError)
        return t

    try:
        meta = yaml.safe_load(text("character.yaml"))
        poses = yaml.safe_load(text("poses.yaml"))
        marks = json.loads(text("landmarks.json"))
    except (OSError, yaml.YAMLError, json.JSONDecodeError) as exc:
        raise LibraryError(f"{d}: not a readable library character: {exc}") from None
    cid = meta["id"]
    mesh = load_glb(d / f"{cid}.glb")
    lm = np.asarray(marks["vertices"], dtype=np.int64)
    if lm.shape != (68,) or lm.min() < 0 or lm.max() >= mesh.n_vertices:
        raise LibraryError(f"{d / 'landmarks.json'}: needs 68 vertex indices of the mesh")
    mesh.landmarks = lm
    rig = Rig.load(d / "rig.json")
    for section in ("emotions", "arkit"):
        for name, pose in (poses.get(section) or {}).items():
            try:
                rig.vector(pose or {})
            except InputError as exc:
                raise LibraryError(f"{d / 'poses.yaml'}: {section}.{name}: {exc}") from None
    return Character(
        cid,
        "secondary",
        meta["sex"],
        None,
        mesh,
        rig,
        {k: dict(v or {}) for k, v in poses["emotions"].items()},
        {k: dict(v or {}) for k, v in (poses.get("arkit") or {}).items()},
        load_visibility(d / "visible.json"),
    )
