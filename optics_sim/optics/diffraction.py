"""Incoherent diffraction PSF of the relay: per ray, and sampled on the sensor pixel grid.

The relay's image-side working NA (about 0.115 for the catalogue bench: lens 2's
clear aperture is the stop) makes the first Airy zero ``0.61 lambda / NA`` about
2.8 um at 525 nm, half a 5.5 um pixel. The geometric image the tracer renders
already holds the aberrations; convolving it with the aberration-free Airy
pattern of the same pupil adds the diffraction blur. The renderers do that per ray:
each landing point moves by a sample of the Airy pattern at the ray's own wavelength
(:func:`airy_radius_mm`, the inverse of its encircled energy), before the pixel it
lands in is found, so the blur is integrated over the pixel and none of its tails is
cut. :func:`psf_kernel` is the same pattern integrated over each pixel's area
(``oversample^2`` sub-samples per pixel): the blur a point image suffers *as recorded*
by the pixels. :func:`wavefront_psf` is the whole PSF of a point, aberrations and
diffraction together, from the traced optical path; :func:`wavefront_psf_grid` tabulates it
over the field and the band for the render's ``'wavefront'`` model
(:mod:`optics_sim.render.psf_offsets`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.special import j1

from physics._validate import check_int, check_positive

from .bench import BenchConfig


def airy_intensity(r_mm, wavelength_nm: float, na: float) -> np.ndarray:
    """Normalised Airy intensity ``[2 J1(x) / x]^2``, ``x = 2 pi NA r / lambda`` (peak 1).

    Parameters
    ----------
    r_mm : array_like
        Radial distance in the image plane (mm).
    wavelength_nm : float
        Wavelength (nm).
    na : float
        Image-side numerical aperture.
    """
    x = 2.0 * np.pi * na * np.asarray(r_mm, dtype=float) / (wavelength_nm * 1e-6)
    safe = np.where(x == 0, 1.0, x)
    return np.where(x == 0, 1.0, (2.0 * j1(safe) / safe) ** 2)


AIRY_TABLE_X_MAX = 200.0
"""Reach of the tabulated inverse encircled energy in ``x = 2 pi NA r / lambda`` (99.68 %
of the energy); beyond it the tail's asymptote ``1 - EE(x) = 2 / (pi x)`` is inverted."""


def airy_encircled_energy(x) -> np.ndarray:
    """Fraction of the Airy pattern's energy within ``x = 2 pi NA r / lambda``: ``1 - J0(x)^2 - J1(x)^2``."""
    from scipy.special import j0

    x = np.asarray(x, dtype=float)
    return 1.0 - j0(x) ** 2 - j1(x) ** 2


@functools.lru_cache(maxsize=4)
def airy_radius_table(n: int = 8192) -> tuple[np.ndarray, float]:
    """The inverse encircled energy ``x(u)`` at ``n`` probabilities spread evenly over ``[0, u_max]``.

    Returns the table and ``u_max = EE(AIRY_TABLE_X_MAX)``; see :func:`airy_radius_mm`.
    Computed once per ``n`` (every engine with diffraction asks for it); do not modify it.
    """
    n = check_int("n", n, low=2)
    x = np.linspace(0.0, AIRY_TABLE_X_MAX, 400_001)
    energy = np.maximum.accumulate(airy_encircled_energy(x))  # flat (not decreasing) at the dark rings
    u_max = float(energy[-1])
    return np.interp(np.linspace(0.0, u_max, n), energy, x), u_max


