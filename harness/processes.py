"""Independent flights in spawned worker processes, each result handed back as it lands."""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any


def in_processes(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int) -> Iterator[tuple[int, Any]]:
    """(index into jobs, fn(job)) for every job, in the order they finish, over `workers` spawned processes
    (JSBSim and sockets do not survive a fork well). An executor, not a Pool: a worker killed mid-flight
    raises ChildProcessError here instead of leaving the caller waiting for ever."""
    if not jobs:
        return
    with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
        try:
            for done in as_completed(futures):
                yield futures[done], done.result()
        except BrokenProcessPool as e:
            raise ChildProcessError(f"a worker process died ({e})") from e
