"""A persistent process pool for exact subset evaluations.

Children are spawned (never forked from a process with BLAS threads running)
with OPENBLAS/OMP/MKL threads set to 1, so 2 children on 2 cores do not
oversubscribe. OPENBLAS_CORETYPE is left as it is. The pool lives for the
process (a worker calibrates many jobs); ``shutdown_pool`` ends it. The
parent's ``__main__`` is hidden while the children start, so callers need no
``if __name__ == "__main__"`` guard.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import sys
from concurrent.futures import ProcessPoolExecutor

_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_pool: ProcessPoolExecutor | None = None
_pool_size = 0


def default_workers() -> int:
    """Processes for exact evaluations: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def _ready() -> int:
    import cv2  # noqa: F401
    import mrcal  # noqa: F401
    import numpy  # noqa: F401  (import the heavy modules once, in the child)

    return os.getpid()


def get_pool(workers: int) -> ProcessPoolExecutor:
    """The shared pool with ``workers`` processes, started (and warmed) on first use."""
    global _pool, _pool_size
    if _pool is not None and _pool_size == workers:
        return _pool
    shutdown_pool()
    saved = {v: os.environ.get(v) for v in _THREAD_VARS}
    for v in _THREAD_VARS:
        os.environ[v] = "1"
    main = sys.modules.get("__main__")
    main_saved = {a: getattr(main, a) for a in ("__spec__", "__file__") if hasattr(main, a)}
    try:
        # spawned children would re-import the parent's __main__ (a worker's
        # "python -m worker", a script without a main guard): hide it while
        # they start; they only need calib.subset's module-level functions
        if main is not None:
            main.__spec__ = None
            if hasattr(main, "__file__"):
                del main.__file__
        _pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))
        _pool_size = workers
        # spawn every child now, while the environment says 1 thread
        list(_pool.map(_ready_n, range(workers)))
    finally:
        if main is not None:
            for a, val in main_saved.items():
                setattr(main, a, val)
        for v, val in saved.items():
            if val is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = val
    return _pool


def _ready_n(_: int) -> int:
    import time

    time.sleep(0.05)  # keep each child busy briefly so all of them get spawned
    return _ready()


def shutdown_pool() -> None:
    global _pool, _pool_size
    if _pool is not None:
        _pool.shutdown(wait=True, cancel_futures=True)
    _pool, _pool_size = None, 0


def kill_pool() -> None:
    """Stop the pool's children at once (SIGKILL), abandoning their work: a
    cancelled or timed-out job must stop using CPU now, not after its batch.
    The next get_pool() starts a fresh pool."""
    global _pool, _pool_size
    pool, _pool, _pool_size = _pool, None, 0
    if pool is None:
        return
    for proc in list(getattr(pool, "_processes", {}).values()):
        try:
            proc.kill()
        except Exception:  # noqa: BLE001 - already gone
            pass
    pool.shutdown(wait=False, cancel_futures=True)
