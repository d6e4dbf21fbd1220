"""The paper's 714 x 574 x 31 frame on the bench model: time and peak memory per stage, per method, and the lab path.

Each method is one fresh ``optics-sim run --size 574x714`` process (T = 31, default
quality, fan scene), timed by its own ``metrics.json`` stages and measured for peak
memory by ``/usr/bin/time -v``. Then the lab path at the same size: the NNI run with
``--export-lab``, ``optics-sim calibrate`` on the exported files and
``optics-sim reconstruct --calibration`` of the raw streak frame, scored against the
same scene as the run's reconstruction.

Usage: ``python benchmarks/paper_frame.py [--methods nni,gaptv,inr] [--no-lab]``. Prints tables.
Run it on a quiet machine: every stage is timed.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import machine_line

SIZE, T = "574x714", 31
STAGES = ("scene", "measurement.render", "measurement.calibration", "measurement.operator", "reconstruction",
          "outputs", "export_lab")


def _timed(args: list[str]) -> tuple[float, float]:
    """Run ``python -m optics_sim ARGS``; returns (wall s, peak GB)."""
    tic = time.perf_counter()
    done = subprocess.run(["/usr/bin/time", "-v", sys.executable, "-m", "optics_sim", *args], capture_output=True,
                          text=True)
    wall = time.perf_counter() - tic
    if done.returncode != 0:
        raise SystemExit(f"optics-sim {' '.join(args)} failed:\n{done.stderr[-2000:]}")
    peak_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", done.stderr).group(1))
    return wall, peak_kb / 1024**2


def _reconstruction(folder: Path) -> np.ndarray:
    from optics_sim import io

    channels, _ = io.read_exr(folder / "reconstruction.exr")
    return np.stack([channels[k] for k in sorted(channels)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="nni,gaptv,inr", help="methods, comma-separated (default nni,gaptv,inr)")
    parser.add_argument("--no-lab", action="store_true", help="skip the lab path")
    args = parser.parse_args()
    methods = args.methods.split(",")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for method in methods:
            extra = ["--export-lab", str(tmp / "lab")] if method == "nni" and not args.no_lab else []
            wall, peak = _timed(["run", "--size", SIZE, "--T", str(T), "--method", method, "--out",
                                 str(tmp / method), *extra])
            metrics = json.loads((tmp / method / "metrics.json").read_text())
            rows.append((method, wall, peak, metrics))
        print(f"# 714 x 574 x {T}, bench model, fan scene; {machine_line()}\n")
        print("| stage (s) | " + " | ".join(m for m, *_ in rows) + " |")
        print("|---|" + "---|" * len(rows))
        for stage in STAGES:
            cells = [metrics["seconds"].get(stage) for *_, metrics in rows]
            if any(c is not None for c in cells):
                print(f"| {stage} | " + " | ".join("-" if c is None else f"{c:.1f}" for c in cells) + " |")
        print("| **whole run (wall)** | " + " | ".join(f"**{w:.0f}**" for _, w, _, _ in rows) + " |")
        print("| peak memory (GB) | " + " | ".join(f"{p:.2f}" for _, _, p, _ in rows) + " |")
        print("| PSNR (dB) / SSIM | " + " | ".join(f"{m['psnr_db']:.2f} / {m['ssim']:.3f}" for *_, m in rows) + " |")
        print("| calibration residual (px) | "
              + " | ".join(f"{m['calibration']['residual_px']:.3f}" for *_, m in rows) + " |")
        if args.no_lab or "nni" not in methods:
            return
        import reconstruct
        import scenes

        video = scenes.load_scene("fan", size=tuple(int(v) for v in SIZE.split("x")), frames=T)
        lab = tmp / "lab"
        print("\n| lab path step | wall (s) | peak (GB) | result |")
        print("|---|---|---|---|")
        wall, peak = _timed(["calibrate", str(lab), "--out", str(tmp / "cal")])
        cal = json.loads((tmp / "cal" / "calibration.json").read_text())
        print(f"| calibrate | {wall:.1f} | {peak:.2f} | {cal['magnification_px']:.4f} px per DMD px, residual "
              f"{cal['residual_px']:.3f} px, PSF sigma {cal['psf_sigma_px']:.2f} px |")
        for method in methods:
            wall, peak = _timed(["reconstruct", str(lab / "streak.png"), "--calibration",
                                 str(tmp / "cal" / "calibration.npz"), "--mask", str(lab / "patterns" / "mask.png"),
                                 "--method", method, "--out", str(tmp / f"rec_{method}")])
            from_lab = reconstruct.video_metrics(video, _reconstruction(tmp / f"rec_{method}"))["psnr_db"]
            run_psnr = next(m["psnr_db"] for name, *_, m in rows if name == method)
            print(f"| reconstruct {method} | {wall:.1f} | {peak:.2f} | {from_lab:.2f} dB (the run: "
                  f"{run_psnr:.2f} dB) |")


if __name__ == "__main__":
    main()
