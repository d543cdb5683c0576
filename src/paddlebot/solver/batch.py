"""Independent solves on every core: a persistent process pool, results in the order given.

The one home of the local parallelism of the solver's callers (``simulation.solve_batch``, the sweep
engine's local runs): a speed map's 16 points take ~0.5 s on one core, which a dask cluster's start
(seconds) would swamp, so the pool is started once per process and kept. Where the caller runs no
other thread, the workers are forked (they start in milliseconds and inherit what numba has compiled
or loaded); otherwise they are spawned (forking a threaded process can deadlock), and each loads the
compiled kernels from numba's cache once.

Each item runs in one worker by the same compiled code as in the caller, so the numbers are those of
one-by-one calls, whatever the worker count (tests/test_batch.py).
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import threading
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, TypeVar

__all__ = ["process_map", "submit_chunk", "chunks", "default_workers", "local_pool", "shutdown_pools"]

T = TypeVar("T")
R = TypeVar("R")

_POOLS: dict[int, ProcessPoolExecutor] = {}  # at most one: a new worker count replaces it
_LOCK = threading.Lock()
_METHOD: list[str] = []  # the start method, chosen when the first pool starts


def default_workers() -> int:
    """One worker per core this process may run on, or ``PADDLEBOT_WORKERS`` where set (e.g. 1 under a
    test runner that already runs one process per core)."""
    env = os.environ.get("PADDLEBOT_WORKERS", "")
    if env.isdigit() and int(env) >= 1:
        return int(env)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # (not Linux)
        return max(1, os.cpu_count() or 1)


def _start_method() -> str:
    """fork where this process runs no other thread when its first pool starts (a pool's own manager
    thread does not count: the choice is kept), else spawn."""
    if not _METHOD:
        fork = "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1
        _METHOD.append("fork" if fork else "spawn")
    return _METHOD[0]


_IN_WORKER = "PADDLEBOT_POOL_WORKER"


def _init_worker() -> None:
    os.environ[_IN_WORKER] = "1"
    # one core per worker: the kernels are single-threaded, and BLAS threads would oversubscribe
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = "1"


def local_pool(workers: int) -> ProcessPoolExecutor:
    """The process pool of ``workers`` workers (started on first use, kept until exit)."""
    with _LOCK:
        pool = _POOLS.get(workers)
        if pool is None:
            for old in _POOLS.values():
                old.shutdown(wait=True)
            _POOLS.clear()
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(_start_method()),
                                       initializer=_init_worker)
            _POOLS[workers] = pool
        return pool


def shutdown_pools() -> None:
    """Stop every pool's workers (at exit, or after a worker died: the next call starts a new pool)."""
    with _LOCK:
        pools = list(_POOLS.values())
        _POOLS.clear()
    for pool in pools:
        pool.shutdown(wait=False, cancel_futures=True)


atexit.register(shutdown_pools)


def _run_chunk(fn: Callable[[T], R], chunk: Sequence[T]) -> list[R]:
    return [fn(item) for item in chunk]


def chunks(items: Sequence[T], workers: int, per_worker: int = 256) -> list[Sequence[T]]:
    """``items`` cut into contiguous chunks, at least ``per_worker`` per worker (one item each up to
    that): points differ in cost by 1000x (a speed map's hardest design held 68 % of a benchmark's
    link-steps in 16 of its 368 points), so only fine grains balance the workers, and a task costs
    ~0.3 ms where a point takes 1-10000 ms."""
    size = max(1, len(items) // (per_worker * workers))
    return [items[i:i + size] for i in range(0, len(items), size)]


def process_map(fn: Callable[[T], R], items: Iterable[T], workers: int | None = None) -> list[R]:
    """``[fn(item) for item in items]`` on ``workers`` processes (default: one per core; 1: in this
    process). ``fn`` must be a module-level function and items and results picklable; an exception
    ``fn`` raises is raised here (so ``fn`` should return the failures it expects)."""
    items = list(items)
    w = min(workers or default_workers(), len(items))
    if w <= 1 or os.environ.get(_IN_WORKER) or multiprocessing.current_process().daemon:
        # (in a pool's or a dask worker: no processes of its own, the caller's pool has the cores)
        return [fn(item) for item in items]
    pool = local_pool(w)
    try:
        futures: list[Future] = [pool.submit(_run_chunk, fn, c) for c in chunks(items, w)]
        return [r for fut in futures for r in fut.result()]
    except Exception as err:
        from concurrent.futures.process import BrokenProcessPool

        if isinstance(err, BrokenProcessPool):
            shutdown_pools()  # a worker died (killed, out of memory): the next call starts afresh
        raise


def submit_chunk(fn: Callable[..., Any], *args: Any, workers: int) -> Future:
    """``fn(*args)`` on the pool of ``workers`` (for callers that collect results as they complete)."""
    return local_pool(workers).submit(fn, *args)
