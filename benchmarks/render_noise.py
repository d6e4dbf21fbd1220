"""Monte-Carlo noise per second of every render engine, and the default run's stages.

On one coded frame of the default bench (an SPCA of T = 31 on a 256 x 256 diamond
DMD, real doublets, the sensor ROI of the T = 31 shot, 10 us step window of the
sweep), for each engine and sample budget: seconds per step (after the first, which
compiles), the relative Monte-Carlo noise ``std(a - b) / sqrt(2) / mean`` over the
pixels that receive light (two renders with different seeds), the efficiency
``1 / (noise^2 * seconds)`` and the total power relative to the highest-budget
backward Mitsuba render (all engines are unbiased, so it should be 1).

Then the default run (``optics-sim run`` with no arguments, in this process after the
engines above warmed it): its stage times, the calibration residual and the lit-pixel
noise of its engine at its budget.

Run: ``python benchmarks/render_noise.py``.
"""

from __future__ import annotations

import time

import numpy as np
from _common import machine_line, no_options

import optics_sim  # noqa: F401  (libLLVM before drjit)
from optics_sim.bench import BenchSetup, effective_setup
from optics_sim.coded_aperture import MaskConfig, make_mask
from optics_sim.optics.tracer import cached_tracer
from optics_sim.render.config import RenderConfig
from optics_sim.render.engine import make_engine

BUDGETS = {"mitsuba": [16, 64, 256], "mitsuba_forward": [256, 1024, 4096],
           "light_trace": [256, 1024, 4096]}  # spp / rays per lit mirror


def main() -> None:
    no_options(__doc__)
    T = 31
    setup = effective_setup(BenchSetup(), (256, 256), T)
    bench = setup.bench
    tracer = cached_tracer(bench)
    pattern = make_mask(MaskConfig("spca", T), (256, 256)).mask.astype(np.float32)
    t0 = 0.5 * bench.galvo.duration_s
    t1 = t0 + 1e-5
    rows = []
    for engine, budgets in BUDGETS.items():
        for budget in budgets:
            key = "spp" if engine == "mitsuba" else "rays_per_mirror"
            cfg = RenderConfig(engine=engine, diffraction=False, **{key: budget})
            seconds, noise, power = _measure(make_engine(bench, cfg, tracer=tracer), pattern, t0, t1)
            rows.append((engine, key, budget, seconds, noise, 1.0 / (noise**2 * seconds), power))
    reference = rows[len(BUDGETS["mitsuba"]) - 1][-1]
    print(f"\nOne SPCA frame (T = {T}) of the default bench, {bench.roi_rows} x {bench.roi_cols} ROI; {machine_line()}")
    print("| engine | budget | s / step | relative noise (lit pixels) | efficiency 1/(noise^2 s) "
          "| power / mitsuba 256 spp |")
    print("|---|---|---|---|---|---|")
    for engine, key, budget, seconds, noise, eff, power in rows:
        print(f"| {engine} | {budget} {key} | {seconds:.3f} | {noise:.3f} | {eff:.3g} | {power / reference:.4f} |")
    efficiency = {engine: max(r[5] for r in rows if r[0] == engine) for engine in BUDGETS}
    print(f"\nBest efficiency, mitsuba_forward / light_trace: "
          f"{efficiency['mitsuba_forward'] / efficiency['light_trace']:.2f}")
    _default_run(setup, tracer, pattern, t0, t1)


def _measure(renderer, pattern, t0, t1):
    """Seconds of one step (compiled), relative lit-pixel noise and power of ``renderer``."""
    renderer.render(pattern, t0, t1, seed=99)  # compile
    tic = time.perf_counter()
    a = renderer.render(pattern, t0, t1, seed=1)
    seconds = time.perf_counter() - tic
    b = renderer.render(pattern, t0, t1, seed=2)
    lit = (a + b) > 0.05 * (a + b).max()
    noise = float(np.std((a - b)[lit]) / np.sqrt(2) / (0.5 * (a + b)[lit].mean()))
    return seconds, noise, 0.5 * float((a + b).sum())


def _default_run(setup, tracer, pattern, t0, t1) -> None:
    """Stage times of ``optics-sim run`` with no arguments, and its engine's noise at its budget."""
    import dataclasses
    import tempfile
    from pathlib import Path

    from optics_sim.bench.setup import QUALITIES
    from optics_sim.run import RunConfig, run

    cfg = RunConfig()
    with tempfile.TemporaryDirectory() as tmp:
        tic = time.perf_counter()
        metrics = run(cfg, Path(tmp) / "run", log=lambda *_: None)
        total = time.perf_counter() - tic
    render = setup.render
    key = "spp" if render.engine == "mitsuba" else "rays_per_mirror"
    budget = QUALITIES[cfg.camera.quality][key]
    engine = make_engine(setup.bench, dataclasses.replace(render, diffraction=False, **{key: budget}), tracer=tracer)
    _, noise, _ = _measure(engine, pattern, t0, t1)
    print(f"\nDefault run (engine {render.engine}, {budget} {key}), warm process: {total:.1f} s end to end")
    print("| stage | seconds |")
    print("|---|---|")
    for name, seconds in sorted(metrics["seconds"].items()):
        print(f"| {name} | {seconds:.2f} |")
    print(f"calibration residual {metrics['calibration']['residual_px']:.3f} px; lit-pixel noise of one step "
          f"{noise:.3f}; {cfg.recon.method} {metrics['psnr_db']:.2f} dB")


if __name__ == "__main__":
    main()
