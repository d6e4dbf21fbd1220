"""Is the expansion's automatic damping the right one? Multiples of it on unseen scenes, for both blur models.

Bench shots (default bench and quality, ``camera.render_noise = 'add'``, SPCA, 256 x 256)
of photographs and procedural scenes that no method or rule was tuned on (other images,
motions and seeds than the scene suite's), reconstructed from the expansion (eq. 6)
damped at ``factor`` times its automatic value (``physics.misfit_level / 0.25``), each
through its calibration with the median Gaussian blur and with the kernels measured
from its dots (``camera.field_psf``); the frame-to-frame changes weighted as each method
asks (``ForwardOperator.expand``'s ``temporal``) or, with ``--temporal``, for all alike
(``auto``, which scales with the damping, or a number; 0: none). Prints PSNR per scene,
method and blur, the mean, and on how many scenes each factor is the best. PSNR only:
nothing is timed.

Usage: ``python benchmarks/expansion_damping.py [--T 16] [--factors 1,2] [--temporal 0]
[--methods nni,cubic,motion,gaptv]``.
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
METHODS = ("nni", "cubic", "motion", "gaptv")
BLURS = ("median Gaussian", "kernels")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--T", type=int, default=16)
    parser.add_argument("--factors", default="1,2")
    parser.add_argument("--temporal", default=None, help="the weight of the frame-to-frame changes for every method: "
                        "'auto' or a number (0: none); by default as each method asks")
    parser.add_argument("--methods", default=",".join(METHODS))
    args = parser.parse_args()
    factors = [float(f) for f in args.factors.split(",")]
    temporal = args.temporal if args.temporal in (None, "auto") else float(args.temporal)
    methods = args.methods.split(",")
    mask = make_mask(MaskConfig("spca", args.T), (256, 256)).mask
    print(machine_line())
    print(f"T = {args.T}; PSNR (dB) at {' / '.join(f'x{f:g}' for f in factors)} the automatic damping, "
          f"frame-to-frame weight {args.temporal or 'as each method asks'}\n")
    columns = [(method, blur) for method in methods for blur in BLURS]
    print("| scene | " + " | ".join(f"{method}, {blur}" for method, blur in columns) + " |")
    print("|---|" + "---|" * len(columns))
    table = {column: [] for column in columns}
    for name, (scene, options) in SCENES.items():
        video = scenes.load_scene(scene, size=256, frames=args.T, **options)
        shot = take_shot(BenchSetup(), video, mask, seed=0, log=lambda _: None)
        operators = {blur: shot.calibration.operator(mask, field_psf=blur == "kernels") for blur in BLURS}
        cells = []
        for method, blur in columns:
            psnr = [psnr_damped(video, shot.measurement, operators[blur], method, f, temporal) for f in factors]
            table[method, blur].append(psnr)
            cells.append(" / ".join(f"{p:.2f}" for p in psnr))
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    means, best = [], []
    for column in columns:
        values = np.array(table[column])
        means.append(" / ".join(f"{v:.2f}" for v in values.mean(axis=0)))
        best.append(" / ".join(str(int(n)) for n in np.bincount(values.argmax(axis=1), minlength=len(factors))))
    print("| mean | " + " | ".join(means) + " |")
    print("| scenes where the factor is best | " + " | ".join(best) + " |")


if __name__ == "__main__":
    main()
