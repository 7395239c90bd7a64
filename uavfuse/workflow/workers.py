"""CPU-bound study work side by side in spawned worker processes, each with an equal share of the cores.

Small convolutions scale poorly over threads, so on a 2-core CPU two single-threaded processes get
through about 1.4× the work of one two-threaded one. Each worker ends itself once the study process is
gone (even after a SIGKILL), so a killed job leaves nothing running; work is content-addressed
artifacts, so a rerun resumes it. Written on :class:`concurrent.futures.ProcessPoolExecutor` (spawn).
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any


def core_share(workers: int) -> int:
    """Torch threads per worker: this process's cores split evenly over ``workers`` (at least 1)."""
    return max(1, len(os.sched_getaffinity(0)) // max(workers, 1))


def die_with_parent(parent: int) -> None:
    """Start a daemon thread that ends this process (exit status 1) once ``parent`` is no longer its
    parent: the study process died, even by SIGKILL."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _start_worker(parent: int, threads: int) -> None:
    """Pool initializer: :func:`die_with_parent`; data workers fork as in a plain run (not spawn);
    Lightning's banners off; ``threads`` torch threads."""
    import torch

    from uavfuse.stages.common import quiet_lightning

    die_with_parent(parent)
    multiprocessing.set_start_method(None, force=True)
    quiet_lightning()
    torch.set_num_threads(threads)


def run_in_workers(
    fn: Callable[..., Any],
    tasks: Sequence[tuple],
    workers: int,
    on_done: Callable[[int], None] | None = None,
) -> list[Any]:
    """``fn(*task)`` for every task in ``workers`` spawned processes (``fn``, the tasks and the results
    picklable); ``on_done(count)`` after each finished task; the results in task order. A failed or
    interrupted task stops the queue (running ones finish) and its error is raised here. With one worker
    or one task the tasks run in this process, one after the other (spawning would cost more)."""
    if min(workers, len(tasks)) <= 1:
        results = []
        for done, task in enumerate(tasks, start=1):
            results.append(fn(*task))
            if on_done is not None:
                on_done(done)
        return results
    workers = min(workers, len(tasks))
    context = multiprocessing.get_context("spawn")
    init = {"initializer": _start_worker, "initargs": (os.getpid(), core_share(workers))}
    with ProcessPoolExecutor(workers, mp_context=context, **init) as pool:
        futures = {pool.submit(fn, *task): i for i, task in enumerate(tasks)}
        results: list[Any] = [None] * len(tasks)
        try:
            for done, future in enumerate(as_completed(futures), start=1):
                results[futures[future]] = future.result()
                if on_done is not None:
                    on_done(done)
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
    return results
