"""Make the documentation's figures (``docs/figures/*.png``) from the toolkit itself.

Each figure is computed by the same code a user runs: the optics report (spot diagrams,
wavefront PSFs across the field, relative illumination), the SPCA coverage map, the
EMVA 1288 photon-transfer curve of the sensor model, a close-up of the DMD's mirrors on
the sensor grid, its diffraction orders against the relay's acceptance, and a lab
calibration report (a 256 x 256 bench run exported as lab files, then
``optics-sim calibrate``), and the open DMD's irradiance at the paper's 714 x 574 frame.
Takes about a minute and a half.

Usage: ``python scripts/docs_figures.py [--out docs/figures]``.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def photon_transfer_figure(path: Path) -> None:
    """Variance against mean of simulated flat-field pairs, with the fitted gain line."""
    from optics_sim.sensor import Sensor, SensorConfig
    from optics_sim.sensor.photon_transfer import analyse_photon_transfer, simulate_flat_pairs

    photons = np.linspace(0.0, 30_000.0, 31)[1:]
    sensor = Sensor(SensorConfig())
    bright = simulate_flat_pairs(sensor, photons, exposure_s=1e-3, rng=1)
    dark = simulate_flat_pairs(sensor, [0.0], exposure_s=1e-3, rng=101)[0]
    ptc = analyse_photon_transfer(bright, dark, photons=photons)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    ax.plot(ptc.mean_dn[~ptc.fitted], ptc.variance_dn2[~ptc.fitted], "o", mfc="none", color="0.5", label="not fitted")
    ax.plot(ptc.mean_dn[ptc.fitted], ptc.variance_dn2[ptc.fitted], "o", label="fitted (up to 70 % of saturation)")
    x = np.linspace(0, ptc.mean_dn.max(), 50)
    ax.plot(x, ptc.system_gain_dn_per_e * x, "-", label=f"K = {ptc.system_gain_dn_per_e:.4f} DN/e-")
    ax.set_xlabel("mean - dark mean (DN)")
    ax.set_ylabel("temporal variance - dark variance (DN$^2$)")
    ax.set_title(f"photon transfer (EMVA 1288) of the CMV4000 model\nread noise {ptc.read_noise_e:.1f} e-, "
                 f"saturation capacity {ptc.saturation_capacity_e:.0f} e-", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def dmd_closeup_figure(path: Path, bench) -> None:
    """A few DMD mirrors (the clipped polygons) imaged on the sensor, over its pixel grid."""
    from optics_sim.optics.bench import build_layout
    from optics_sim.optics.grating import mirror_polygon_mm

    plt = _pyplot()
    magnification = abs(build_layout(bench).magnification)
    pixel = bench.sensor_pitch_um * 1e-3
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
    import dataclasses

    for ax, layout in zip(axes, ("diamond", "square"), strict=True):
        dmd = dataclasses.replace(bench.dmd, layout=layout)
        a1, a2 = dmd.lattice_vectors_mm()
        polygon = mirror_polygon_mm(dmd)
        for i in range(-3, 4):
            for j in range(-3, 4):
                centre = i * a1 + j * a2
                shape = (polygon + centre) * magnification / pixel
                ax.fill(shape[:, 0], shape[:, 1], color="tab:blue", alpha=0.55, lw=0)
                ax.plot(*(centre * magnification / pixel), "k.", ms=2)
        for g in np.arange(-6, 7) + 0.5:
            ax.axhline(g, color="0.4", lw=0.5)
            ax.axvline(g, color="0.4", lw=0.5)
        ax.set_xlim(-5, 5)
        ax.set_ylim(-5, 5)
        ax.set_aspect("equal")
        ax.set_xlabel("sensor column (px)")
        ax.set_ylabel("sensor row (px)")
        ax.set_title(f"{layout} DMD imaged at {magnification:.3f}x: mirrors (blue) over 5.5 um pixels", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def grating_figure(path: Path, bench, render) -> None:
    """The DMD's diffraction orders for a plane wave on the LED axis, against the relay's acceptance."""
    import math

    from optics_sim.optics.bench import build_layout
    from optics_sim.optics.grating import grating_orders
    from optics_sim.render.scene import led_azimuth_rad, led_placement

    plt = _pyplot()
    na = 0.115 * abs(build_layout(bench).magnification)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.8))
    import dataclasses

    for ax, layout in zip(axes, ("diamond", "square"), strict=True):
        b = dataclasses.replace(bench, dmd=dataclasses.replace(bench.dmd, layout=layout))
        centre, _ = led_placement(b, render)
        azimuth = led_azimuth_rad(layout)
        orders = grating_orders(b.dmd, b.design_wavelength_nm, -centre / np.linalg.norm(centre), azimuth)
        sx, sy = (orders.direction[:, :2] / orders.direction[:, 2:]).T
        near = np.hypot(sx, sy) < 0.3
        ax.scatter(np.degrees(np.arctan(sx[near])), np.degrees(np.arctan(sy[near])),
                   s=2000 * orders.efficiency[near], c="tab:red", alpha=0.7)
        ring = np.linspace(0, 2 * np.pi, 200)
        half = math.degrees(math.asin(na))
        ax.plot(half * np.cos(ring), half * np.sin(ring), "k-", lw=1)
        inside = near & (np.hypot(sx, sy) <= math.tan(math.asin(na)))
        ax.set_aspect("equal")
        ax.set_xlabel("angle x (deg)")
        ax.set_ylabel("angle y (deg)")
        ax.set_title(f"{layout}: orders (area ~ efficiency), relay acceptance {half:.1f} deg\n"
                     f"{inside.sum()} orders inside carry {orders.efficiency[inside].sum() / orders.fill_factor:.3f} "
                     "of the reflected light", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def open_dmd_figure(path: Path, config) -> None:
    """The paper's 714 x 574 frame, every mirror on during frame 0: the rendered irradiance on the sensor."""
    from optics_sim.bench.calibration import capture_budget
    from optics_sim.bench.camera import BenchCamera
    from optics_sim.bench.setup import effective_setup

    setup = effective_setup(config.bench_setup, (574, 714), 31)
    camera = BenchCamera(setup)
    pattern = np.ones(setup.bench.dmd.shape, np.float32)
    period = setup.exposure.frame_period_s
    image = camera.exposure_image(pattern, 0.0, period, seed=1, budget=capture_budget(camera, pattern))
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [1.4, 1]})
    lit = image > 0.5 * image.max()
    low, high = np.percentile(image[lit], [1, 99])
    im = axes[0].imshow(image, cmap="viridis", vmin=0, vmax=high)
    fig.colorbar(im, ax=axes[0], label="photoelectrons (LED as configured)")
    axes[0].set_xlabel("sensor column (px)")
    axes[0].set_ylabel("sensor row (px)")
    axes[0].set_title("open DMD (714 x 574 mirrors) during frame 0", fontsize=9)
    rows = np.nonzero(lit.any(axis=1))[0]
    middle = rows[len(rows) // 2]
    # The render's Monte-Carlo noise (a quarter of the ray budget, as the calibration's
    # flat) averaged over 32 rows and 16 columns.
    band = image[middle - 16: middle + 16].mean(axis=0)
    smooth = np.convolve(band, np.ones(16) / 16, mode="same")
    on = band > 0.5 * band.max()
    on[:8] = on[-8:] = False
    axes[1].plot(np.nonzero(on)[0], smooth[on] / np.median(smooth[on]), lw=1)
    axes[1].set_xlabel("sensor column (px)")
    axes[1].set_ylabel("irradiance / median")
    axes[1].set_title("32 central rows, 16-px running mean", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    from optics_sim.bench.setup import effective_setup
    from optics_sim.coded_aperture import MaskConfig
    from optics_sim.run.commands import calibrate_command, mask_command, optics_command
    from optics_sim.run.config import RunConfig
    from optics_sim.run.pipeline import run

    config = RunConfig()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        optics_command(config, tmp / "optics")
        for name in ("spots", "wavefront_psf", "relative_illumination", "distortion"):
            shutil.copy(tmp / "optics" / f"{name}.png", args.out / f"optics_{name}.png")
        mask_command(MaskConfig("spca", 16), (128, 128), tmp / "mask")
        shutil.copy(tmp / "mask" / "coverage.png", args.out / "spca_coverage.png")
        run(config, tmp / "run", export_lab=tmp / "lab", log=lambda *_: None)
        calibrate_command(tmp / "lab", tmp / "cal", log=lambda *_: None)
        shutil.copy(tmp / "cal" / "calibration_report.png", args.out / "calibration_report.png")
        shutil.copy(tmp / "run" / "raw_preview.png", args.out / "raw_preview.png")
    photon_transfer_figure(args.out / "photon_transfer.png")
    setup = effective_setup(config.bench_setup, (config.scene.rows, config.scene.cols), config.mask.T)
    dmd_closeup_figure(args.out / "dmd_closeup.png", setup.bench)
    grating_figure(args.out / "dmd_grating_orders.png", setup.bench, config.render)
    open_dmd_figure(args.out / "open_dmd_714x574.png", config)
    for path in sorted(args.out.glob("*.png")):
        print(path)


if __name__ == "__main__":
    main()
