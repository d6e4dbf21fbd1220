"""The optics' point spread across the field, measured from the calibration's dot captures.

A Gaussian of the dots' second moments describes the relay's spots near the axis; at the
paper's 714 x 574 field the spots of the defocused centre are flat discs and those of the
edge carry coma, and a Gaussian per region of the field describes them no better than
one Gaussian (docs/benchmarks.md). Here the kernel itself is measured: with the geometry
fitted, the sensor-grid operator predicts each dot capture without a blur (the mirrors'
footprints, their sweep, the pixels' area), and a kernel per region of the field is the
least-squares fit of the capture to that prediction convolved by it. The captures of the
first and the last frame window hold each other out: the simplest model within 2 % of the
smallest error on the capture it was not fitted to is the one kept (:func:`choose_psf`), a
Gaussian where no kernel predicts better.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from scipy import fft
from scipy.ndimage import minimum_filter

from physics.sensor_grid import Geometry, SensorGridOperator, blur

#: Regions per side of the sensor whose kernels :func:`choose_psf` compares.
KERNEL_GRIDS = (1, 3, 5)

#: A kernel's half-width in the dots' median Gaussian sigma (at least :data:`MIN_KERNEL_RADIUS_PX`):
#: at 714 x 574 (median 4.6 px) 12 px, the radius of the defocused centre's flat discs.
KERNEL_RADIUS_SIGMAS = 2.5
MIN_KERNEL_RADIUS_PX = 3

#: The simplest blur model (Gaussian, then kernels on coarser grids) is kept whose held-out
#: error is within this fraction of the best one's, as the distortion model is chosen.
SIMPLER_WITHIN = 0.02

#: Ridge of the kernels' normal equations, relative to their mean diagonal: keeps the kernel
#: determined where the dots' light leaves a direction unconstrained.
RIDGE = 1e-4

#: A region whose dots carry less than this fraction of the median region's light takes
#: the whole field's kernel (:func:`fit_kernels`).
MIN_REGION_SOURCE = 0.25

#: Kernel values below this fraction of the kernel's peak are set to 0 (the fit's noise).
KERNEL_FLOOR = 1e-6


def sharp_image(pattern: np.ndarray, frame: int, geometry: Geometry, sensor_shape, footprint_samples=None
                ) -> np.ndarray:
    """What the operator shows of ``pattern`` lit during ``frame`` without the optics' blur or gain.

    Parameters
    ----------
    pattern : (H, W) ndarray
        The DMD pattern, in [0, 1].
    frame : int
        The frame window it is shown in (its sweep).
    geometry : Geometry
        The fitted geometry; its blur is left out.
    sensor_shape : (int, int)
    footprint_samples : (K, 2) ndarray, optional
        One mirror's reflecting area (:class:`~physics.SensorGridOperator`).

    Returns
    -------
    (rows, cols) ndarray
    """
    sharp = dataclasses.replace(geometry.translated(frame * np.asarray(geometry.shear_per_frame)), psf_sigma_px=0.0,
                                psf_sigma_field_px=(), psf_kernels=())
    operator = SensorGridOperator(pattern, 1, sharp, sensor_shape, footprint_samples=footprint_samples)
    return operator.forward(np.ones((1, *pattern.shape), np.float32)).astype(np.float64)


def kernel_radius(sigma_px: float) -> int:
    """The half-width (sensor px) of a kernel for a blur of Gaussian sigma ``sigma_px``."""
    return max(MIN_KERNEL_RADIUS_PX, int(np.ceil(KERNEL_RADIUS_SIGMAS * sigma_px)))


def fit_kernels(sharp: list[np.ndarray], captures: list[np.ndarray], where: np.ndarray, grid: int,
                radius: int) -> np.ndarray:
    """Least-squares kernels, one per region of a ``grid`` x ``grid`` tiling of the sensor.

    Region r's kernel ``K`` minimises ``sum |K * sharp_r - capture|^2``, summed over the
    pairs, with ``sharp_r`` the sharp image within the region and at least ``radius`` inside
    ``where`` and the sensor: the dots whose images lie in it, compared with the light they
    spread (the capture where ``where`` holds; a neighbouring region's light within
    ``radius`` of the edge is the fit's only bias). Its normal equations are correlations,
    by FFT; a small ridge (:data:`RIDGE`) keeps them determined, and each kernel is cut at
    :data:`KERNEL_FLOOR` of its peak and scaled to sum to 1. A region whose dots carry less
    than :data:`MIN_REGION_SOURCE` of the median region's light takes the kernel fitted to
    the whole field.

    Parameters
    ----------
    sharp, captures : lists of (rows, cols) ndarray
        Pairs of a dot capture (divided by the flat field and the throughput) and its
        :func:`sharp_image`.
    where : (rows, cols) bool ndarray
        The pixels that count (the lit area).
    grid, radius : int
        Regions per side; the kernels' half-width (sensor px).

    Returns
    -------
    (grid, grid, 2 radius + 1, 2 radius + 1) ndarray
    """
    shape = where.shape
    side = 2 * radius + 1
    # Only dots whose whole spread lies on the sensor and where the captures count are
    # sources: light cut off by an edge would read as light the kernel does not spread.
    # (a square erosion, as a separable minimum: scipy's binary_erosion took 0.5 s per call at 714 x 574)
    inner = minimum_filter(where, size=side, mode="constant", cval=False)
    sources = [np.where(inner, u, 0.0) for u in sharp]
    light = [np.where(where, z, 0.0) for z in captures]
    bounds = [np.linspace(0, n, grid + 1).round().astype(int) for n in shape]
    fits = [[_region_kernel(sources, light, [(int(b[k]), int(b[k + 1])) for b, k in zip(bounds, (i, j), strict=True)],
                            radius) for j in range(grid)] for i in range(grid)]
    kernels = np.array([[kernel for kernel, _ in row] for row in fits])
    light_of = np.array([[source for _, source in row] for row in fits])
    # A region with few dots (or none: its kernel would be a guess, or a delta) takes the
    # whole field's kernel.
    weak = light_of < MIN_REGION_SOURCE * np.median(light_of)
    if weak.any():
        kernels[weak] = _region_kernel(sources, light, ((0, shape[0]), (0, shape[1])), radius)[0]
    return kernels


def _region_kernel(sources: list[np.ndarray], light: list[np.ndarray], span, radius: int) -> tuple[np.ndarray, float]:
    """The kernel fitted to the sources within ``span`` ((r0, r1), (c0, c1)) and the light around
    them, and the sources' total light."""
    shape = sources[0].shape
    side = 2 * radius + 1
    offsets, lags, (d_i, d_j) = _lag_indices(radius)
    # The region and the light its dots spread, in a window of its own: rows r0 - radius ..
    # r1 + radius of the sensor are the window's 0 .. h + 2 radius.
    size = tuple(fft.next_fast_len(b - a + 4 * radius, real=True) for a, b in span)
    reach = [(max(a - radius, 0), min(b + radius, n)) for (a, b), n in zip(span, shape, strict=True)]
    in_window = tuple(slice(lo - a + radius, hi - a + radius) for (lo, hi), (a, _) in zip(reach, span, strict=True))
    region = tuple(slice(radius, radius + b - a) for a, b in span)
    gram, rhs, total_source = np.zeros((side * side, side * side)), np.zeros(side * side), 0.0
    for u, z in zip(sources, light, strict=True):
        source, spread = np.zeros(size), np.zeros(size)
        source[region] = u[span[0][0]:span[0][1], span[1][0]:span[1][1]]
        spread[in_window] = z[reach[0][0]:reach[0][1], reach[1][0]:reach[1][1]]
        total_source += float(source.sum())
        source_spectrum = fft.rfft2(source, workers=-1)
        gram += _at(source_spectrum.conj() * source_spectrum, size, lags)[d_i, d_j]
        rhs += _at(source_spectrum.conj() * fft.rfft2(spread, workers=-1), size, offsets).ravel()
    ridge = RIDGE * max(float(np.trace(gram)) / len(gram), 1e-30)
    kernel = np.linalg.solve(gram + ridge * np.eye(len(gram)), rhs).reshape(side, side)
    # A point spread is light: its negative lobes are the fit's noise (at most 0.4 % of a
    # kernel's light on the bench), and an operator of non-negative entries keeps GAP's step
    # majorised (physics.ForwardOperator.row_sums_AAt).
    kernel = np.where(kernel > KERNEL_FLOOR * max(kernel.max(), 0.0), kernel, 0.0)
    total = kernel.sum()
    if total <= 0:
        return np.pad(np.ones((1, 1)), radius), total_source
    return kernel / total, total_source


@functools.cache
def _lag_indices(radius: int) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """A kernel's offsets, its Gram matrix's lags, and where ``G[s, t] = C(s - t)`` reads the
    autocorrelation ``C`` of a region's sharp image (its indices into the lags, both axes)."""
    offsets = np.arange(-radius, radius + 1)
    lags = np.arange(-2 * radius, 2 * radius + 1)
    s_i, s_j = (a.ravel() for a in np.meshgrid(offsets, offsets, indexing="ij"))
    return offsets, lags, (s_i[:, None] - s_i[None, :] + 2 * radius, s_j[:, None] - s_j[None, :] + 2 * radius)


def _at(spectrum: np.ndarray, size, wanted: np.ndarray) -> np.ndarray:
    """The circular correlation whose spectrum is ``spectrum`` at the lags ``wanted`` (both axes)."""
    full = fft.irfft2(spectrum, s=size, workers=-1)
    return full[np.ix_(wanted % size[0], wanted % size[1])]


def prediction_error(blurred: np.ndarray, capture: np.ndarray, where: np.ndarray) -> float:
    """Relative rms error of a predicted capture over ``where``: ``|pred - capture| / |capture|``."""
    return float(np.linalg.norm((blurred - capture)[where]) / max(np.linalg.norm(capture[where]), 1e-30))


def choose_psf(sharp: list[np.ndarray], captures: list[np.ndarray], where: np.ndarray, geometry: Geometry,
               *, grids=KERNEL_GRIDS) -> tuple[tuple, dict]:
    """The measured kernels that predict a held-out dot capture best, or none where the Gaussian does.

    Each of the two captures (frame 0 and frame T - 1) is predicted by kernels fitted to
    the other; a grid's score is the larger of its two errors (:func:`prediction_error`).
    The Gaussians of ``geometry`` (its median sigma and its sigma across the field) are
    scored on the same captures. The simplest model within :data:`SIMPLER_WITHIN` of the
    best score is kept: a Gaussian, or the kernels of its grid fitted to both captures.

    Parameters
    ----------
    sharp, captures : two (rows, cols) ndarrays each
        As for :func:`fit_kernels`.
    where : (rows, cols) bool ndarray
    geometry : Geometry
        The fitted geometry with its Gaussian blur.
    grids : tuple of int
        Regions per side to compare.

    Returns
    -------
    kernels : tuple
        ``Geometry.psf_kernels`` (nested tuples), or ``()`` for the Gaussian.
    scores : dict
        The held-out error of each candidate: ``"gaussian"``, ``"gaussian_field"``, ``"kernels_GxG"``.
    """
    scores = {}
    gaussian = dataclasses.replace(geometry, psf_kernels=())
    for name, model in (("gaussian", dataclasses.replace(gaussian, psf_sigma_field_px=())),
                        ("gaussian_field", gaussian)):
        scores[name] = max(prediction_error(blur(model, u), z, where) for u, z in zip(sharp, captures, strict=True))
    radius = kernel_radius(geometry.psf_sigma_px)
    for grid in grids:
        errors = []
        for held in range(len(captures)):
            fitted = [k for k in range(len(captures)) if k != held]
            kernels = fit_kernels([sharp[k] for k in fitted], [captures[k] for k in fitted], where, grid, radius)
            model = dataclasses.replace(geometry, psf_kernels=_nested(kernels))
            errors.append(prediction_error(blur(model, sharp[held]), captures[held], where))
        scores[f"kernels_{grid}x{grid}"] = max(errors)
    best = min(scores.values())
    chosen = next(name for name, score in scores.items() if score <= (1 + SIMPLER_WITHIN) * best)
    if not chosen.startswith("kernels"):
        return (), scores
    grid = int(chosen.split("_")[1].split("x")[0])
    return _nested(fit_kernels(sharp, captures, where, grid, radius)), scores


def _nested(kernels: np.ndarray) -> tuple:
    """An array as the nested tuples of a :class:`~physics.Geometry` field."""
    return tuple(tuple(tuple(tuple(float(v) for v in line) for line in kernel) for kernel in row)
                 for row in kernels)

