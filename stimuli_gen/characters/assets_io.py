"""Build, store and load the characters' and actors' files.

``assets/characters/<id>/<id>.glb`` (the mesh with its morph targets and joints),
``rig.json`` (controllers, ranges, drivers) and ``poses.json`` (the seven key poses and the 52
ARKit setup poses in the character's controllers), ``visible.json`` (the triangles the study
camera can see, :mod:`stimuli_gen.characters.visibility`), and ``assets/actors/actor_<id>.glb``.
``emostudy characters build`` writes them from the authored YAML; everything else loads them.
"""

from __future__ import annotations

import json
from pathlib import Path

from emostudy.atomic import atomic_write_text
from emostudy.progress import Progress, track
from stimuli_gen.characters.catalog import (
    ACTOR_IDS,
    ASSETS,
    CHARACTER_IDS,
    Actor,
    Character,
    build_character,
    character_specs,
    face_params,
    load_actor,
)
from stimuli_gen.characters.gltf import load_glb
from stimuli_gen.characters.gltf_write import save_glb
from stimuli_gen.characters.rig import Rig
from stimuli_gen.characters.visibility import find_visible, load_visibility, save_visibility

__all__ = ["build_assets", "character", "actor", "BUILT"]

BUILT = ASSETS


def _char_dir(cid: str, root: Path) -> Path:
    return root / "characters" / cid


def build_assets(root: Path = BUILT, progress: Progress | None = None) -> list[Path]:
    """Build every character and actor from the YAML and write their files under ``root``."""
    written = []
    ids = list(CHARACTER_IDS)
    for cid in track(ids, progress, "characters"):
        ch = build_character(cid)
        d = _char_dir(cid, root)
        written.append(save_glb(ch.mesh, d / f"{cid}.glb", cid))
        written.append(ch.rig.save(d / "rig.json"))
        written.append(
            atomic_write_text(
                d / "poses.json",
                json.dumps(
                    {
                        "schema": "emostudy.poses/1",
                        "character": cid,
                        "emotions": ch.key_poses,
                        "arkit": ch.arkit_poses,
                    },
                    indent=1,
                    sort_keys=True,
                )
                + "\n",
            )
        )
        written.append(save_visibility(find_visible(ch), d / "visible.json"))
    for aid in ACTOR_IDS:
        a = load_actor(aid)
        written.append(save_glb(a.mesh, root / "actors" / f"actor_{aid}.glb", f"actor_{aid}"))
    return written


def character(cid: str, root: Path = BUILT) -> Character:
    """A built character: mesh from its .glb, rig and poses from their JSON; or an imported
    one, from the character library in use (:mod:`stimuli_gen.characters.library`)."""
    if cid not in character_specs()["characters"]:
        from stimuli_gen.characters.library import (
            LibraryError,
            find_character,
            library_dirs,
            load_library_character,
        )

        folder = find_character(cid)
        if folder is None:
            where = (
                f"not in the character library {', '.join(map(str, library_dirs()))}"
                if library_dirs()
                else "and no character library is in use (the "
                "protocol's character_library, or --library)"
            )
            raise LibraryError(
                f"unknown character {cid!r}: not one of ours ({', '.join(CHARACTER_IDS)}), {where}"
            )
        return load_library_character(folder)
    d = _char_dir(cid, root)
    if not (d / f"{cid}.glb").exists():
        raise FileNotFoundError(f"{d / (cid + '.glb')}: not built; run `emostudy characters build`")
    spec = character_specs()["characters"][cid]
    poses = json.loads((d / "poses.json").read_text(encoding="utf-8"))
    return Character(
        cid,
        spec["role"],
        spec["sex"],
        face_params(spec["face"]),
        load_glb(d / f"{cid}.glb"),
        Rig.load(d / "rig.json"),
        poses["emotions"],
        poses["arkit"],
        load_visibility(d / "visible.json"),
    )


def actor(aid: str, root: Path = BUILT) -> Actor:
    spec = character_specs()["actors"][aid]
    return Actor(
        aid, spec["sex"], face_params(spec["face"]), load_glb(root / "actors" / f"actor_{aid}.glb")
    )
