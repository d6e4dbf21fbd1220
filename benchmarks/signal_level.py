"""How much a render's Monte-Carlo noise moves the signal level ``camera.signal_e`` sets.

``camera.signal_e`` scales the LED so that the brightest 1 % of the expected-photoelectron
image reach it (:func:`optics_sim.radiometry.signal_scale`). The render estimates that image
with noise, and the brightest pixels of a noisy image overstate their expected values. For
each engine and quality, on three scenes (64 x 64, T = 8, SPCA, the default bench), the level
of one render pass relative to a converged one (light tracer, ``high``, 4 passes), the
brightest pixels chosen on the image as it is (``choose_sigma_px = 0``) and on the image
smoothed by 1 and 2 px (2, the default), their own values averaged. Positive: the render
reads brighter, so the shot gets less light. Last, per scene, how far the converged render's
level chosen at 2 px lies under the brightest 1 % of its pixels (what the choice costs the
definition).

Run: ``python benchmarks/signal_level.py`` (about 20 s here).
"""

from __future__ import annotations

import numpy as np
from _common import machine_line, no_options

import optics_sim  # noqa: F401  (libLLVM before drjit)
from optics_sim.bench import BenchSetup, CameraConfig, effective_setup
from optics_sim.bench.camera import BenchCamera
from optics_sim.coded_aperture import MaskConfig, make_mask
from optics_sim.radiometry import brightest_mean
from optics_sim.render.config import RenderConfig
from scenes import load_scene

T, SIZE = 8, 64
RENDERS = (("light_trace", "draft"), ("light_trace", "default"), ("mitsuba_forward", "default"),
           ("mitsuba", "draft"), ("mitsuba", "default"))
CHOICE_SIGMA_PX = (0.0, 1.0, 2.0)


def levels(engine: str, quality: str, video: np.ndarray, mask: np.ndarray, passes: int = 1) -> list[float]:
    setup = BenchSetup(render=RenderConfig(engine=engine), camera=CameraConfig(quality=quality))
    camera = BenchCamera(effective_setup(setup, video.shape[1:], video.shape[0]))
    _, mean_e = camera.render_shot(video, mask, passes=passes)
    return [brightest_mean(mean_e, choose_sigma_px=s) for s in CHOICE_SIGMA_PX]


def main() -> None:
    no_options(__doc__)
    print(machine_line())
    mask = make_mask(MaskConfig("spca", T), (SIZE, SIZE)).mask
    scenes = {"spinner": load_scene("spinner", size=SIZE, frames=T),
              "drop40": load_scene("cacti:drop40", size=SIZE, frames=T),
              "moving_disc": load_scene("moving_disc", size=SIZE, frames=T)}
    header = " | ".join("chosen as is" if s == 0 else f"on {s:g} px smoothing" for s in CHOICE_SIGMA_PX)
    print(f"| scene | engine | quality | level - converged (%), {header} |")
    print("|---" * (3 + len(CHOICE_SIGMA_PX)) + "|")
    references = {}
    for name, video in scenes.items():
        reference = references[name] = levels("light_trace", "high", video, mask, passes=4)
        for engine, quality in RENDERS:
            cells = " | ".join(f"{100 * (v / r - 1):+.1f}" for v, r in zip(levels(engine, quality, video, mask),
                                                                       reference, strict=True))
            print(f"| {name} | {engine} | {quality} | {cells} |", flush=True)
    print("\n| scene | converged level chosen at 2 px / as is |")
    print("|---|---|")
    for name, reference in references.items():
        print(f"| {name} | {reference[CHOICE_SIGMA_PX.index(2.0)] / reference[0]:.3f} |")


if __name__ == "__main__":
    main()
