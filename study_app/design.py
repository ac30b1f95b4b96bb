"""Pure decisions of a session: trial order and condition, each from a recorded seed."""

from __future__ import annotations

import hashlib
import random
from collections.abc import Mapping, Sequence

from emostudy.protocol import Trial

__all__ = ["participant_seed", "trial_order", "with_catch_trials", "choose_condition"]


def participant_seed(study_seed: int, participant_number: int) -> int:
    """The seed recorded for a participant: stable for (study seed, sequence number)."""
    digest = hashlib.sha256(f"emostudy:{study_seed}:{participant_number}".encode()).digest()
    return int.from_bytes(digest[:6], "big")


def trial_order(
    trials: Sequence[Trial], seed: int, no_immediate_repeat: str | None = None
) -> list[Trial]:
    """All ``trials`` in a random order from ``seed``.

    With ``no_immediate_repeat`` (character, emotion or method), no two neighbours share that
    level: a seeded greedy draw that restarts with the next seed state when it paints itself
    into a corner. Raises ValueError when the constraint cannot be met.

    >>> from emostudy.protocol import load_protocol
    >>> p = load_protocol("protocols/mm23.yaml")
    >>> order = trial_order(p.trials("video"), seed=1, no_immediate_repeat="character")
    >>> len(order), any(a.character == b.character for a, b in zip(order, order[1:]))
    (91, False)
    """
    rng = random.Random(seed)
    if not no_immediate_repeat:
        shuffled = list(trials)
        rng.shuffle(shuffled)
        return shuffled
    for _attempt in range(200):
        pool = list(trials)
        rng.shuffle(pool)
        out: list[Trial] = []
        while pool:
            last = getattr(out[-1], no_immediate_repeat) if out else None
            # Draw from the level with most remaining trials first so it cannot strand.
            counts: dict[str, int] = {}
            for t in pool:
                counts[getattr(t, no_immediate_repeat)] = (
                    counts.get(getattr(t, no_immediate_repeat), 0) + 1
                )
            options = [t for t in pool if getattr(t, no_immediate_repeat) != last]
            if not options:
                break
            top = max(counts[getattr(t, no_immediate_repeat)] for t in options)
            heavy = [t for t in options if counts[getattr(t, no_immediate_repeat)] == top]
            pick = (
                heavy[rng.randrange(len(heavy))]
                if 2 * top > len(pool)
                else options[rng.randrange(len(options))]
            )
            pool.remove(pick)
            out.append(pick)
        if not pool:
            return out
    raise ValueError(
        f"cannot order the trials with no immediate repeat of "
        f"{no_immediate_repeat!r}: one level has too many trials"
    )


def with_catch_trials(order: Sequence[Trial], catch: Sequence[Trial], seed: int) -> list[Trial]:
    """``order`` with the ``catch`` trials spread through it: the measured trials are cut
    into ``len(catch) + 1`` nearly equal runs (each cut moved by up to a quarter run, from
    ``seed``) and the catch trials, in a seeded order, go into the cuts; never first nor
    last, so that no stretch of the session goes unchecked."""
    if not catch:
        return list(order)
    rng = random.Random(seed ^ 0x5EED)
    picks = list(catch)
    rng.shuffle(picks)
    k, n = len(picks), len(order)
    cuts = [
        min(max(1, round((j + rng.uniform(-0.25, 0.25)) * n / (k + 1))), max(n - 1, 1))
        for j in range(1, k + 1)
    ]
    out: list[Trial] = []
    last = 0
    for cut, c in zip(sorted(cuts), picks, strict=True):
        out.extend(order[last:cut])
        out.append(c)
        last = cut
    return out + list(order[last:])


def choose_condition(levels: Sequence[str], counts: Mapping[str, int], seed: int) -> str:
    """The level with the fewest participants holding a place; ties broken by ``seed``."""
    low = min(counts.get(lv, 0) for lv in levels)
    tied = [lv for lv in levels if counts.get(lv, 0) == low]
    return tied[random.Random(seed).randrange(len(tied))]