def airy_radius_mm(u, wavelength_nm, na: float, table: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """Radius (mm) at which the Airy pattern's encircled energy is ``u``: a radius sample for uniform ``u``.

    Parameters
    ----------
    u : array_like
        Probabilities in [0, 1).
    wavelength_nm : array_like
        Wavelengths (nm), broadcast against ``u``.
    na : float
        Image-side numerical aperture.
    table : (ndarray, float), optional
        From :func:`airy_radius_table` (built when not given).

    Returns
    -------
    ndarray
        Radii in mm; with a uniform angle, ``(r cos, r sin)`` is a sample of the
        incoherent Airy PSF, tails included.
    """
    values, u_max = airy_radius_table() if table is None else table
    u = np.asarray(u, dtype=float)
    inner = np.interp(u / u_max, np.linspace(0.0, 1.0, len(values)), values)
    x = np.where(u <= u_max, inner, 2.0 / (np.pi * np.maximum(1.0 - u, 1e-300)))
    return x * np.asarray(wavelength_nm, dtype=float) * 1e-6 / (2.0 * np.pi * check_positive("na", na))


def airy_zero_um(wavelength_nm: float, na: float) -> float:
    """Radius of the first dark ring, ``0.61 lambda / NA`` (um)."""
    return 0.6098 * wavelength_nm * 1e-3 / na


def psf_kernel(bench: BenchConfig, wavelength_nm: float, *, oversample: int | None = None,
               size: int | None = None, na: float | None = None) -> np.ndarray:
    """Pixel-integrated Airy PSF at the bench's working NA.

    Parameters
    ----------
    bench : BenchConfig
        Supplies the sensor pitch and (through the tracer) the working NA.
    wavelength_nm : float
        Wavelength (nm).
    oversample : int, optional
        Sub-samples per pixel along each axis for the area integration; default enough
        for four per Airy radius (8 to 64).
    size : int, optional
        Odd kernel size in pixels; default the smallest whose inscribed circle holds
        99.5 % of the energy (about 35 px at NA 0.115, 525 nm and 5.5 um pixels).
    na : float, optional
        Override the image-side NA (default: the traced bench's, see
        :func:`optics_sim.optics.analysis.working_na`).

    Returns
    -------
    (size, size) ndarray
        float64 kernel, centred on the middle pixel, rows running towards -v like the
        sensor's: each entry is the fraction of a point's energy that its pixel
        receives (the pattern's whole energy is 1, so the sum is what the kernel holds,
        at least 99.5 % at the default size; nothing is renormalised).
    """
    check_positive("wavelength_nm", wavelength_nm)
    if oversample is not None:
        check_int("oversample", oversample, low=1, high=64)
    if na is None:
        from .analysis import working_na
        from .tracer import cached_tracer

        na = working_na(cached_tracer(bench))
    na = check_positive("na", na)
    pitch = bench.pitch_mm
    if oversample is None:
        oversample = int(np.clip(np.ceil(4 * pitch / (airy_zero_um(wavelength_nm, na) * 1e-3)), 8, 64))
    if size is None:
        # 1 - EE(x) < 2 / (pi x) bounds the energy beyond x = 2 pi NA r / lambda.
        reach_mm = 2.0 / (np.pi * 0.005) * wavelength_nm * 1e-6 / (2.0 * np.pi * na)
        size = max(3, 2 * int(np.ceil(reach_mm / pitch - 0.5)) + 1)
    size = check_int("size", size, low=1)
    if size % 2 == 0:
        size += 1
    sub = (np.arange(size * oversample) + 0.5) / oversample - size / 2.0
    x = sub * pitch
    r = np.hypot(x[None, :], x[:, None])
    fine = airy_intensity(r, wavelength_nm, na)
    # The peak-1 pattern's integral over the plane is 4 pi / (2 pi NA / lambda)^2.
    total_mm2 = 4.0 * np.pi / (2.0 * np.pi * na / (wavelength_nm * 1e-6)) ** 2
    kernel = fine.reshape(size, oversample, size, oversample).sum(axis=(1, 3)) * (pitch / oversample) ** 2
    return kernel / total_mm2


@dataclass(frozen=True)
class WavefrontPSF:
    """Diffraction PSF of one field point from the traced wavefront.

    Attributes
    ----------
    kernel : (size, size) ndarray
        Pixel-integrated PSF summing to 1, centred on the chief ray's landing
        pixel; rows run towards -v.
    fine : (size * oversample, size * oversample) ndarray
        The same PSF on its sub-pixel grid (cells of ``pitch / oversample``), summing
        to 1: :attr:`kernel` is its sum over each pixel's cells.
    pupil_xy : (2, K) ndarray
        Transverse ray coordinates on the reference sphere (mm, from its centre).
    opd_waves : (K,) ndarray
        Optical path difference against the chief ray on the reference sphere
        (waves), piston and tilt removed.
    rms_opd_waves : float
        RMS of ``opd_waves``.
    strehl : float
        Peak of the aberrated PSF over the peak of the same pupil without
        aberration (on the oversampled grid).
    radius_mm : float
        Radius of the reference sphere (mm).
    """

    kernel: np.ndarray
    fine: np.ndarray
    pupil_xy: np.ndarray
    opd_waves: np.ndarray
    rms_opd_waves: float
    strehl: float
    radius_mm: float


def wavefront_psf(tracer, field_mm, wavelength_nm: float, *, n_pupil: int = 96,
                  oversample: int = 4, size: int | None = None) -> WavefrontPSF:
    """PSF from the optical path differences of rays traced through the real lenses.

    Rays spread uniformly over the real stop (:meth:`RelayTracer.trace_to_lens4_exit`,
    float64) are followed to a reference sphere centred on the chief ray's
    landing point ``P0`` on the sensor plane, passing through the chief ray's
    exit from lens 4. The field near ``P0`` is the Fraunhofer sum
    ``U(r) = sum_i exp(i k (W_i - xi_i . r / R))`` over the rays (equal stop areas,
    uniform amplitude: pupil distortion of the amplitude is neglected), ``W`` the
    OPD, ``xi`` the ray's point on the sphere of radius ``R``. ``|U|^2`` is sampled
    ``oversample`` times per pixel and integrated over each pixel.

    This PSF holds the aberrations: it is the whole blur of a point, to compare
    with the geometric spot, not a kernel to convolve a ray-traced image with
    (that one already holds the aberrations: use :func:`psf_kernel`).

    Parameters
    ----------
    tracer : RelayTracer
        A real-lens tracer (ideal lenses have no optical path to trace: their PSF
        is :func:`psf_kernel`).
    field_mm : (float, float)
        DMD point (mm).
    wavelength_nm : float
        Wavelength (nm).
    n_pupil : int
        Pupil grid per side (phase must change by less than pi between samples
        across the kernel: 96 suffices for kernels up to ~70 um half width).
    oversample : int
        Sub-samples per pixel along each axis.
    size : int, optional
        Odd kernel size in pixels; default :func:`default_psf_size`.

    Returns
    -------
    WavefrontPSF
    """
    from physics._validate import ParameterError

    from .tracer import Array2f64, Float64

    if tracer.ideal:
        raise ParameterError("tracer", "ideal", "a real-lens tracer; an ideal relay's PSF is "
                             "the Airy pattern of psf_kernel")
    check_int("n_pupil", n_pupil, low=8, high=512)
    check_int("oversample", oversample, low=1, high=32)
    for lens in tracer.layout.lenses.values():
        lens.check_wavelength(wavelength_nm)
    bench = tracer.bench
    pitch = bench.pitch_mm
    g = (np.arange(n_pupil) + 0.5) / n_pupil
    px, py = (a.ravel() for a in np.meshgrid(g, g))
    px, py = np.concatenate([[0.5], px]), np.concatenate([[0.5], py])  # ray 0: chief ray
    n = px.size
    xy = Array2f64(np.full(n, float(field_mm[0])), np.full(n, float(field_mm[1])))
    o, d, valid, opl = tracer.trace_to_lens4_exit(xy, Array2f64(px, py), Float64(wavelength_nm),
                                                  Float64(0.0), aim="stop")
    o, d, opl = np.asarray(o), np.asarray(d), np.asarray(opl)
    ok = np.asarray(valid)
    z_sensor = tracer.s_sensor_mm - tracer.layout.s_galvo_mm
    t0 = (z_sensor - o[2, 0]) / d[2, 0]
    p0 = o[:, 0] + t0 * d[:, 0]
    radius = t0
    f = o - p0[:, None]
    fd = np.sum(f * d, axis=0)
    t = -fd - np.sqrt(np.maximum(fd * fd - (np.sum(f * f, axis=0) - radius * radius), 0.0))
    on_sphere = o + t * d
    path = opl + t
    lam = wavelength_nm * 1e-6
    keep = ok.copy()
    keep[0] = False
    xi = (on_sphere - p0[:, None])[:2, keep]
    w = (path[keep] - path[0]) / lam
    # Remove piston and tilt (least squares) so the RMS is the usual wavefront error;
    # the PSF keeps the tilt, which places it relative to the chief ray.
    basis = np.stack([np.ones(w.size), xi[0], xi[1]], axis=1)
    coef, *_ = np.linalg.lstsq(basis, w, rcond=None)
    w_flat = w - basis @ coef
    size = default_psf_size(tracer, field_mm, wavelength_nm) if size is None else check_int("size", size, low=1)
    if size % 2 == 0:
        size += 1
    sub = ((np.arange(size * oversample) + 0.5) / oversample - size / 2.0) * pitch
    k = 2.0 * np.pi / lam
    # exp(-i k xi.r / R) factorises into an x and a y part, so U is a matrix product.
    ex = np.exp(-1j * (k / radius) * np.outer(sub, xi[0]))
    ey = np.exp(-1j * (k / radius) * np.outer(sub[::-1], xi[1]))  # rows from +v to -v
    intensity = np.abs((ey * np.exp(2j * np.pi * w)) @ ex.T) ** 2
    peak0 = float(np.max(np.abs(ey @ ex.T) ** 2))
    fine = intensity / intensity.sum()
    kernel = fine.reshape(size, oversample, size, oversample).sum(axis=(1, 3))
    return WavefrontPSF(kernel=kernel, fine=fine, pupil_xy=xi, opd_waves=w_flat,
                        rms_opd_waves=float(np.sqrt(np.mean(w_flat ** 2))),
                        strehl=float(intensity.max() / peak0), radius_mm=float(radius))


def default_psf_size(tracer, field_mm, wavelength_nm: float) -> int:
    """Odd size in pixels of a kernel that holds a field point's PSF: three times its
    geometric RMS spot radius plus four Airy rings, on each side."""
    from .analysis import spot, working_na

    geo = spot(tracer, field_mm, wavelengths_nm=[wavelength_nm], n_pupil=24).rms_radius_um
    reach = 3.0 * geo * 1e-3 + 4 * 1.1 * airy_zero_um(wavelength_nm, working_na(tracer)) * 1e-3
    return max(3, 2 * int(np.ceil(reach / tracer.bench.pitch_mm)) + 1)


@dataclass(frozen=True)
class WavefrontPSFGrid:
    """Wavefront PSFs (:func:`wavefront_psf`) at field heights along +x and at wavelengths, on one sub-pixel grid.

    The relay is coaxial, so the PSF of a DMD point at height ``h`` and azimuth ``phi``
    is that of ``(h, 0)`` turned by ``phi`` about its chief ray's landing point.

    Attributes
    ----------
    psf : (L, H, n, n) ndarray
        ``fine`` of the PSF of the DMD point ``(heights_mm[k], 0)`` at wavelength ``l``
        as ``psf[l, k]``, each summing to 1; rows run towards -v, and the grid's centre
        is the chief ray's landing point (its cells are ``cell_mm`` wide).
    heights_mm : (H,) ndarray
        Field heights on the DMD (mm), evenly spaced from 0 to the pattern region's
        half diagonal.
    wavelengths_nm : (L,) ndarray
        Wavelengths (nm), evenly spaced.
    cell_mm : float
        Side of a cell of the sub-pixel grid (sensor pitch / oversample).
    """

    psf: np.ndarray
    heights_mm: np.ndarray
    wavelengths_nm: np.ndarray
    cell_mm: float


@functools.lru_cache(maxsize=8)
def wavefront_psf_grid(tracer, *, heights: int = 9, wavelengths: int = 3, oversample: int = 4) -> WavefrontPSFGrid:
    """The wavefront PSF at ``heights`` field heights and ``wavelengths`` wavelengths, for the render.

    The heights run from the axis to the corner of the DMD pattern region
    (``bench.dmd.half_extent_mm``); the wavelengths span ``bench.band_nm``. Every PSF is
    sampled on one grid, as large as the largest :func:`default_psf_size` among them,
    with enough pupil rays that the phase changes by under a third of a wave between
    neighbours at its edge. Cached per tracer (the render's tracers are cached per bench).

    Parameters
    ----------
    tracer : RelayTracer
        A real-lens tracer of a coaxial relay (no sensor tilt).
    heights : int
        Field heights (>= 2).
    wavelengths : int
        Wavelengths (>= 1; one: the middle of the band).
    oversample : int
        Cells per sensor pixel along each axis.

    Returns
    -------
    WavefrontPSFGrid
    """
    from physics._validate import ParameterError

    from .analysis import working_na

    check_int("heights", heights, low=2, high=64)
    check_int("wavelengths", wavelengths, low=1, high=16)
    bench = tracer.bench
    if any(bench.sensor_tilt_deg):
        raise ParameterError("bench.sensor_tilt_deg", bench.sensor_tilt_deg,
                             "(0, 0) for wavefront PSFs (they assume a coaxial relay)")
    hs = np.linspace(0.0, float(np.hypot(*bench.dmd.half_extent_mm)), heights)
    lo, hi = bench.band_nm
    wls = np.linspace(lo, hi, wavelengths) if wavelengths > 1 else np.array([0.5 * (lo + hi)])
    size = max(default_psf_size(tracer, (h, 0.0), wl) for wl in wls for h in hs)
    # n pupil rays across a diameter of 2 NA: neighbours differ in phase by 2 NA r / (n lambda)
    # waves at a distance r from the centre (and the sum repeats every n lambda / (2 NA)).
    reach_mm = 0.5 * size * bench.pitch_mm
    n_pupil = int(min(512, max(64, np.ceil(3 * 2 * working_na(tracer) * reach_mm / (wls.min() * 1e-6)))))
    psf = np.stack([np.stack([wavefront_psf(tracer, (h, 0.0), wl, n_pupil=n_pupil, oversample=oversample,
                                            size=size).fine for h in hs]) for wl in wls])
    return WavefrontPSFGrid(psf=psf, heights_mm=hs, wavelengths_nm=wls, cell_mm=bench.pitch_mm / oversample)
