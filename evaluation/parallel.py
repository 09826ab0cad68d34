"""The one parallel runner of the evaluation commands: trials, push tasks and training runs, in
local worker processes or on a Ray cluster, with one progress bar."""

from __future__ import annotations

import os
import queue
import threading
from concurrent.futures import ProcessPoolExecutor, as_completed
from functools import partial
from typing import Callable, Iterable, TypeVar

from tqdm import tqdm

from evaluation.cli import UsageError

EXECUTORS = ("local", "ray")
"""``local``: worker processes on this machine; ``ray``: tasks on a Ray cluster (``ray.init``)."""

T = TypeVar("T")
R = TypeVar("R")


def default_jobs() -> int:
    """Worker processes by default: the cores this process may use, at most 8."""
    return max(1, min(len(os.sched_getaffinity(0)), 8))


def worker_context():
    """Fresh worker interpreters: forking a parent that has already run torch's thread
    pool can deadlock the workers."""
    import multiprocessing

    return multiprocessing.get_context("spawn")


def _call(fn: Callable, task, sink: Callable[[], None] | None):
    """``fn(task, tick)``; returns (its result, how many ticks went to ``sink``)."""
    sent = 0

    def tick() -> None:
        nonlocal sent
        if sink is not None:
            sink()
            sent += 1

    return fn(task, tick), sent


def _plain(fn: Callable, task, sink):
    """``fn(task)``; returns (its result, 0): its bar moves when it ends."""
    return fn(task), 0


def _remote(call: Callable, task):
    return call(task, None)


def run_parallel(
    fn: Callable[..., R], tasks: Iterable[T], *, jobs: int = 1, executor: str = "local", ray_address: str | None = None,
    desc: str = "tasks", unit: str = "task", weight: Callable[[T], int] | None = None,
    on_result: Callable[[T, R], None] | None = None,
) -> list[R]:
    """``fn(task)`` for every task, in ``jobs`` worker processes (in this process with one job or
    one task) or on Ray (``executor="ray"``, ``ray.init(address=ray_address)``); ``on_result(task,
    result)`` runs here as each one finishes. Returns the results in the order of ``tasks``.

    The progress bar counts tasks; with ``weight`` (a task's most steps) it counts steps instead:
    ``fn(task, tick)`` then gets a ``tick()`` to call after each step, shown live (from Ray only
    when the task ends), and a task's unused steps are added when it ends."""
    if executor not in EXECUTORS:
        raise UsageError(f"unknown executor {executor!r}; choose from {', '.join(EXECUTORS)}")
    tasks = list(tasks)
    results: list = [None] * len(tasks)
    if not tasks:
        return results
    weights = [weight(t) if weight else 1 for t in tasks]
    bar = tqdm(total=sum(weights), desc=desc, unit=unit)

    def finished(i: int, result, ticked: int) -> None:
        results[i] = result
        bar.update(max(0, weights[i] - ticked))
        if on_result:
            on_result(tasks[i], result)

    call = partial(_call if weight else _plain, fn)
    if executor == "ray":
        _on_ray(call, tasks, ray_address, finished)
    elif jobs <= 1 or len(tasks) <= 1:
        for i, task in enumerate(tasks):
            finished(i, *call(task, bar.update))
    else:
        _in_workers(call, tasks, jobs, weight is not None, bar, finished)
    bar.close()
    return results


def _on_ray(call: Callable, tasks: list, ray_address: str | None, finished: Callable) -> None:
    try:
        import ray
    except ImportError:
        raise UsageError("--executor ray needs Ray: pip install 'bruce-eco[ray]' (or pip install ray)") from None
    ray.init(address=ray_address, ignore_reinit_error=True)
    remote = ray.remote(_remote)
    pending = {remote.remote(call, task): i for i, task in enumerate(tasks)}
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            finished(pending.pop(ref), *ray.get(ref))


def _in_workers(call: Callable, tasks: list, jobs: int, ticks: bool, bar: tqdm, finished: Callable) -> None:
    """The tasks in a pool of fresh worker processes; with ``ticks``, theirs reach the bar through a queue."""
    manager = worker_context().Manager() if ticks else None
    progress, stop = (manager.Queue() if manager else None), threading.Event()

    def drain() -> None:
        while not stop.is_set():
            try:
                bar.update(progress.get(timeout=0.2))
            except queue.Empty:
                pass

    reader = threading.Thread(target=drain, daemon=True)
    if manager:
        reader.start()
    try:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=worker_context()) as pool:
            sink = partial(progress.put, 1) if manager else None
            futures = {pool.submit(call, task, sink): i for i, task in enumerate(tasks)}
            for fut in as_completed(futures):
                finished(futures[fut], *fut.result())
    finally:
        stop.set()
        if manager:
            reader.join()
            manager.shutdown()
