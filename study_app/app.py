"""The application factory of the study app (see the package docstring)."""

from __future__ import annotations

import functools
import json
import os
import secrets
from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path
from typing import Any

from flask import Flask, render_template
from sqlalchemy.engine import Engine

from emostudy.errors import UsageError
from emostudy.protocol import Protocol, ProtocolError, Trial, load_protocol
from study_app import db
from study_app.stimuli import StimulusStore

__all__ = ["create_app", "StudyState"]


_CHANGED = "stimuli_changed"  # the study table's key: a stimulus changed while serving


@dataclass
class StudyState:
    protocol: Protocol
    engine: Engine
    stimuli: StimulusStore
    seed: int
    _order_ids: dict[str, frozenset[str]] = field(default_factory=dict, init=False, repr=False)

    def sessions_open(self) -> bool:
        """Whether a new session may start: the stimuli are ready here, and no worker (of
        any host on this database) found one of them changed while serving."""
        if not self.stimuli.ready:
            return False
        with db.reading(self.engine) as conn:
            changed = db.study_info(conn).get(_CHANGED)
        if changed:
            self.stimuli.changed.setdefault("(found by another worker)", changed)
            return False
        return True

    def stimuli_changed(self, reason: str) -> None:
        """Record in the database that a stimulus changed: every worker stops starting
        sessions (each one's store is its own)."""
        with db.writing(self.engine) as conn:
            if _CHANGED not in db.study_info(conn):
                conn.execute(db.study.insert().values(key=_CHANGED, value=reason))

    @property
    def condition_factor(self) -> str:
        return self.protocol.stimulus_kind_by

    @functools.cached_property
    def check_video(self) -> str | None:
        """The clip the device check plays (the video practice trial's), or None."""
        device = self.protocol.quality.device
        if device is None or not device.video:
            return None
        return self.protocol.practice_trial("video").stimulus_id

    @functools.cached_property
    def session_trials(self) -> dict[str, tuple[Trial, tuple[Trial, ...], tuple[Trial, ...]]]:
        """Per condition: the practice trial, the measured trials (in protocol order) and
        the catch trials. The same for every session, so made once, not while a new
        session holds the write lock."""
        proto = self.protocol
        return {
            cond: (
                proto.practice_trial(cond),
                tuple(proto.trials(cond)),
                tuple(proto.catch_trial(cond, c) for c in proto.quality.catch_trials),
            )
            for cond in proto.levels(self.condition_factor)
        }

    @functools.cached_property
    def trials_by_id(self) -> dict[str, Trial]:
        """Every trial (practice and catch trials too) of every condition, by the key a
        recorded trial order names it by (:attr:`Trial.order_key`)."""
        return {
            t.order_key: t
            for practice, trials, catch in self.session_trials.values()
            for t in (practice, *trials, *catch)
        }

    def order_stimuli(self, trial_order: str) -> frozenset[str]:
        """The stimulus ids of a recorded trial order (its JSON text). Kept per text: every
        stimulus request asks, and a session's order never changes."""
        cache = self._order_ids
        ids = cache.get(trial_order)
        if ids is None:
            if len(cache) >= 4096:
                cache.clear()
            trials = self.trials_by_id
            ids = cache[trial_order] = frozenset(
                trials[k].stimulus_id for k in json.loads(trial_order)
            )
        return ids


def _secret_key(instance: Path) -> str:
    """EMOSTUDY_SECRET_KEY, else one made once and kept in the instance folder, so cookies
    (and resumable sessions) survive a restart. Several workers starting at once agree on
    one key: it is written to a temporary file and linked into place, which fails if another
    worker was first."""
    if os.environ.get("EMOSTUDY_SECRET_KEY"):
        return os.environ["EMOSTUDY_SECRET_KEY"]
    path = instance / "secret_key"
    if not path.exists():
        tmp = instance / f".secret_key.{os.getpid()}"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)  # never readable
        with os.fdopen(fd, "w") as fh:
            fh.write(secrets.token_hex(32))
            fh.flush()
            os.fsync(fh.fileno())
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass
        finally:
            tmp.unlink()
    return path.read_text().strip()


