"""Study throughput: points per minute locally, and what reusing per-configuration artefacts saves.

Runs tiny studies (32 x 32 DMD pixels, T = 4) in fresh temporary folders:

- the ideal model with the local process pool (1 worker, then every core);
- the bench model (draft quality) in-process, with the calibration rebuilt for every
  point (the artefact cache bypassed), and as the pipeline runs it: through
  :func:`optics_sim.cache.artifact_cache`, keyed by what the calibration depends on,
  so that repeats with other noise seeds reuse it.

Usage: ``python benchmarks/study_throughput.py [--points N]``. Prints a table.
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
from pathlib import Path

from optics_sim.bench import calibration as calibration_module
from optics_sim.study import default_workers, parse_study, run_study


def _study(model: str, points: int) -> dict:
    base = {"model": model, "scene": {"rows": 32, "cols": 32}, "mask": {"T": 4}}
    if model == "bench":
        base["camera"] = {"quality": "draft"}
    return {"study": {"name": f"{model}_throughput"}, "base": base, "repeats": points}


def _run(model: str, points: int, workers: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        summary = run_study(parse_study(_study(model, points)), Path(tmp), workers=workers, progress=False)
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
    args = parser.parse_args()

    cores = default_workers()
    rows = []
    for workers in sorted({1, cores}):
        s = _run("ideal", args.points, workers)
        rows.append(("ideal", f"local, {workers} worker(s)", "-", s["ran"], s["seconds"]))
    try:
        _run("bench", 1, 1)  # warm-up: Mitsuba's kernels compile on first use, not part of either figure
    except RuntimeError as err:
        print(f"bench model skipped: its points fail ({err}); see parts/*.json of a study for the error")
    else:
        with _no_artifact_cache():
            s = _run("bench", args.bench_points, 1)
        rows.append(("bench", "in-process", "rebuilt per point", s["ran"], s["seconds"]))
        s = _run("bench", args.bench_points, 1)
        rows.append(("bench", "in-process", "artifact_cache", s["ran"], s["seconds"]))

    print(f"{'model':<6} {'executor':<20} {'calibration':<18} {'points':>6} {'seconds':>8} {'points/min':>10}")
    for model, executor, calibration, n, seconds in rows:
        print(f"{model:<6} {executor:<20} {calibration:<18} {n:>6} {seconds:>8.2f} {60 * n / seconds:>10.1f}")
    bench = [r for r in rows if r[0] == "bench"]
    if len(bench) == 2:
        speedup = bench[0][4] / bench[1][4]
        print(f"artefact cache speed-up (bench, {args.bench_points} seeds of one setup): {speedup:.2f}x")


if __name__ == "__main__":
    main()
