"""Where a study's points run: in this process, a local process pool, or Ray; one point per core."""

from __future__ import annotations

import contextlib
import io
import math
import os
import shutil
import sys
import zipfile
from collections.abc import Iterator
from pathlib import Path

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


RAY_MAX_RETRIES = 2
"""Times Ray reruns a point whose worker process died, before the point is recorded as failed."""

CLAIM_LEASE_S = 1800.0
"""Seconds after which an artefact claimed by a worker that never delivered it may be built by another."""


class _StoreActor:
    """The Ray actor behind :class:`optics_sim.cache.ArtifactStore`: artefacts as pickled bytes."""

    def __init__(self):
        self.values: dict[str, bytes] = {}
        self.claims: dict[str, float] = {}

    def get(self, key):
        return self.values.get(key)

    def claim(self, key):
        import time

        if key in self.values or time.monotonic() - self.claims.get(key, -math.inf) < CLAIM_LEASE_S:
            return False
        self.claims[key] = time.monotonic()
        return True

    def put(self, key, value):
        self.values[key] = value
        self.claims.pop(key, None)

    def release(self, key):
        self.claims.pop(key, None)

    def keys(self):
        return sorted(self.values)


def point_resources(config) -> dict:
    """Ray resources of one point from its configuration: one CPU, memory, a GPU for a CUDA variant.

    Memory is an estimate from measured peaks (docs/benchmarks.md): the bench model about
    0.5 GB plus 170 bytes per voxel (H x W x T) at the default pixel ratio of 1.31 sensor
    pixels per DMD pixel, growing with the square of the ratio; the ideal model 0.4 GB
    plus 40 bytes per voxel. A configuration that cannot be set up gets the base amount
    (its point fails at once, with its error in its row).
    """
    voxels = config.scene.rows * config.scene.cols * config.mask.T
    if config.model == "bench":
        from ..bench.setup import effective_setup
        from ..optics.bench import build_layout

        try:
            setup = effective_setup(config.bench_setup, (config.scene.rows, config.scene.cols), config.mask.T,
                                    validate_only=True)
            ratio = abs(build_layout(setup.bench).magnification_px)
        except ParameterError:
            voxels, ratio = 0, 1.0
        memory = 0.5e9 + 170.0 * voxels * max(1.0, (ratio / 1.31) ** 2)
    else:
        memory = 0.4e9 + 40.0 * voxels
    resources = {"num_cpus": 1, "memory": int(memory)}
    if config.model == "bench" and config.render.variant.startswith("cuda"):
        resources["num_gpus"] = 1
    return resources


def _ray_point(point: Point, keep: bool, store, run) -> tuple[dict, bytes | None]:
    """Run one point on a Ray worker: artefacts through ``store``, outputs returned as a zip."""
    import tempfile

    from .. import cache

    limit_threads()
    cache.use_store(store)
    with tempfile.TemporaryDirectory(prefix="cosup-point-") as tmp:
        row = run(point, tmp, keep)
        outputs = Path(tmp) / "points" / point.key
        if not (keep and outputs.is_dir()):
            return row, None
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            for path in sorted(outputs.rglob("*")):
                if path.is_file():
                    archive.write(path, path.relative_to(outputs))
        shutil.rmtree(outputs)
        return row, buffer.getvalue()


def ray_rows(points: list[Point], out_dir: str, keep: bool, address: str | None, *, run=run_point,
             max_retries: int = RAY_MAX_RETRIES) -> Iterator[dict]:
    """Rows of ``points`` run as Ray tasks, as they finish.

    Each point asks for :func:`point_resources`; a point whose worker dies is rerun up to
    ``max_retries`` times, then recorded as failed (:func:`~optics_sim.study.rows.crashed_row`)
    and the study goes on. Artefacts are shared through a store actor, so a calibration
    is built once per configuration on the whole cluster; rows and kept outputs come back
    through Ray and are written under ``out_dir`` by this (driver) process only.
    """
    try:
        import ray
    except ImportError:
        raise ParameterError("executor", "ray", "the optional ray package: pip install '.[ray]'") from None
    if not ray.is_initialized():
        ray.init(address=address)  # worker output reaches the driver's console
    store = ray.remote(num_cpus=0)(_StoreActor).remote()
    remote = ray.remote(_ray_point)
    capacity = ray.cluster_resources().get("memory", math.inf)
    pending = {}
    for point in points:
        resources = point_resources(point.config)
        if resources["memory"] > capacity:
            # A request above the cluster's memory would wait for a node that never comes.
            resources["memory"] = int(capacity)
        ref = remote.options(**resources, max_retries=max_retries, retry_exceptions=False).remote(
            point, keep, store, run)
        pending[ref] = point
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            point = pending.pop(done[0])
            try:
                row, archive = ray.get(done[0])
            except (ray.exceptions.WorkerCrashedError, ray.exceptions.OutOfMemoryError,
                    ray.exceptions.NodeDiedError) as err:
                yield crashed_row(point, err)
                continue
            if archive is not None:
                target = Path(out_dir) / "points" / point.key
                shutil.rmtree(target, ignore_errors=True)
                with zipfile.ZipFile(io.BytesIO(archive)) as files:
                    files.extractall(target)
            yield row
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        ray.kill(store)
