"""Stimuli from a built manifest, served by opaque key with HTTP range requests.

The URL carries an HMAC of the manifest id, never a path or the id itself: no part of the
URL reaches the disk, and a participant cannot read the method or intended emotion from it.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
from dataclasses import dataclass, field
from pathlib import Path

from flask import Blueprint, abort, current_app, send_file

from emostudy.manifest import (
    Manifest,
    ManifestError,
    StimulusEntry,
    load_manifest,
    missing_for_protocol,
    sha256_file,
)
from emostudy.protocol import Protocol

__all__ = ["StimulusStore", "bp"]

bp = Blueprint("stimuli", __name__)


@dataclass
class StimulusStore:
    """The manifest the app serves from, and why sessions cannot start when it is unusable."""

    folder: Path | None
    secret: bytes
    manifest: Manifest | None = None
    problem: str | None = None
    _by_key: dict[str, StimulusEntry] = field(default_factory=dict)
    _key_of: dict[str, str] = field(default_factory=dict)
    _stat: dict[str, tuple[int, int]] = field(default_factory=dict)  # id → (size, mtime_ns)
    changed: dict[str, str] = field(default_factory=dict)  # id → what is wrong

    def path_of(self, entry: StimulusEntry) -> Path:
        # Entries come from the folder's manifest, so a store with entries has a folder.
        if self.folder is None:
            raise LookupError(f"no stimulus folder holds {entry.id}")
        return self.folder / entry.path

    @classmethod
    def open(
        cls, folder: str | Path | None, protocol: Protocol, secret: bytes, verify: bool = True
    ) -> StimulusStore:
        store = cls(Path(folder).resolve() if folder else None, secret)
        how = (
            "build one with `emostudy stimuli build --protocol PROTOCOL --out DIR`, then "
            "`emostudy serve --stimuli DIR`"
        )
        if folder is None:
            store.problem = f"no stimulus folder was given; {how}"
            return store
        try:
            store.manifest = load_manifest(folder, verify=verify)
        except ManifestError as exc:
            # The manifest's own message may already say how to build one.
            store.problem = str(exc) if "stimuli build" in str(exc) else f"{exc}; {how}"
            return store
        missing = missing_for_protocol(store.manifest, protocol)
        if missing:
            store.problem = (
                f"{Path(folder) / 'manifest.json'}: lacks {len(missing)} stimuli "
                f"the protocol needs (e.g. {missing[:3]}); {how}"
            )
        for e in store.manifest.stimuli:
            key = hmac.new(secret, e.id.encode(), hashlib.sha256).hexdigest()[:24]
            store._by_key[key] = e
            store._key_of[e.id] = key
            with contextlib.suppress(OSError):
                st = store.path_of(e).stat()
                store._stat[e.id] = (st.st_size, st.st_mtime_ns)
        return store

    def verified(self, entry: StimulusEntry) -> bool:
        """Whether the file still is what the manifest says. It is hashed again only when
        its size or modification time moved since it was verified; a changed file is
        recorded (``changed``, shown by /healthz) and never served again by this process."""
        if entry.id in self.changed:
            return False
        path = self.path_of(entry)
        try:
            st = path.stat()
        except OSError:
            self.changed[entry.id] = f"{entry.path}: missing"
            return False
        now = (st.st_size, st.st_mtime_ns)
        if self._stat.get(entry.id) == now:
            return True
        if st.st_size != entry.bytes or sha256_file(path) != entry.sha256:
            self.changed[entry.id] = f"{entry.path}: changed since the manifest was made"
            return False
        self._stat[entry.id] = now  # touched, same bytes: fine
        return True

    @property
    def ready(self) -> bool:
        return self.problem is None and not self.changed

    @property
    def public_status(self) -> str | None:
        """What keeps sessions from starting, without the server's paths (for /healthz)."""
        if self.problem is not None:
            return (
                "the stimulus folder is not usable: make it with `emostudy stimuli build` and "
                "give it with --stimuli (/admin/ names the folder and what is wrong)"
            )
        if self.changed:
            return f"{len(self.changed)} stimulus file(s) changed while serving"
        return None

    @property
    def status(self) -> str | None:
        """What keeps sessions from starting, or None."""
        if self.problem is not None:
            return self.problem
        if self.changed:
            first = next(iter(self.changed.values()))
            return (
                f"{len(self.changed)} stimulus file(s) changed while serving, e.g. {first}; "
                "rebuild the stimuli (emostudy stimuli build) and restart the server"
            )
        return None

    def key(self, stimulus_id: str) -> str:
        return self._key_of[stimulus_id]

    def entry(self, stimulus_id: str) -> StimulusEntry:
        return self._by_key[self._key_of[stimulus_id]]

    def by_key(self, key: str) -> StimulusEntry | None:
        return self._by_key.get(key)


@bp.get("/stimulus/<key>")
def serve(key: str):
    # The participant blueprint owns who the participant is.
    from study_app.participant import current_participant, participant_stimuli

    p = current_participant()
    state = current_app.extensions["emostudy"]
    store: StimulusStore = state.stimuli
    entry = store.by_key(key) if len(key) == 24 else None
    if entry is None:
        abort(404)
    # A participant's own stimuli; before consent only the device check's clip.
    if entry.id != state.check_video and entry.id not in participant_stimuli(p):
        abort(404)
    if not store.verified(entry):
        state.stimuli_changed(store.changed[entry.id])  # every worker pauses the study
        abort(503, description="this stimulus changed on the server; the study is paused")
    resp = send_file(
        store.path_of(entry), mimetype=entry.mime, conditional=True, etag=entry.sha256, max_age=3600
    )
    resp.cache_control.private = True
    resp.cache_control.public = False
    return resp
