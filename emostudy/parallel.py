"""Work on every core: one worker process per core (renders, trainings, simulations).

llvmpipe draws most of a frame on the calling thread, so two processes render about twice
as fast as one on this 2-core machine. Workers are started with ``spawn`` (a GL context
must not cross a fork) and keep what they load (renderers, models) between jobs. Results
come back in job order, so the output does not depend on scheduling.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any

__all__ = ["default_workers", "run_jobs", "labelled"]


def default_workers() -> int:
    """``EMOSTUDY_WORKERS`` if set, else the number of cores this process may use."""
    env = os.environ.get("EMOSTUDY_WORKERS")
    if env:
        return max(1, int(env))
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else (os.cpu_count() or 1))


def _init_worker() -> None:
    # One rasteriser thread per process: the processes already fill the cores.
    os.environ.setdefault("LP_NUM_THREADS", "1")


def run_jobs(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int | None = None,
             progress: Callable[[Iterable, int], Iterable] | None = None) -> list[Any]:
    """``[fn(job) for job in jobs]``, spread over ``workers`` processes (in order).

    ``fn`` must be a module-level function. With one worker, or one job, it runs here.
    ``progress(stream, total)`` wraps the stream of finished jobs (e.g. a tqdm bar).
    """
    workers = default_workers() if workers is None else workers
    if workers <= 1 or len(jobs) <= 1:
        stream = (fn(job) for job in jobs)
        return list(progress(stream, len(jobs)) if progress else stream)
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=get_context("spawn"),
                             initializer=_init_worker) as pool:
        stream = pool.map(fn, jobs)
        return list(progress(stream, len(jobs)) if progress else stream)


def labelled(progress: Callable | None, desc: str) -> Callable | None:
    """A ``run_jobs`` progress callback from a ``progress(iterable, desc, total)`` one."""
    if progress is None:
        return None
    return lambda stream, total: progress(stream, desc, total)
