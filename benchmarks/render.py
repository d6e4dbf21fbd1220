"""Benchmark of the Mitsuba bench render next to the bare relay tracer.

For the default bench (256 x 256 DMD, the sensor ROI of its T = 31 shot) and the backward
Mitsuba engine (``render.engine = 'mitsuba'``, whose budget is samples per pixel): scene load, first-step
(compile) time, seconds per time step at 16 / 64 / 256 spp (LED-lit and emissive
DMD), paths per second, whether later steps reuse the compiled kernel, the total for
T = 31 frames x 4 sub-steps, peak memory, and the bare tracer's rays per second.

Run: ``python benchmarks/render.py [--full]`` (``--full`` renders all 124 steps of
the T = 31 measurement instead of extrapolating from 8).
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np
from _common import machine_line

import optics_sim  # noqa: F401  (libLLVM before drjit)
from optics_sim.bench import BenchSetup, effective_setup
from optics_sim.optics.tracer import cached_tracer
from optics_sim.render.config import RenderConfig
from optics_sim.render.engine import make_engine, render_steps


def bare_tracer_rays_per_s(tracer, bench, spp: int, repeats: int = 3) -> float:
    import drjit as dr
    from drjit.llvm.ad import Array2f, Float

    n = bench.roi_rows * bench.roi_cols * spp
    rng = np.random.default_rng(0)
    u, v = bench.pixel_centres_mm()
    uv = Array2f(np.repeat(u.ravel(), spp), np.repeat(v.ravel(), spp))
    pupil = Array2f(*rng.random((2, n)).astype(np.float32))
    times = []
    for k in range(repeats + 1):
        start = time.perf_counter()
        o, d, w = tracer.trace_from_sensor(uv, pupil, Float(525.0), dr.opaque(Float, 1e-4 * k))
        dr.eval(o, d, w)
        dr.sync_thread()
        times.append(time.perf_counter() - start)
    return n / min(times[1:])


def step_times(renderer, pattern, spp: int, steps: int = 3):
    import drjit as dr

    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()
    times, hits = [], []
    for s in range(steps):
        start = time.perf_counter()
        renderer.render(pattern, s * 2.5e-5, (s + 1) * 2.5e-5, seed=s, budget=spp)
        times.append(time.perf_counter() - start)
        hits.append(all(k["cache_hit"] for k in dr.kernel_history([dr.KernelType.JIT])))
    dr.set_flag(dr.JitFlag.KernelHistory, False)
    return times, hits


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="render all 124 steps of T = 31 x 4")
    args = parser.parse_args()
    bench = effective_setup(BenchSetup(), (256, 256), 31).bench  # the bench of a 256 x 256, T = 31 run
    start = time.perf_counter()
    tracer = cached_tracer(bench)
    print(f"tracer setup (layout, best focus): {time.perf_counter() - start:.2f} s")
    rng = np.random.default_rng(0)
    video = rng.random((31, bench.dmd.rows, bench.dmd.cols)).astype(np.float32)
    mask = (rng.random((bench.dmd.rows, bench.dmd.cols)) < 0.5).astype(np.float32)
    pixels = bench.roi_rows * bench.roi_cols
    print(f"{machine_line()}; ROI {bench.roi_rows} x {bench.roi_cols}, DMD {bench.dmd.rows} x {bench.dmd.cols} "
          f"{bench.dmd.layout}, engine 'mitsuba'")
    print()
    print("| mode | spp | scene load s | first step s | later step s | M paths/s | later steps reuse the kernel |")
    print("|---|---|---|---|---|---|---|")
    per_step_64 = {}
    for emissive in (False, True):
        cfg = RenderConfig(engine="mitsuba", emissive_dmd=emissive, diffraction=False, spp=64)
        start = time.perf_counter()
        renderer = make_engine(bench, cfg, tracer=tracer)
        load = time.perf_counter() - start
        for spp in (16, 64, 256):
            times, hits = step_times(renderer, video[0] * mask, spp)
            later = min(times[1:])
            if spp == 64:
                per_step_64[emissive] = (renderer, later)
            print(f"| {'emissive' if emissive else 'LED-lit'} | {spp} | {load:.2f} | {times[0]:.2f} | {later:.3f} | "
                  f"{pixels * spp / later / 1e6:.1f} | {'yes' if all(hits[1:]) else 'no'} |")
            load = 0.0
    for spp in (16, 64, 256):
        print(f"bare tracer, {spp:>3} rays/pixel: {bare_tracer_rays_per_s(tracer, bench, spp) / 1e6:.1f} M rays/s")
    renderer, _ = per_step_64[False]
    quarter = 1e-4 / 4
    timeline = [(s * quarter, (s + 1) * quarter, s // 4) for s in range(124)]
    steps = 124 if args.full else 8
    start = time.perf_counter()
    result = render_steps(renderer, video * mask, timeline[:steps])
    elapsed = time.perf_counter() - start
    total = elapsed / result.images.shape[0] * 124
    label = "measured" if args.full else f"extrapolated from {result.images.shape[0]} steps"
    print(f"\nT = 31 x 4 sub-steps at 64 spp, LED-lit: {total:.1f} s ({label})")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory: {peak:.0f} MiB")


if __name__ == "__main__":
    main()
