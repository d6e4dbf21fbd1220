"""Table and figure of the magnification / pixel-mismatch study against the calibrated pixel ratio.

Reads the results of ``optics-sim study docs/studies/magnification_shared.toml --out DIR``
and prints, per relay-1 lens and DMD pitch, the pixel ratio the calibration measured
(sensor pixels per DMD pixel) with PSNR / SSIM per scene and their mean; draws PSNR and
SSIM against that ratio, one line per lens.

Usage: ``python benchmarks/magnification_study.py DIR [--figure docs/studies/figures/magnification_ratio.png]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd


def summary(results: pd.DataFrame) -> pd.DataFrame:
    """Mean over scenes per (lens 2, DMD pitch), with the calibrated ratio."""
    ok = results[results["status"] == "ok"].copy()
    ok["scene"] = ok["scene.name"].map(lambda s: Path(s).stem)
    keys = ["bench.lens2", "bench.dmd.pitch_um"]
    table = ok.pivot_table(index=keys, columns="scene", values="psnr_db")
    table["ratio"] = ok.groupby(keys)["metrics.calibration.magnification_px"].mean()
    table["residual_px"] = ok.groupby(keys)["metrics.calibration.residual_px"].mean()
    table["psnr_mean"] = ok.groupby(keys)["psnr_db"].mean()
    table["ssim_mean"] = ok.groupby(keys)["ssim"].mean()
    return table.reset_index()


def figure(table: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for lens, part in table.groupby("bench.lens2"):
        part = part.sort_values("ratio")
        for ax, col in zip(axes, ("psnr_mean", "ssim_mean"), strict=True):
            ax.plot(part["ratio"], part[col], "o-", label=f"lens 2 = {lens}")
    for ax, label in zip(axes, ("PSNR (dB)", "SSIM"), strict=True):
        for r in (1, 2, 3):
            ax.axvline(r, color="0.8", lw=0.8, zorder=0)
        ax.set(xlabel="calibrated pixel ratio (sensor px per DMD px)", ylabel=label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("NNI on bench shots (SPCA, T = 16, 128 x 128 crops of drop40 and runner40)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study_dir", type=Path)
    parser.add_argument("--figure", type=Path, default=Path("magnification_ratio.png"))
    args = parser.parse_args()
    path = args.study_dir / "results.csv"
    table = summary(pd.read_csv(path))
    with pd.option_context("display.width", 200):
        print(table.round(3).to_string(index=False))
    best = table.loc[table["psnr_mean"].idxmax()]
    print(f"\nbest: lens 2 {best['bench.lens2']}, pitch {best['bench.dmd.pitch_um']} um, ratio {best['ratio']:.3f}, "
          f"{best['psnr_mean']:.2f} dB; spread over the grid {np.ptp(table['psnr_mean']):.2f} dB")
    figure(table, args.figure)
    print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
