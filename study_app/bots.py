"""Bots that take the study over HTTP as a browser does (as oTree's bots play a game).

Each bot reads the pages, follows the links, posts the consent and every trial's form with its
CSRF token, fetches each stimulus' bytes and lets a *policy* decide the answers. A policy sees
only what a participant sees: the trial as the page describes it (kind, practice, options) and
the stimulus bytes, never the manifest id, method or intended emotion.

A policy is any object with ``answer(view, stimulus, rng) -> dict`` giving the three answers
and ``rt_ms``; if it has ``participant(seed)``, each bot gets its own policy from it (traits
per participant). ``--policy`` takes ``random``, ``perceiving`` (the observer-model bots of
``stimuli_gen.build.perception``), ``module:function`` or a Python file that defines ``answer``
(or ``make_policy``).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import random
import time
import urllib.parse
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from emostudy.errors import UsageError
from emostudy.progress import Progress, track
from study_app.bot_http import BotError, Client, Page, hidden, link

__all__ = [
    "TrialView",
    "RandomPolicy",
    "load_policy",
    "Bot",
    "BotResult",
    "run_bots",
    "BotError",
    "catch_answers",
]


@dataclass(frozen=True)
class TrialView:
    """What the trial page shows: no stimulus id, method, character or intended emotion."""

    index: int
    measured: int
    practice: bool
    kind: str
    width: int
    height: int
    options: dict[str, tuple[str, ...]]  # question → allowed values, as on the page
    instruction: str | None = None  # a catch trial's instruction, as shown


class Policy(Protocol):
    def answer(self, view: TrialView, stimulus: bytes, rng: random.Random) -> dict[str, Any]: ...


class RandomPolicy:
    """Uniform answers and log-normal response times (a dry run's null participant)."""

    def answer(self, view: TrialView, stimulus: bytes, rng: random.Random) -> dict[str, Any]:
        out: dict[str, Any] = {q: rng.choice(vals) for q, vals in view.options.items()}
        out["rt_ms"] = round(rng.lognormvariate(7.4, 0.35), 1)  # median ≈ 1.6 s
        return out


class _FunctionPolicy:
    def __init__(self, fn: Callable):
        self._fn = fn

    def answer(self, view, stimulus, rng):
        return self._fn(view, stimulus, rng)


# Named policies: a name for a ``module:function`` that makes one (loaded only when asked for,
# so the app itself needs nothing of the stimulus generator).
NAMED_POLICIES = {"perceiving": "stimuli_gen.build.perception:make_policy"}


def load_policy(spec: str, seed: int = 0) -> Policy:
    """``random``, a name of ``NAMED_POLICIES``, ``module:function`` (called with the seed),
    or a Python file defining ``answer(view, stimulus, rng)`` or ``make_policy(seed)``."""
    if spec == "random":
        return RandomPolicy()
    spec = NAMED_POLICIES.get(spec, spec)
    if ":" in spec and not Path(spec).exists():
        module_name, _, attr = spec.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise FileNotFoundError(
                f"--policy {spec}: cannot import {module_name}: {exc}"
            ) from None
        if not hasattr(module, attr):
            raise UsageError(f"--policy {spec}: {module_name} has no {attr}()")
        return getattr(module, attr)(seed)
    path = Path(spec)
    if not path.is_file():
        raise FileNotFoundError(f"--policy {spec}: neither 'random' nor a Python file")
    mod_spec = importlib.util.spec_from_file_location(f"emostudy_policy_{path.stem}", path)
    if mod_spec is None or mod_spec.loader is None:
        raise UsageError(f"--policy {spec}: not a Python file that can be imported")
    module = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(module)
    if hasattr(module, "make_policy"):
        return module.make_policy(seed)
    if hasattr(module, "answer"):
        return _FunctionPolicy(module.answer)
    raise UsageError(f"--policy {spec}: the file defines neither answer() nor make_policy()")


@dataclass
class BotResult:
    number: int
    completion_code: str | None = None
    acknowledged: list[int] = field(default_factory=list)  # trial indexes the server stored
    submit_ms: list[float] = field(default_factory=list)  # POST round trips
    retries: int = 0
    error: str | None = None
    left_to: str | None = None  # where the study sent the bot at the end (a platform)


class Bot:
    """One participant, from the welcome page to the completion code."""

    def __init__(
        self,
        url: str,
        policy: Policy,
        seed: int,
        number: int = 0,
        think_s: tuple[float, float] = (0.0, 0.0),
        timeout: float = 10.0,
        patience: float = 60.0,
        stop_after: int | None = None,
        cafile: str | None = None,
        entry: dict[str, str] | None = None,
        catch: dict[str, dict[str, Any]] | None = None,
        attentive: bool = True,
        device: tuple[int, int, str] = (1280, 800, "played"),
    ):
        self.client = Client(url, timeout, patience, cafile)
        self.entry = entry  # query of the entry URL (a platform's ids), if any
        # A catch trial's instruction as shown → the answers it instructs (catch_answers());
        # an attentive bot follows it, as a participant who reads it does.
        self.catch, self.attentive = catch or {}, attentive
        self.device = device  # what the device check measures: width, height, video
        if hasattr(policy, "participant"):
            policy = policy.participant(seed)
        self.policy, self.number, self.think_s = policy, number, think_s
        self.rng = random.Random(seed)
        self.stop_after = stop_after  # leave after this many trials (to test resuming)
        self.result = BotResult(number)  # filled as the bot goes (readable while it runs)

    def run(self) -> BotResult:
        res = self.result
        try:
            self._run(res)
        except (BotError, OSError, ValueError) as exc:
            res.error = str(exc)
        finally:
            res.retries = self.client.retries
            self.client.close()
        return res

    def _run(self, res: BotResult) -> None:
        c = self.client
        welcome = c.page("/" + (f"?{urllib.parse.urlencode(self.entry)}" if self.entry else ""))
        if "continue" in welcome.links:
            page = c.page(welcome.links["continue"])
        else:
            info = c.page(link(welcome, "start", "/"))
            consent = c.page(link(info, "next", "the information page"))
            if "video" in consent.hidden and "width" in consent.hidden:  # the device check
                w, h, video = self.device
                status, headers, data = c.request(
                    "POST",
                    "/check",
                    {
                        "csrf_token": hidden(consent, "csrf_token"),
                        "width": w,
                        "height": h,
                        "video": video,
                    },
                )
                if status in (301, 302, 303, 307):  # screened out, to the platform
                    res.left_to = headers["Location"]
                    return
                if status != 200:
                    raise BotError(f"POST /check: HTTP {status}: {data[:200]!r}")
                consent = Page(data.decode())
                if "decision" not in data.decode():  # screened out, by a page
                    res.left_to = "screened-out"
                    return
            status, _, data = c.request(
                "POST",
                "/consent",
                {"csrf_token": hidden(consent, "csrf_token"), "decision": "agree"},
            )
            if status != 200:
                raise BotError(f"POST /consent: HTTP {status}: {data[:200]!r}")
            page = c.page(link(Page(data.decode()), "begin", "the instructions"))
        if page.trial is None:
            raise BotError("the trial page carries no trial")
        token = hidden(page, "csrf_token")
        trial: dict | None = page.trial
        options = {q: tuple(v) for q, v in page.options.items()}
        answered = 0
        while trial is not None:
            if self.stop_after is not None and answered >= self.stop_after:
                return
            status, _, stimulus = c.request("GET", trial["src"])
            if status != 200:
                raise BotError(f"GET stimulus of trial {trial['index']}: HTTP {status}")
            view = TrialView(
                trial["index"],
                trial["measured"],
                trial["practice"],
                trial["kind"],
                trial["width"],
                trial["height"],
                options,
                trial.get("instruction"),
            )
            ans = self.policy.answer(view, stimulus, self.rng)
            if self.attentive and view.instruction in self.catch:
                ans = {**ans, **self.catch[view.instruction]}
            if self.think_s[1] > 0:
                time.sleep(self.rng.uniform(*self.think_s))
            form = {
                "csrf_token": token,
                "trial_index": trial["index"],
                "playback_events": "",
                "playback_error": "false",
                **ans,
            }
            t0 = time.perf_counter()
            status, _, data = c.request("POST", "/trial", form, {"Accept": "application/json"})
            res.submit_ms.append((time.perf_counter() - t0) * 1000)
            if status != 200:
                raise BotError(f"POST /trial {trial['index']}: HTTP {status}: {data[:200]!r}")
            ack = json.loads(data)
            res.acknowledged.append(trial["index"])
            answered += 1
            trial = None if ack["done"] else ack["next"]
            if ack["done"]:
                status, headers, data = c.request(
                    "GET", urllib.parse.urlsplit(ack["done_url"]).path
                )
                screened = ack["done_url"].endswith("/screened-out")
                if status in (301, 302, 303, 307):  # back to the recruitment platform
                    res.left_to = headers["Location"]
                    query = urllib.parse.parse_qs(urllib.parse.urlsplit(res.left_to).query)
                    if not screened:
                        res.completion_code = next(iter(query.get("cc", [])), None)
                elif screened:
                    res.left_to = "screened-out"
                elif status == 200:
                    res.completion_code = Page(data.decode()).ids.get("completion-code")
                else:
                    raise BotError(f"GET {ack['done_url']}: HTTP {status}")


def timing_summary(results: list[BotResult], policy: Policy | None = None) -> str:
    """Where a run's time went: the answers' submits over HTTP, and the policy's own work
    when it reports it (a ``summary()``, e.g. the perceiving bots' observer)."""
    ms = np.array([m for r in results for m in r.submit_ms])
    parts = []
    if len(ms):
        parts.append(
            f"{len(ms)} submits: median {np.median(ms):.1f} ms, p99 {np.percentile(ms, 99):.1f} ms"
        )
    summary = getattr(policy, "summary", None)
    if summary is not None:
        parts.append(summary())
    return "; ".join(parts)


def catch_answers(protocol) -> dict[str, dict[str, Any]]:
    """Each catch trial's instruction, in every language of ``protocol``, as the trial page
    shows it → the answers it instructs (for :class:`Bot`'s ``catch``)."""
    return {
        text: dict(c.answer)
        for c in protocol.quality.catch_trials
        for text in c.instruction.values()
    }


def bot_seed(seed: int, number: int) -> int:
    return int.from_bytes(hashlib.sha256(f"bot:{seed}:{number}".encode()).digest()[:6], "big")


def platform_entry(platform: str, seed: int) -> dict[str, str]:
    """A bot's entry-URL ids on a recruitment platform (made from its seed)."""
    from emostudy.protocol import PLATFORM_IDS

    if platform not in PLATFORM_IDS:
        raise UsageError(f"unknown platform {platform!r} (one of {', '.join(PLATFORM_IDS)})")
    digest = hashlib.sha256(f"{platform}:{seed}".encode()).hexdigest()
    return {
        name: (digest[:24] if k == 0 else f"bots-{name.lower()}-{digest[24 + k : 30 + k]}")
        for k, name in enumerate(PLATFORM_IDS[platform])
    }


def _at(when: float, fn: Callable[[], BotResult]) -> BotResult:
    time.sleep(max(0.0, when - time.monotonic()))
    return fn()


def run_bots(
    url: str,
    n: int,
    seed: int,
    policy: Policy | None = None,
    concurrency: int | None = None,
    think_s: tuple[float, float] = (0.0, 0.0),
    progress: Progress | None = None,
    platform: str | None = None,
    inattentive: float = 0.0,
    ramp_s: float = 0.0,
    **bot_args: Any,
) -> list[BotResult]:
    """Run ``n`` bots against ``url``, ``concurrency`` at a time (default: all at once);
    ``progress`` shows the participants who finished. With a ``platform``, each bot enters
    with that platform's ids in the URL, as a recruited participant does. A share
    ``inattentive`` of the bots (drawn from ``seed``) ignores catch trials' instructions.
    ``ramp_s`` spreads the arrivals: bot i starts ``i * ramp_s / n`` seconds in."""
    policy = policy or RandomPolicy()
    workers = max(1, min(concurrency or n, n))
    careless = random.Random(seed ^ 0xCA7C).sample(range(n), round(inattentive * n))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        t0 = time.monotonic()
        futures = [
            pool.submit(
                _at,
                t0 + i * ramp_s / n,
                Bot(
                    url,
                    policy,
                    bot_seed(seed, i),
                    i,
                    think_s,
                    entry=platform_entry(platform, bot_seed(seed, i)) if platform else None,
                    attentive=i not in careless,
                    **bot_args,
                ).run,
            )
            for i in range(n)
        ]
        results = [fut.result() for fut in track(as_completed(futures), progress, "bots", n)]
    return sorted(results, key=lambda r: r.number)
