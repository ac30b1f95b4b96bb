"""An unchanged stimulus set is reused: the hash of everything a build reads (the
manifest's ``inputs_sha256``), and the test of an existing folder against it."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

from emostudy.manifest import ManifestError, load_manifest
from stimuli_gen.characters.catalog import ASSETS
from stimuli_gen.characters.library import find_character

__all__ = ["inputs_sha256", "reusable"]


def _hash_files(h, root: Path, paths: list[Path]) -> None:
    for p in sorted(paths):
        h.update(str(p.relative_to(root)).encode())
        h.update(hashlib.sha256(p.read_bytes()).digest())


def inputs_sha256(
    needed, models_dir: Path, performances: Path, recordings: dict, settings, generator: dict
) -> str:
    """What the set is made from (the manifest's ``inputs_sha256``): the stimuli, settings,
    models, character assets, tracker models (when tracking) and recordings."""
    h = hashlib.sha256()
    h.update(
        json.dumps(
            {
                "generator": generator,
                "settings": asdict(settings),
                "stimuli": [t.stimulus_id for t in needed],
            }
        ).encode()
    )
    _hash_files(h, models_dir, [p for p in models_dir.iterdir() if p.is_file()])
    _hash_files(h, ASSETS, [p for p in ASSETS.rglob("*") if p.is_file()])
    for cid in sorted({t.character for t in needed}):
        folder = find_character(cid)  # an imported character: its files and models
        if folder is not None:
            _hash_files(h, folder.parent, [p for p in folder.rglob("*") if p.is_file()])
    if settings.track:
        from stimuli_gen.frontend.tracker import TRACKER_DIR

        _hash_files(h, TRACKER_DIR, [p for p in TRACKER_DIR.iterdir() if p.is_file()])
    rec_files = [
        p
        for mp4 in recordings.values()
        for p in (
            _with_names_file(mp4)
            if settings.track
            else (mp4, mp4.with_suffix(".csv"), mp4.with_name(mp4.stem + ".landmarks.csv"))
        )
    ]
    _hash_files(h, performances, rec_files)
    return h.hexdigest()


def _with_names_file(path: Path) -> tuple[Path, ...]:
    """A recording and, for a ``.npy`` of weights, the names file that says its columns."""
    if path.suffix.lower() != ".npy":
        return (path,)
    return (
        path,
        *(
            p
            for p in (path.with_suffix(".names.json"), path.with_suffix(".names.txt"))
            if p.is_file()
        ),
    )


def reusable(out: Path, inputs: str):
    """The manifest of a complete folder made from the same inputs whose files verify, else
    ``None``."""
    if not (out / "manifest.json").is_file():
        return None
    try:
        old = load_manifest(out, verify=True)
    except ManifestError:
        return None
    return old if old.inputs_sha256 == inputs else None
