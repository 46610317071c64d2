"""Where tasks run: this process, a local process pool, or Ray (local or a cluster).

All executors take the same picklable tasks and a module-level function and yield
each task's result as soon as it is done, in whatever order they finish; the caller
writes each result to its own part, so completion order never reaches the files.
At most ``2 × workers`` tasks are in flight, which keeps the driver's memory flat
however large the design.

Ray: ``address=None`` starts a local instance (``num_cpus`` = workers, no dashboard);
``"auto"`` joins the cluster this machine belongs to; ``"ray://HOST:PORT"`` connects
through Ray Client.  A cluster's nodes need pedsafe importable (installed, or the
same checkout on ``PYTHONPATH``).  If Ray is already initialised (a test that starts
it once), it is used as it is and left running.
"""

from __future__ import annotations

import logging
import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Protocol


class Executor(Protocol):
    """Runs ``fn`` over ``tasks``; yields results as they complete."""

    workers: int

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]: ...

    def close(self) -> None: ...


class LocalPool:
    """A process pool over ``workers`` processes (default: all cores); one worker runs
    in this process, without a pool."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, workers or os.cpu_count() or 1)
        self._pool = ProcessPoolExecutor(self.workers) if self.workers > 1 else None

    def map_unordered(self, fn, tasks):
        if self._pool is None:
            for task in tasks:
                yield fn(task)
            return
        pending: set = set()
        todo = iter(tasks)
        for task in todo:
            pending.add(self._pool.submit(fn, task))
            if len(pending) >= 2 * self.workers:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    yield future.result()
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield future.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)


class RayExecutor:
    """The same tasks as Ray remote calls (see the module docstring for ``address``)."""

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        import ray

        self._ray = ray
        self._owned = not ray.is_initialized()
        if self._owned:
            if address is None:
                _start_local(ray, workers or os.cpu_count() or 1)
            else:
                ray.init(address=address, logging_level=logging.WARNING)
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = max(1, min(workers, cpus) if workers else cpus)
        self._remote: dict[Callable, Any] = {}

    def map_unordered(self, fn, tasks):
        ray = self._ray
        remote = self._remote.setdefault(fn, ray.remote(num_cpus=1)(fn))
        pending: deque = deque()
        todo = iter(tasks)
        for task in todo:
            pending.append(remote.remote(task))
            if len(pending) >= 2 * self.workers:
                done, rest = ray.wait(list(pending), num_returns=1)
                pending = deque(rest)
                for ref in done:
                    yield ray.get(ref)
        while pending:
            done, rest = ray.wait(list(pending), num_returns=1)
            pending = deque(rest)
            for ref in done:
                yield ray.get(ref)

    def close(self) -> None:
        if self._owned:
            self._ray.shutdown()


def _start_local(ray, cpus: int, attempts: int = 3) -> None:
    """A local Ray instance.  Ray gives its raylet a fixed 30 s to register, which a loaded
    machine can miss; start-up is tried ``attempts`` times."""
    for attempt in range(attempts):
        try:
            # address="local": a new instance even when the Ray temp dir names a cluster
            # (``ray start`` leaves its address there, and it stays after the head stops).
            ray.init(address="local", num_cpus=cpus, include_dashboard=False,
                     logging_level=logging.WARNING, log_to_driver=False)
            return
        except Exception:
            ray.shutdown()
            if attempt == attempts - 1:
                raise


def make_executor(ray: str | None | bool = False, workers: int | None = None) -> Executor:
    """``ray``: False for the local pool; None (``--ray`` alone) for a local Ray
    instance; an address (``auto``, ``ray://HOST:PORT``) for a cluster."""
    if ray is False:
        return LocalPool(workers)
    if ray is not None and not (ray == "auto" or str(ray).startswith("ray://")
                                or ":" in str(ray)):
        raise ValueError(f"--ray: expected auto, ray://HOST:PORT or HOST:PORT, got {ray!r}")
    return RayExecutor(None if ray is None else str(ray), workers)
