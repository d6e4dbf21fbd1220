"""Is the expansion's automatic damping the right one? The interpolations at 1-3 times it, on unseen scenes.

Bench shots (default bench and quality, ``camera.render_noise = 'add'``, SPCA, 256 x 256)
of photographs and procedural scenes that no method or rule was tuned on (other images,
motions and seeds than the scene suite's), reconstructed by NNI, cubic and
motion-compensated interpolation from the expansion (eq. 6) damped at ``factor`` times
its automatic value (``physics.misfit_level / 0.25``). Prints PSNR per scene and the
mean, and on how many scenes each factor is the best. PSNR only: nothing is timed.

Usage: ``python benchmarks/expansion_damping.py [--T 16] [--factors 1,1.5,2,3]``.
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import machine_line, psnr_damped

import scenes
from optics_sim.bench import BenchSetup, take_shot
from optics_sim.coded_aperture import MaskConfig, make_mask

SCENES = {
    "chelsea pan": ("photo", {"image": "chelsea", "motion": "pan", "speed": 1.5}),
    "rocket rotation": ("photo", {"image": "rocket", "motion": "rotate", "speed": 1.0}),
    "page zoom": ("photo", {"image": "page", "motion": "zoom", "speed": 0.01}),
    "camera deformation": ("photo", {"image": "camera", "motion": "deform", "speed": 2.0}),
    "astronaut flash": ("photo", {"image": "astronaut", "motion": "flash", "speed": 0.5}),
    "lightning, seed 3": ("lightning", {"seed": 3}),
    "disc": ("moving_disc", {}),
    "text occlusion": ("photo", {"image": "text", "motion": "occlusion", "speed": 3.0}),
}
METHODS = ("nni", "cubic", "motion")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--T", type=int, default=16)
    parser.add_argument("--factors", default="1,1.5,2,3")
    args = parser.parse_args()
    factors = [float(f) for f in args.factors.split(",")]
    mask = make_mask(MaskConfig("spca", args.T), (256, 256)).mask
    print(machine_line())
    print(f"T = {args.T}; PSNR (dB) at {' / '.join(f'x{f:g}' for f in factors)} the automatic damping")
    print()
    print("| scene | " + " | ".join(METHODS) + " |")
    print("|---|" + "---|" * len(METHODS))
    table = {m: [] for m in METHODS}
    for name, (scene, options) in SCENES.items():
        video = scenes.load_scene(scene, size=256, frames=args.T, **options)
        shot = take_shot(BenchSetup(), video, mask, seed=0, log=lambda _: None)
        cells = []
        for method in METHODS:
            psnr = [psnr_damped(video, shot.measurement, shot.operator, method, f) for f in factors]
            table[method].append(psnr)
            cells.append(" / ".join(f"{p:.2f}" for p in psnr))
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    means, best = [], []
    for method in METHODS:
        values = np.array(table[method])
        means.append(" / ".join(f"{v:.2f}" for v in values.mean(axis=0)))
        best.append(" / ".join(str(int(n)) for n in np.bincount(values.argmax(axis=1), minlength=len(factors))))
    print("| mean | " + " | ".join(means) + " |")
    print("| scenes where the factor is best | " + " | ".join(best) + " |")


if __name__ == "__main__":
    main()
