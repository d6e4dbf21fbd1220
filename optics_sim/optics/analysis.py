"""Lens-designer analyses of the relay: paraxial data, magnification, spots, distortion,
relative illumination, galvo shear. Each function returns data; ``plots.py`` draws it.

Unless stated otherwise the analyses trace in float64 (``trace_from_dmd`` follows the
precision of its inputs) so that they measure the optics, not the arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from physics._validate import check_int, check_positive

from .bench import ROLES, BenchConfig
from .lenses import get_lens
from .tracer import Array2f, Array2f64, Float, Float64, RelayTracer

REPORT_WAVELENGTHS_NM = (486.1, 525.0, 656.3)
"""Wavelengths (nm) of the paraxial lens table (F line, the LED peak, C line)."""


def lens_table(bench: BenchConfig, wavelengths_nm=REPORT_WAVELENGTHS_NM) -> dict:
    """EFL and BFL of each distinct catalogue lens of the bench (forward orientation).

    Returns
    -------
    dict
        ``{name: {"efl_mm": {"486.1": ..., ...}, "bfl_mm": {...}}}``, keys of the inner
        dicts are the wavelengths formatted with one decimal.
    """
    out = {}
    for name in dict.fromkeys(getattr(bench, role) for role in ROLES):
        lens = get_lens(name)
        par = {f"{w:.1f}": lens.paraxial(w) for w in wavelengths_nm}
        out[name] = {"efl_mm": {k: p.efl_mm for k, p in par.items()},
                     "bfl_mm": {k: p.bfl_mm for k, p in par.items()}}
    return out


def field_points_mm(bench: BenchConfig) -> dict[str, tuple[float, float]]:
    """The report's field points on the DMD: centre, half and edge of the pattern width (mm)."""
    hx, _ = bench.dmd.half_extent_mm
    return {"centre": (0.0, 0.0), "half": (0.5 * hx, 0.0), "edge": (hx, 0.0)}


def _pupil_grid(n_pupil: int):
    g = (np.arange(n_pupil) + 0.5) / n_pupil
    px, py = np.meshgrid(g, g)
    return px.ravel(), py.ravel()


def pupil_lattice(n: int):
    """The first ``n`` points of the R2 sequence (Roberts 2018), centred: low discrepancy, no grid lines."""
    plastic = 1.32471795724474602596  # the root of x^3 = x + 1
    k = np.arange(n)
    return (0.5 + k / plastic) % 1.0, (0.5 + k / plastic**2) % 1.0


@dataclass(frozen=True)
class Spot:
    """Landing points of the rays from one DMD point.

    Attributes
    ----------
    u_mm, v_mm : (K,) ndarray
        Sensor coordinates of the rays that got through (mm).
    wavelength_nm : (K,) ndarray
        Their wavelengths.
    field_mm : (float, float)
        The DMD point.
    """

    u_mm: np.ndarray
    v_mm: np.ndarray
    wavelength_nm: np.ndarray
    field_mm: tuple[float, float]

    @property
    def centroid_mm(self) -> tuple[float, float]:
        """Mean landing point (mm)."""
        return float(self.u_mm.mean()), float(self.v_mm.mean())

    @property
    def rms_radius_um(self) -> float:
        """RMS distance of the rays from their centroid (um)."""
        du, dv = self.u_mm - self.u_mm.mean(), self.v_mm - self.v_mm.mean()
        return float(np.sqrt(np.mean(du * du + dv * dv)) * 1e3)


def spot(tracer: RelayTracer, field_mm, *, wavelengths_nm=None, n_pupil: int = 32,
         galvo_angle_rad: float = 0.0, aim: str = "stop") -> Spot:
    """Trace a uniform pupil grid from one DMD point to the sensor.

    Parameters
    ----------
    tracer : RelayTracer
    field_mm : (float, float)
        DMD point ``(x, y)`` in mm.
    wavelengths_nm : sequence of float, optional
        Default: the design wavelength only.
    n_pupil : int
        ``n_pupil^2`` pupil samples per wavelength.
    galvo_angle_rad : float
        Galvo drive angle (rad).
    aim : {'stop', 'paraxial'}
        Pupil grid uniform over the real stop (lens-design convention, default) or
        over the paraxial slope disc (uniform in projected solid angle).
    """
    check_int("n_pupil", n_pupil, low=2)
    wls = np.atleast_1d(wavelengths_nm if wavelengths_nm is not None
                        else tracer.bench.design_wavelength_nm).astype(float)
    for role in ROLES:
        tracer.layout.lenses[role].check_wavelength(wls)
    px, py = _pupil_grid(n_pupil)
    w = np.repeat(wls, px.size)
    n = w.size
    xy = Array2f64(np.full(n, float(field_mm[0])), np.full(n, float(field_mm[1])))
    uv, _, valid = tracer.trace_from_dmd(xy, Array2f64(np.tile(px, wls.size),
                                                       np.tile(py, wls.size)),
                                         Float64(w), Float64(galvo_angle_rad), aim=aim)
    ok = np.asarray(valid)
    return Spot(np.asarray(uv.x)[ok], np.asarray(uv.y)[ok], w[ok],
                (float(field_mm[0]), float(field_mm[1])))


def rms_spots_um(tracer: RelayTracer, *, wavelengths_nm=None, n_pupil: int = 32,
                 aim: str = "stop") -> dict:
    """RMS spot radius (um) at the report's field points (see :func:`field_points_mm`)."""
    return {name: spot(tracer, xy, wavelengths_nm=wavelengths_nm, n_pupil=n_pupil,
                       aim=aim).rms_radius_um
            for name, xy in field_points_mm(tracer.bench).items()}


