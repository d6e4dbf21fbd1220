"""Where a study's points run: in this process, a local process pool, or Ray; one point per core."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

from physics._validate import ParameterError

from .rows import crashed_row, run_point
from .spec import Point

EXECUTORS = ("local", "ray")
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
              "VECLIB_MAXIMUM_THREADS")
"""Thread-pool variables pinned to 1 in every worker: one point per core, no oversubscription."""


def limit_threads() -> None:
    """Pin every thread pool of this process to one thread (environment and Dr.Jit)."""
    for name in THREAD_ENV:
        os.environ[name] = "1"
    import importlib.util

    from .. import _llvm  # noqa: F401  (Dr.Jit needs its LLVM path before it is imported)

    if importlib.util.find_spec("drjit") is not None:
        # Dr.Jit ignores environment variables; only its API sets the pool size.
        import drjit

        drjit.set_thread_count(1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def start_worker(parent_pid: int, *, poll_s: float = 1.0) -> None:
    """Initialise a local worker: one thread per pool, and exit as soon as the parent process is gone.

    A pool worker otherwise outlives a killed parent (holding its memory) until its next
    task fails; a daemon thread checks the parent every ``poll_s`` seconds.
    """
    import threading
    import time

    limit_threads()

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def default_workers() -> int:
    """Cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@contextlib.contextmanager
def _thread_env():
    """Pin thread variables while workers start (they read them when their libraries load)."""
    saved = {name: os.environ.get(name) for name in THREAD_ENV}
    os.environ.update({name: "1" for name in THREAD_ENV})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def local_rows(points: list[Point], out_dir: str, keep: bool, workers: int, run=run_point) -> Iterator[dict]:
    """Rows of ``points`` as they finish (``run``: the point runner)."""
    if workers == 1:
        # In-process: no start-up cost, and what the caller registered (methods, scenes) is visible.
        for point in points:
            yield run(point, out_dir, keep)
        return
    import concurrent.futures as cf
    import multiprocessing

    # spawn, not fork: a forked child would inherit the parent's thread pools and locks.
    context = multiprocessing.get_context("spawn")
    pending = list(points)
    start = {"mp_context": context, "initializer": start_worker, "initargs": (os.getpid(),)}
    with _thread_env():
        with cf.ProcessPoolExecutor(workers, **start) as pool:
            futures = {pool.submit(run, p, out_dir, keep): p for p in pending}
            try:
                for future in cf.as_completed(futures):
                    row = future.result()
                    pending.remove(futures[future])
                    yield row
            except cf.process.BrokenProcessPool:
                pass  # a worker died: find out which point killed it, below
            finally:
                for future in futures:
                    future.cancel()
        # After a crash every unfinished point runs alone, so only the one that kills its
        # worker is recorded as failed and the study goes on.
        for point in pending:
            with cf.ProcessPoolExecutor(1, **start) as pool:
                try:
                    yield pool.submit(run, point, out_dir, keep).result()
                except cf.process.BrokenProcessPool as err:
                    yield crashed_row(point, err)


def _ray_point(point: Point, out_dir: str, keep: bool) -> dict:
    limit_threads()
    return run_point(point, out_dir, keep)


def ray_rows(points: list[Point], out_dir: str, keep: bool, address: str | None) -> Iterator[dict]:
    try:
        import ray
    except ImportError:
        raise ParameterError("executor", "ray", "the optional ray package: pip install '.[ray]'") from None
    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)
    # Ray sets OMP_NUM_THREADS to a task's num_cpus itself; limit_threads covers Dr.Jit and torch.
    remote = ray.remote(num_cpus=1)(_ray_point)
    pending = [remote.remote(p, out_dir, keep) for p in points]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:
            ray.cancel(ref)
