"""The render's two diffraction models on the default bench run: what the wavefront PSF changes.

For each ``render.diffraction_psf`` (``airy``, ``wavefront``) and each method, one fresh
``optics-sim run`` of the default scene and bench (256 x 256 x 31, fan) with that
setting; the table lists the calibration's fitted blur and residual, the stages' seconds
and the reconstruction's PSNR / SSIM, from each run's ``metrics.json``. The accuracy of
the two models against the wavefront PSF itself is ``tests/render/test_psf_offsets.py``.

Usage: ``python benchmarks/diffraction_models.py [--methods nni,gaptv] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from _common import machine_line

from optics_sim.cli import main as cli

MODELS = ("airy", "wavefront")


def run(model: str, method: str, out: Path) -> dict:
    folder = out / f"{model}_{method}"
    cli(["run", "--method", method, "--set", f"render.diffraction_psf={model}", "--out", str(folder), "--overwrite"])
    metrics = json.loads((folder / "metrics.json").read_text())
    seconds = metrics["seconds"]
    return {"sigma": metrics["calibration"]["psf_sigma_px"], "residual": metrics["calibration"]["residual_px"],
            "load": seconds["measurement.bench_load"], "render": seconds["measurement.render"],
            "psnr": metrics["psnr_db"], "ssim": metrics["ssim"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="nni,gaptv")
    parser.add_argument("--out", type=Path, default=None, help="keep the runs here (default: a temporary folder)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        rows = [(model, method, run(model, method, out)) for model in MODELS for method in args.methods.split(",")]
    print(machine_line())
    print("\n| `diffraction_psf` | method | blur sigma (px) | calibration residual (px) | bench load (s) "
          "| render (s) | PSNR (dB) / SSIM |")
    print("|---|---|---|---|---|---|---|")
    for model, method, r in rows:
        print(f"| {model} | {method} | {r['sigma']:.3f} | {r['residual']:.4f} | {r['load']:.1f} | {r['render']:.1f} "
              f"| {r['psnr']:.2f} / {r['ssim']:.3f} |")


if __name__ == "__main__":
    main()
