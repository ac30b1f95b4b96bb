"""The stimulus manifest contract: written by stimuli_gen, read by study_app.

A manifest is ``manifest.json`` at the top of a stimulus folder; every entry is one file with
its factor levels, relative path, sha256 and size (see docs/contracts.md).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path, PurePosixPath
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from emostudy.atomic import atomic_write_text
from emostudy.errors import InputError
from emostudy.userfiles import check_regular_file
from emostudy.vocabulary import Emotion, MediaKind, Method, Role

__all__ = [
    "MANIFEST_SCHEMA",
    "ManifestError",
    "Manifest",
    "StimulusEntry",
    "Generator",
    "stimulus_id",
    "load_manifest",
    "write_manifest",
    "missing_for_protocol",
    "needed_stimuli",
    "sha256_file",
]

MANIFEST_SCHEMA = "emostudy.stimulus-manifest/1"


class ManifestError(InputError):
    """A stimulus manifest that does not follow the contract."""


def stimulus_id(character: str, method: str, emotion: str, kind: str, actor: str) -> str:
    """The one naming rule for stimuli, shared by the generator, the app and the CSV."""
    return f"{character}-{method}-{emotion}-a{actor}-{kind}"


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class Generator(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str
    version: str
    seed: int


class StimulusEntry(BaseModel):
    model_config = ConfigDict(frozen=True, extra="allow")
    id: str
    kind: MediaKind
    role: Role
    character: str
    method: Method
    emotion: Emotion
    actor: str = Field(pattern=r"^[0-9]{2}$")
    path: str
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    bytes: int = Field(gt=0)
    mime: str
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fps: float | None = None
    frames: int | None = None

    @model_validator(mode="after")
    def _check(self) -> StimulusEntry:
        p = PurePosixPath(self.path)
        if p.is_absolute() or ".." in p.parts or "\\" in self.path:
            raise ValueError(f"path must be relative inside the folder, got {self.path!r}")
        if self.kind == "video" and (not self.fps or not self.frames):
            raise ValueError("a video entry needs fps and frames")
        expected = stimulus_id(self.character, self.method, self.emotion, self.kind, self.actor)
        if self.id != expected:
            raise ValueError(f"id must be {expected!r} for its levels, got {self.id!r}")
        return self


class Manifest(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    schema_: Literal["emostudy.stimulus-manifest/1"] = Field(alias="schema")
    generator: Generator
    inputs_sha256: str | None = None
    stimuli: tuple[StimulusEntry, ...] = Field(min_length=1)

    @model_validator(mode="after")
    def _unique(self) -> Manifest:
        seen = set()
        for e in self.stimuli:
            if e.id in seen:
                raise ValueError(f"stimulus id {e.id!r} appears twice")
            seen.add(e.id)
        return self

    def by_id(self) -> dict[str, StimulusEntry]:
        return {e.id: e for e in self.stimuli}


MAX_MANIFEST_BYTES = 64 * 1024 * 1024  # ours: about 100 kB for 184 stimuli


def load_manifest(folder: str | Path, verify: bool = True) -> Manifest:
    """Read ``folder/manifest.json``; with ``verify`` check every file's size and sha256."""
    folder = Path(folder)
    path = folder / "manifest.json"
    if path.exists():  # (a missing one is said below, with how to make it)
        check_regular_file(path, str(path), MAX_MANIFEST_BYTES, ManifestError)
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ManifestError(
            f"{path}: no stimulus manifest; build one with "
            f"`emostudy stimuli build --protocol ... --out {folder}`"
        ) from None
    except (OSError, json.JSONDecodeError) as exc:
        raise ManifestError(f"{path}: cannot read manifest: {exc}") from None
    try:
        manifest = Manifest.model_validate(raw)
    except ValidationError as exc:
        msgs = [
            f"{'.'.join(map(str, e['loc']))}: {e['msg'].removeprefix('Value error, ')}"
            for e in exc.errors()[:10]
        ]
        raise ManifestError(f"{path}: invalid manifest\n  " + "\n  ".join(msgs)) from None
    if verify:
        for e in manifest.stimuli:
            f = folder / e.path
            if not f.is_file():
                raise ManifestError(f"{path}: stimulus {e.id}: file {e.path} is missing")
            if f.stat().st_size != e.bytes or sha256_file(f) != e.sha256:
                raise ManifestError(
                    f"{path}: stimulus {e.id}: {e.path} does not match its "
                    "size/sha256 (changed after the build?)"
                )
    return manifest


def write_manifest(
    folder: str | Path, entries: list[dict], generator: dict, inputs_sha256: str | None = None
) -> Path:
    """Write ``manifest.json`` for files already in ``folder``; fills sha256 and bytes."""
    folder = Path(folder)
    full = []
    for e in entries:
        f = folder / e["path"]
        full.append({**e, "sha256": sha256_file(f), "bytes": f.stat().st_size})
    manifest = Manifest.model_validate(
        {
            "schema": MANIFEST_SCHEMA,
            "generator": generator,
            "inputs_sha256": inputs_sha256,
            "stimuli": full,
        }
    )
    text = json.dumps(
        manifest.model_dump(by_alias=True, mode="json"),
        indent=1,
        ensure_ascii=False,
        sort_keys=True,
    )
    return atomic_write_text(folder / "manifest.json", text + "\n")


def needed_stimuli(protocol) -> list:
    """The protocol's trials (practice and catch trials too) with distinct stimuli, in
    protocol order: what a stimulus folder for it must hold."""
    out: dict = {}
    for cond in protocol.levels(protocol.stimulus_kind_by):
        catch = [protocol.catch_trial(cond, c) for c in protocol.quality.catch_trials]
        for t in [*protocol.trials(cond), protocol.practice_trial(cond), *catch]:
            out.setdefault(t.stimulus_id, t)
    return list(out.values())


def missing_for_protocol(manifest: Manifest, protocol) -> list[str]:
    """Stimulus ids the protocol's trials (and practice) need that the manifest lacks."""
    have = manifest.by_id()
    return [t.stimulus_id for t in needed_stimuli(protocol) if t.stimulus_id not in have]
