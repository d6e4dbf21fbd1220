"""Benchmark the relay tracer: rays per second, compile vs later steps, float32 accuracy.

A "step" traces every pixel of a ``rows x cols`` sensor region at ``spp`` samples
per pixel for one (galvo angle, wavelength, seed), the way one time step of the
render would; samples are drawn inside the kernel (PCG32) and the per-step
values are ``dr.opaque``, so one compiled kernel must serve all steps. The
kernel history shows whether a later step launched a kernel the first step did
not have, and how long LLVM compiled in each.

Run: ``python benchmarks/trace.py [--rows 400 --cols 400 --spp 16 64 256 --steps 4]``
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import drjit as dr
import numpy as np
from _common import machine_line
from drjit.llvm.ad import PCG32, Array2f, Array2f64, Float, Float64, UInt32, UInt64

from optics_sim.bench import BenchSetup, effective_setup
from optics_sim.optics.tracer import RelayTracer

CHUNK = 1 << 22


def trace_step(tracer, spp, angle, wavelength, seed, rows, cols) -> float:
    """Trace one step in chunks; returns the summed weight (forces evaluation)."""
    total, n_all = 0.0, rows * cols * spp
    pitch = tracer.bench.pitch_mm
    for start in range(0, n_all, CHUNK):
        n = min(CHUNK, n_all - start)
        idx = dr.arange(UInt32, n) + dr.opaque(UInt32, start)
        pix = idx // spp
        i, j = pix // cols, pix % cols
        rng = PCG32(n, initstate=dr.opaque(UInt64, seed), initseq=UInt64(idx))
        u = (Float(j) - (cols - 1) / 2 + rng.next_float32() - 0.5) * pitch
        v = ((rows - 1) / 2 - Float(i) + rng.next_float32() - 0.5) * pitch
        pupil = Array2f(rng.next_float32(), rng.next_float32())
        _, _, w = tracer.trace_from_sensor(Array2f(u, v), pupil, dr.opaque(Float, wavelength),
                                           dr.opaque(Float, angle))
        total += float(dr.sum(w)[0])
    return total


def jit_kernels(history) -> tuple[set, float]:
    """Hashes of the JIT kernels launched, and their total LLVM compile time (ms)."""
    jit = [k for k in history if k.get("type") == dr.KernelType.JIT]
    return {k["hash"] for k in jit}, sum(k.get("backend_time", 0.0) for k in jit)


def landing_error_um(tracer, n=200_000, seed=1) -> tuple[float, float]:
    """Max and RMS difference (um) of DMD landing points, float32 vs float64."""
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(-1.0, 1.0, (2, n))
    p = rng.random((2, n))
    hits = []
    for A2, F in ((Array2f, Float), (Array2f64, Float64)):
        o, d, w = tracer.trace_from_sensor(A2(u, v), A2(p[0], p[1]), F(525.0), F(2e-4))
        o, d = np.asarray(o, float), np.asarray(d, float)
        hits.append((o[:2] - o[2] * d[:2] / d[2], np.asarray(w) > 0))
    ok = hits[0][1] & hits[1][1]
    err = np.linalg.norm(hits[0][0][:, ok] - hits[1][0][:, ok], axis=0) * 1e3
    return float(err.max()), float(np.sqrt(np.mean(err ** 2)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=400)
    ap.add_argument("--cols", type=int, default=400)
    ap.add_argument("--spp", type=int, nargs="+", default=[16, 64, 256])
    ap.add_argument("--steps", type=int, default=4)
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    # A random sub-micrometre defocus (depth of focus: ~40 um) changes the kernel's literals, so the first step
    # really compiles instead of loading Dr.Jit's on-disk kernel cache.
    cold = float(np.random.default_rng().uniform(0.05, 0.5))
    bench = effective_setup(BenchSetup(), (256, 256), 31).bench
    tracer = RelayTracer(dataclasses.replace(bench, roi_rows=args.rows, roi_cols=args.cols, defocus_um=cold))
    print(f"tracer set-up (layout + best focus): {time.perf_counter() - t0:.2f} s")
    print(f"{machine_line()}; {dr.thread_count()} Dr.Jit threads, LLVM backend")
    print(f"region {args.rows} x {args.cols}, chunks of {CHUNK} rays\n")
    header = (f"{'spp':>5} {'rays/step':>11} {'first step s':>13} {'later step s':>13} "
              f"{'Mrays/s later':>14} {'compile ms first/later':>23} {'new kernels later':>18}")
    print(header)
    print("-" * len(header))
    for spp in args.spp:
        rays = args.rows * args.cols * spp
        times, hashes, compile_ms = [], [], []
        for step in range(args.steps):
            angle = -5e-4 + 1e-3 * step / max(1, args.steps - 1)
            wavelength = 510.0 + 10.0 * step
            with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
                t = time.perf_counter()
                trace_step(tracer, spp, angle, wavelength, 1000 + step, args.rows, args.cols)
                times.append(time.perf_counter() - t)
                seen, ms = jit_kernels(dr.kernel_history())
                hashes.append(seen)
                compile_ms.append(ms)
        later = float(np.median(times[1:])) if len(times) > 1 else times[0]
        new_later = len(set().union(*hashes[1:]) - hashes[0]) if len(hashes) > 1 else 0
        ms = f"{compile_ms[0]:.0f} / {sum(compile_ms[1:]):.0f}"
        print(f"{spp:>5} {rays:>11d} {times[0]:>13.3f} {later:>13.3f} {rays / later / 1e6:>14.1f} "
              f"{ms:>23} {new_later:>18d}")
    mx, rms = landing_error_um(tracer)
    print(f"\nfloat32 vs float64 DMD landing point: max {mx:.4f} um, RMS {rms:.4f} um "
          f"(DMD pixel {tracer.bench.dmd.pitch_um} um)")


if __name__ == "__main__":
    main()
