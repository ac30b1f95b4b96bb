"""Work on every core: one worker process per core (renders, trainings, simulations).

llvmpipe draws a frame on the calling thread (``LP_NUM_THREADS=0``), so two processes
render about twice as fast as one on this 2-core machine. Workers are started with
``spawn`` (a GL context must not cross a fork) and keep what they load (renderers, models)
between jobs. Results come back in job order, so the output does not depend on
scheduling.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context
from typing import Any

from emostudy.progress import Progress, track

__all__ = ["default_workers", "run_jobs", "worker_pool"]


def default_workers() -> int:
    """``EMOSTUDY_WORKERS`` if set, else the number of cores this process may use."""
    env = os.environ.get("EMOSTUDY_WORKERS")
    if env:
        return max(1, int(env))
    return max(
        1,
        len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1),
    )


def _init_worker() -> None:
    # llvmpipe rasterises on the calling thread: the processes already fill the cores.
    os.environ.setdefault("LP_NUM_THREADS", "0")


class _Pool:
    """Workers kept across several batches of jobs (what they load stays loaded)."""

    def __init__(self, workers: int | None = None):
        self.workers = default_workers() if workers is None else workers
        self._pool: ProcessPoolExecutor | None = None

    def run(
        self,
        fn: Callable[[Any], Any],
        jobs: Sequence[Any],
        progress: Progress | None = None,
        desc: str = "jobs",
    ) -> list[Any]:
        if self.workers <= 1 or len(jobs) <= 1:
            return list(track((fn(job) for job in jobs), progress, desc, len(jobs)))
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=get_context("spawn"), initializer=_init_worker
            )
        return list(track(self._pool.map(fn, jobs), progress, desc, len(jobs)))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


@contextmanager
def worker_pool(workers: int | None = None) -> Iterator[_Pool]:
    """``with worker_pool() as pool: pool.run(fn, jobs)`` one batch after another on the
    same worker processes (started on the first batch that needs them)."""
    pool = _Pool(workers)
    try:
        yield pool
    finally:
        pool.close()


def run_jobs(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    workers: int | None = None,
    progress: Progress | None = None,
    desc: str = "jobs",
) -> list[Any]:
    """``[fn(job) for job in jobs]``, spread over ``workers`` processes (in order).

    ``fn`` must be a module-level function. With one worker, or one job, it runs here.
    ``progress`` (:mod:`emostudy.progress`) shows the finished jobs as ``desc``.
    """
    workers = default_workers() if workers is None else workers
    with worker_pool(min(workers, max(1, len(jobs)))) as pool:
        return pool.run(fn, jobs, progress, desc)