def _platform_origins(protocol: Protocol) -> tuple[str, ...]:
    """The origins of the recruitment platform's return URLs."""
    from urllib.parse import urlsplit

    r = protocol.recruitment
    urls = [u for u in (r.completion_url, r.screenout_url) if u]
    return tuple(dict.fromkeys(f"{urlsplit(u).scheme}://{urlsplit(u).netloc}" for u in urls))


def create_app(
    protocol: str | Path | Protocol,
    stimuli: str | Path | None = None,
    database_url: str | None = None,
    instance_path: str | Path | None = None,
    seed: int = 0,
    config: dict[str, Any] | None = None,
    verify_stimuli: bool = True,
) -> Flask:
    """Build the app for one protocol.

    ``database_url`` defaults to ``EMOSTUDY_DATABASE_URL``, else SQLite in the instance folder.
    ``seed`` is the study seed from which each participant's recorded seed is derived.
    """
    # What can be refused is refused before anything is written.
    proto = protocol if isinstance(protocol, Protocol) else load_protocol(protocol)
    if proto.assignment.factor != proto.stimulus_kind_by or len(proto.between_factors) != 1:
        raise ProtocolError(
            "study_app runs protocols with one between factor, the stimulus "
            f"kind (got assignment.factor={proto.assignment.factor!r}, "
            f"stimulus_kind_by={proto.stimulus_kind_by!r})"
        )
    hops = os.environ.get("EMOSTUDY_PROXY_HOPS", "0")
    if not hops.isascii() or not hops.isdigit():
        raise UsageError(f"EMOSTUDY_PROXY_HOPS={hops!r}: the number of proxies in front")
    instance = Path(instance_path or os.environ.get("EMOSTUDY_INSTANCE", "instance")).resolve()
    instance.mkdir(parents=True, exist_ok=True)
    app = Flask(__name__, instance_path=str(instance))
    app.config.update(
        SECRET_KEY=_secret_key(instance),
        PERMANENT_SESSION_LIFETIME=timedelta(days=7),
        # The cookie is signed again only when the session changes, not on
        # every request: re-signing (and compressing) it was a tenth of a
        # submit's CPU. A session then lasts 7 days from its last change.
        SESSION_REFRESH_EACH_REQUEST=False,
        SESSION_COOKIE_SECURE=os.environ.get("EMOSTUDY_SECURE_COOKIES") == "1",
        MAX_CONTENT_LENGTH=64 * 1024,
    )
    app.config.update(config or {})
    url = database_url or os.environ.get("EMOSTUDY_DATABASE_URL") or db.default_url(instance)
    engine = db.make_engine(url)
    db.init_db(engine, proto)
    store = StimulusStore.open(
        stimuli, proto, app.config["SECRET_KEY"].encode(), verify=verify_stimuli
    )
    app.extensions["emostudy"] = StudyState(proto, engine, store, seed)
    if store.ready:  # a restart with the stimuli whole again opens the study
        with db.writing(engine) as conn:
            conn.execute(db.study.delete().where(db.study.c.key == _CHANGED))

    from study_app import admin, participant, security
    from study_app import stimuli as stimuli_bp

    security.install(app, _platform_origins(proto))
    # Flask's documented way to wrap its WSGI app (mypy reads it as replacing a method).
    slots = security.ExecutionSlots(app.wsgi_app, int(app.config.get("EXECUTION_SLOTS", 2)))
    app.wsgi_app = security.BodyDeadline(slots)  # type: ignore[method-assign]
    if int(hops):
        # Behind nginx: the client's address (login throttling), scheme and host come from
        # the proxy's X-Forwarded-* headers, trusted for that many hops only.
        from werkzeug.middleware.proxy_fix import ProxyFix

        app.wsgi_app = ProxyFix(  # type: ignore[method-assign]
            app.wsgi_app, x_for=int(hops), x_proto=int(hops), x_host=int(hops)
        )
    app.register_blueprint(participant.bp)
    app.register_blueprint(stimuli_bp.bp)
    app.register_blueprint(admin.bp)

    @app.errorhandler(400)
    @app.errorhandler(401)
    @app.errorhandler(404)
    @app.errorhandler(409)
    @app.errorhandler(413)
    def _error(exc):
        from flask import request

        if request.accept_mimetypes.best == "application/json" or request.is_json:
            return {"error": exc.description, "status": exc.code}, exc.code
        return render_template("error.html", error=exc), exc.code

    return app
