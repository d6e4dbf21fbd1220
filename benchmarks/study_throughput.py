"""Study throughput: points per minute locally, and what reusing per-configuration artefacts saves.

Runs small studies (32 x 32 DMD pixels, T = 4, unless ``--size`` / ``--T``) in fresh
temporary folders:

- the ideal model with the local process pool (1 worker, then every core);
- the bench model (draft quality) in-process, with the calibration rebuilt for every
  point (the artefact cache bypassed), and as the pipeline runs it: through
  :func:`optics_sim.cache.artifact_cache`, keyed by what the calibration depends on,
  so that repeats with other noise seeds reuse it;
- both models on a local Ray instance (one task per point, artefacts through the
  store actor), with Ray's start-up timed apart; and the size of one calibration, the
  artefact a cluster ships to its workers.

Usage: ``python benchmarks/study_throughput.py [--points N] [--bench-points N] [--size S] [--T T] [--no-ray]``.
Prints a table.
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
from pathlib import Path

from _common import machine_line

from optics_sim.bench import calibration as calibration_module
from optics_sim.study import default_workers, parse_study, run_study

SIZE = {"rows": 32, "cols": 32, "T": 4}


def _study(model: str, points: int) -> dict:
    base = {"model": model, "scene": {"rows": SIZE["rows"], "cols": SIZE["cols"]}, "mask": {"T": SIZE["T"]}}
    if model == "bench":
        base["camera"] = {"quality": "draft"}
    else:  # noise for the repeats' seeds to draw (noise-free repeats are one run)
        base["noise"] = {"sigma": 0.01}
    return {"study": {"name": f"{model}_throughput"}, "base": base, "repeats": points}


def _run(model: str, points: int, workers: int | None, executor: str = "local") -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        summary = run_study(parse_study(_study(model, points)), Path(tmp), workers=workers, executor=executor,
                            progress=False)
    if summary["failed"]:
        raise RuntimeError(f"{summary['failed']} of {points} {model} points failed")
    return summary


@contextlib.contextmanager
def _no_artifact_cache():
    """Make the bench model rebuild its calibration for every point."""

    original = calibration_module.artifact_cache
    calibration_module.artifact_cache = lambda key, build, **_: build()
    try:
        yield
    finally:
        calibration_module.artifact_cache = original


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=24, help="ideal-model points per run (default 24)")
    parser.add_argument("--bench-points", type=int, default=4, help="bench-model points per run (default 4)")
    parser.add_argument("--no-ray", action="store_true", help="leave out the Ray rows")
    parser.add_argument("--size", type=int, default=32, help="DMD region side in pixels (default 32)")
    parser.add_argument("--T", type=int, default=4, help="frames (default 4)")
    args = parser.parse_args()
    SIZE.update(rows=args.size, cols=args.size, T=args.T)

    cores = default_workers()
    rows = []
    _run("ideal", 2, 1)  # warm-up: first calls (imports, the versions a row records), not part of a figure
    for workers in sorted({1, cores}):
        s = _run("ideal", args.points, workers)
        rows.append(("ideal", f"local, {workers} worker{'s' if workers > 1 else ''}", "-", s["ran"], s["seconds"]))
    try:
        _run("bench", 1, 1)  # warm-up: Mitsuba's kernels compile on first use, not part of either figure
    except RuntimeError as err:
        print(f"bench model skipped: its points fail ({err}); see parts/*.json of a study for the error")
    else:
        with _no_artifact_cache():
            s = _run("bench", args.bench_points, 1)
        rows.append(("bench", "in-process", "rebuilt per point", s["ran"], s["seconds"]))
        s = _run("bench", args.bench_points, 1)
        rows.append(("bench", "in-process", "artifact cache", s["ran"], s["seconds"]))

    if not args.no_ray:
        rows += _ray_rows(args, cores)

    print(f"{machine_line()}; {args.size} x {args.size}, T = {args.T}")
    print()
    print("| model | executor | calibration | points | seconds | points/min |")
    print("|---|---|---|---|---|---|")
    for model, executor, calibration, n, seconds in rows:
        print(f"| {model} | {executor} | {calibration} | {n} | {seconds:.2f} | {60 * n / seconds:.1f} |")
    bench = [r for r in rows if r[0] == "bench"]
    if len(bench) == 2:
        speedup = bench[0][4] / bench[1][4]
        print(f"artefact cache speed-up (bench, {args.bench_points} seeds of one setup): {speedup:.2f}x")


def _ray_rows(args, cores: int) -> list[tuple]:
    import pickle
    import time

    import ray

    tic = time.perf_counter()
    ray.init(num_cpus=cores, include_dashboard=False, log_to_driver=False)
    print(f"ray.init: {time.perf_counter() - tic:.1f} s ({cores} CPUs)")
    rows = []
    try:
        _run("ideal", 2, None, "ray")  # warm-up: the workers start and import the toolkit
        s = _run("ideal", args.points, None, "ray")
        rows.append(("ideal", f"Ray, {cores} CPUs", "-", s["ran"], s["seconds"]))
        _run("bench", 2, None, "ray")  # warm-up: each worker imports Mitsuba and compiles its kernels once
        s = _run("bench", args.bench_points, None, "ray")
        rows.append(("bench", f"Ray, {cores} CPUs", "store actor", s["ran"], s["seconds"]))
    finally:
        ray.shutdown()
    from optics_sim.bench import BenchSetup, effective_setup
    from optics_sim.bench.calibration import calibrate_camera, calibration_key
    from optics_sim.bench.camera import BenchCamera

    setup = effective_setup(BenchSetup(), (256, 256), 31)
    size = len(pickle.dumps(calibrate_camera(BenchCamera(setup), calibration_key(setup))))
    print(f"one calibration pickled (the default 256 x 256 DMD, T = 31): {size / 1e6:.2f} MB")
    return rows


if __name__ == "__main__":
    main()
