"""The optics report: analyses of a bench written as ``optics.json`` plus figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config import config_hash
from ..io import write_json
from . import analysis, diffraction, plots
from .bench import ROLES, BenchConfig
from .ghosts import relay_ghosts
from .tracer import RelayTracer


def optics_summary(bench: BenchConfig, *, n_pupil: int = 32) -> tuple[dict, dict]:
    """Compute the report's numbers.

    Returns
    -------
    summary : dict
        JSON-ready figures (keys listed in docs/optics.md).
    data : dict
        Arrays and :class:`Spot` objects for the figures.
    """
    tracer = RelayTracer(bench)
    lay = tracer.layout
    wl = bench.design_wavelength_nm
    fields = analysis.field_points_mm(bench)
    band = list(np.linspace(*bench.band_nm, 5))
    spots = {n: analysis.spot(tracer, xy, wavelengths_nm=band, n_pupil=n_pupil)
             for n, xy in fields.items()}
    x_mm, dist = analysis.distortion_percent(tracer)
    ri_coords, ri = analysis.relative_illumination(tracer)
    na = analysis.working_na(tracer)
    kernel_wls = (bench.band_nm[0], wl, bench.band_nm[1])
    kernels = {f"{w:.1f} nm": diffraction.psf_kernel(bench, w, na=na) for w in kernel_wls}
    ghosts = relay_ghosts(tracer)
    wavefront = ({} if tracer.ideal else
                 {n: diffraction.wavefront_psf(tracer, xy, wl, n_pupil=64)
                  for n, xy in fields.items()})
    summary = {
        "config_hash": config_hash(bench),
        "lenses": analysis.lens_table(bench),
        "relay1_magnification": analysis.relay1_magnification(tracer),
        "relay1_magnification_paraxial": lay.relay1_magnification,
        "magnification_paraxial": lay.magnification,
        "galvo_shear_mm_per_rad": analysis.galvo_shear_mm_per_rad(tracer),
        "galvo_shear_2f4_mm_per_rad": 2.0 * lay.f4_mm,
        "rms_spot_um": analysis.rms_spots_um(tracer, n_pupil=n_pupil),
        "rms_spot_band_um": {n: s.rms_radius_um for n, s in spots.items()},
        "ideal_rms_spot_um": analysis.rms_spots_um(RelayTracer(bench, ideal=True),
                                                   n_pupil=n_pupil // 2),
        "field_points_mm": fields,
        "working_na_image": na,
        "working_na_image_sweep": float(tracer.working_na_sweep),
        "working_na_object": na * abs(lay.magnification),
        "airy_zero_um": {f"{w:.1f}": diffraction.airy_zero_um(w, na) for w in kernel_wls},
        # A point centred on a pixel: the fraction of its energy in that pixel, at the
        # design wavelength (ideal: the Airy pattern alone; per field: the traced wavefront).
        "central_pixel_energy": {
            "ideal": float(_centre(kernels[f"{wl:.1f} nm"])),
            **{n: float(_centre(w.kernel)) for n, w in wavefront.items()}},
        "wavefront_rms_waves": {n: w.rms_opd_waves for n, w in wavefront.items()},
        "strehl": {n: w.strehl for n, w in wavefront.items()},
        # Two reflections among the doublets' surfaces, strongest first (optics/ghosts.py).
        "relay_ghosts": ghosts,
        "relay_ghosts_total": float(sum(g["fraction"] for g in ghosts)),
        "distortion_percent_edge": float(dist[-1]),
        "relative_illumination_min": float(ri.min()),
        "focus": {"mode": bench.focus, "defocus_um": bench.defocus_um,
                  "shift_from_paraxial_mm": tracer.s_sensor_mm - lay.s_sensor_paraxial_mm},
        "layout_mm": {
            **{role: next(s.s_mm for s in lay.surfaces if s.element == role) for role in ROLES},
            "intermediate_image": lay.s_image_mm, "galvo": lay.s_galvo_mm,
            "sensor": tracer.s_sensor_mm, "stop": tracer.stop_s_mm},
    }
    data = {"spots": spots, "distortion": (x_mm, dist), "ri": (ri_coords, ri),
            "kernels": kernels,
            "wavefront_kernels": {f"{n} ({wl:.0f} nm)": w.kernel for n, w in wavefront.items()}}
    return summary, data


def _centre(kernel: np.ndarray) -> float:
    return kernel[kernel.shape[0] // 2, kernel.shape[1] // 2]


def write_optics_report(bench: BenchConfig, out_dir) -> dict:
    """Write ``optics.json`` and the figures for ``bench`` into ``out_dir``.

    Figures: ``spots.png`` (spot diagrams over the band at the three field
    points), ``distortion.png``, ``relative_illumination.png``,
    ``psf_kernels.png`` (Airy kernels on the pixel grid) and, for real lenses,
    ``wavefront_psf.png`` (PSFs from the traced wavefront).

    Parameters
    ----------
    bench : BenchConfig
    out_dir : str or Path
        Created if missing.

    Returns
    -------
    dict
        The summary written to ``optics.json``, plus ``"files"``: the names of the files
        written in ``out_dir``.
    """
    out = Path(out_dir)
    summary, data = optics_summary(bench)
    files = [
        plots.save(plots.plot_spots(data["spots"], pixel_um=bench.sensor_pitch_um),
                   out / "spots.png"),
        plots.save(plots.plot_curve(*data["distortion"], xlabel="DMD x (mm)",
                                    ylabel="distortion (%)", title="chief-ray distortion"),
                   out / "distortion.png"),
        plots.save(plots.plot_field_map(*data["ri"], label="relative illumination",
                                        title="relative illumination (sensor)"),
                   out / "relative_illumination.png"),
        plots.save(plots.plot_kernels(data["kernels"]), out / "psf_kernels.png"),
    ]
    if data["wavefront_kernels"]:
        files.append(plots.save(plots.plot_kernels(data["wavefront_kernels"]),
                                out / "wavefront_psf.png"))
    summary["files"] = [f.name for f in files]
    write_json(out / "optics.json", summary)
    return summary