def _chief(tracer: RelayTracer, x_mm: np.ndarray, wavelength_nm: float, angle: float,
           to_intermediate: bool) -> np.ndarray:
    n = x_mm.size
    xy, _, _ = tracer.trace_from_dmd(Array2f64(x_mm, np.zeros(n)),
                                     Array2f64(np.full(n, 0.5), np.full(n, 0.5)),
                                     Float64(wavelength_nm), Float64(angle),
                                     to_intermediate=to_intermediate)
    return np.asarray(xy.x)


def relay1_magnification(tracer: RelayTracer, *, wavelength_nm: float | None = None) -> float:
    """DMD -> intermediate-image magnification from traced chief rays (0.1 to 1 x field edge)."""
    wl = tracer.bench.design_wavelength_nm if wavelength_nm is None else wavelength_nm
    hx = tracer.bench.dmd.half_extent_mm[0]
    x = np.linspace(0.1, 1.0, 10) * hx
    return float(np.mean(_chief(tracer, x, wl, 0.0, True) / x))


def distortion_percent(tracer: RelayTracer, *, n: int = 11,
                       wavelength_nm: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Chief-ray distortion on the sensor.

    The reference is the chief-ray magnification near the axis *in the actual
    sensor plane* (best focus is not the paraxial plane, and the image side is
    not telecentric, so the paraxial magnification would add a constant offset).

    Returns
    -------
    x_mm : (n,) ndarray
        DMD field positions (mm), 0 excluded.
    distortion : (n,) ndarray
        ``100 * (u_real / (M_0 x) - 1)`` in percent.
    """
    wl = tracer.bench.design_wavelength_nm if wavelength_nm is None else wavelength_nm
    hx = tracer.bench.dmd.half_extent_mm[0]
    x = np.linspace(1.0 / n, 1.0, n) * hx
    u = _chief(tracer, x, wl, 0.0, False)
    return x, 100.0 * (u / (magnification(tracer, wavelength_nm=wl) * x) - 1.0)


def magnification(tracer: RelayTracer, *, wavelength_nm: float | None = None) -> float:
    """DMD -> sensor magnification from a traced chief ray near the axis, in the actual sensor plane.

    Signed (the relay images with +0.668, see docs/optics.md); in sensor pixels per DMD
    pixel it is ``magnification * dmd.pitch_mm / pitch_mm``.
    """
    wl = tracer.bench.design_wavelength_nm if wavelength_nm is None else wavelength_nm
    x = 1e-3 * tracer.bench.dmd.half_extent_mm[0]
    return float(_chief(tracer, np.array([x]), wl, 0.0, False)[0] / x)


def galvo_shear_mm_per_rad(tracer: RelayTracer, *, angle_rad: float = 1e-3,
                           wavelength_nm: float | None = None) -> float:
    """Image motion on the sensor per radian of galvo drive, from spot centroids at +-angle."""
    check_positive("angle_rad", angle_rad)
    c = [spot(tracer, (0.0, 0.0), wavelengths_nm=wavelength_nm, n_pupil=16,
              galvo_angle_rad=s * angle_rad).centroid_mm[0] for s in (-1.0, 1.0)]
    return (c[1] - c[0]) / (2.0 * angle_rad)


def relative_illumination(tracer: RelayTracer, *, n_field: int = 9, pupil_samples: int = 65536,
                          extent_mm: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Sensor irradiance for uniform unit radiance on a square grid, relative to the centre.

    Parameters
    ----------
    n_field : int
        Grid points per side (odd, so that the centre is on the grid).
    pupil_samples : int
        Pupil samples per field point, on a 2-D Kronecker (R2) lattice. A square grid
        aliases with the round, vignetted stop: its corner value swings between 0.965
        (64 x 64) and 0.9999 (96 x 96) and is still 0.2 % high at 512 x 512, where the
        lattice is within 1e-4 of its converged 0.9890 from 16 384 samples on.
    extent_mm : float, optional
        Half size of the grid on the sensor (mm); default the image of the DMD pattern.

    Returns
    -------
    u_mm : (n_field,) ndarray
        Grid coordinates (same along u and v).
    ri : (n_field, n_field) ndarray
        Irradiance relative to the axis, rows from +v (top) to -v.
    """
    check_int("n_field", n_field, low=3)
    if extent_mm is None:
        extent_mm = abs(tracer.layout.magnification) * max(tracer.bench.dmd.half_extent_mm)
    g = np.linspace(-extent_mm, extent_mm, n_field)
    uu, vv = np.meshgrid(g, g[::-1])
    px, py = pupil_lattice(check_int("pupil_samples", pupil_samples, low=1))
    k = px.size
    uv = Array2f(np.repeat(uu.ravel(), k), np.repeat(vv.ravel(), k))
    _, _, w = tracer.trace_from_sensor(uv, Array2f(np.tile(px, uu.size), np.tile(py, uu.size)),
                                       Float(tracer.bench.design_wavelength_nm), Float(0.0))
    e = np.asarray(w, dtype=float).reshape(uu.shape + (k,)).mean(axis=-1)
    return g, e / e[n_field // 2, n_field // 2]


def working_na(tracer: RelayTracer) -> float:
    """Image-side numerical aperture on axis (sine of the paraxial marginal-ray angle)."""
    return float(tracer.working_na)
