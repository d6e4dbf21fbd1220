"""Monte-Carlo noise per second: the Mitsuba (backward) render vs the forward light tracer.

On one coded frame of the default bench (an SPCA of T = 31 on a 256 x 256 diamond
DMD, real doublets, the sensor ROI of the T = 31 shot, 10 us step window of the
sweep), for each engine and sample budget: seconds per step (after the first, which
compiles), the relative Monte-Carlo noise ``std(a - b) / sqrt(2) / mean`` over the
pixels that receive light (two renders with different seeds), the efficiency
``1 / (noise^2 * seconds)`` and the total power relative to the highest-budget
Mitsuba render (both engines are unbiased, so it should be 1).

Run: ``python benchmarks/render_noise.py``.
"""

from __future__ import annotations

import time

import numpy as np
from _common import machine_line

import optics_sim  # noqa: F401  (libLLVM before drjit)
from optics_sim.bench import BenchSetup, effective_setup
from optics_sim.coded_aperture import MaskConfig, make_mask
from optics_sim.optics.tracer import cached_tracer
from optics_sim.render.config import RenderConfig
from optics_sim.render.engine import make_engine

BUDGETS = {"mitsuba": [16, 64, 256], "light_trace": [256, 1024, 4096]}  # spp / rays per lit mirror


def main() -> None:
    T = 31
    setup = effective_setup(BenchSetup(), (256, 256), T)
    bench = setup.bench
    tracer = cached_tracer(bench)
    pattern = make_mask(MaskConfig("spca", T), (256, 256)).mask.astype(np.float32)
    t0 = 0.5 * bench.galvo.duration_s
    t1 = t0 + 1e-5
    rows = []
    reference = None
    for engine, budgets in BUDGETS.items():
        for budget in budgets:
            key = "spp" if engine == "mitsuba" else "rays_per_mirror"
            cfg = RenderConfig(engine=engine, diffraction=False, **{key: budget})
            renderer = make_engine(bench, cfg, tracer=tracer)
            renderer.render(pattern, t0, t1, seed=99)  # compile
            tic = time.perf_counter()
            a = renderer.render(pattern, t0, t1, seed=1)
            seconds = time.perf_counter() - tic
            b = renderer.render(pattern, t0, t1, seed=2)
            lit = (a + b) > 0.05 * (a + b).max()
            noise = float(np.std((a - b)[lit]) / np.sqrt(2) / (0.5 * (a + b)[lit].mean()))
            if engine == "mitsuba":
                reference = 0.5 * float((a + b).sum())
            rows.append((engine, key, budget, seconds, noise, 1.0 / (noise**2 * seconds), 0.5 * float((a + b).sum())))
            print(rows[-1], flush=True)
    print(f"\nOne SPCA frame (T = {T}) of the default bench, {bench.roi_rows} x {bench.roi_cols} ROI; {machine_line()}")
    print("| engine | budget | s / step | relative noise (lit pixels) | efficiency 1/(noise^2 s) "
          "| power / Mitsuba 256 spp |")
    print("|---|---|---|---|---|---|")
    for engine, key, budget, seconds, noise, eff, power in rows:
        print(f"| {engine} | {budget} {key} | {seconds:.3f} | {noise:.3f} | {eff:.3g} | {power / reference:.4f} |")


if __name__ == "__main__":
    main()
