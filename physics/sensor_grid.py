"""The calibrated sensor-grid forward model: DMD grid video -> sensor-grid measurement.

A real COSUP frame lives on the 5.5 um sensor grid: one DMD pixel images to about
1.31 sensor pixels, the galvo moves the image by a non-integer number of pixels per
frame (continuously, so each frame is smeared along the sweep), and the optics blur.
:class:`SensorGridOperator` builds that map from a calibrated :class:`Geometry` (see
``optics_sim.bench.calibration``) as a sparse sampling matrix ``P`` (sensor pixels x
voxels ``(T, H, W)``) with the mask folded in, followed by the optics' blur (a Gaussian of
one sigma or of a sigma that varies across the field, or measured kernels blended across
the field) and a per-pixel gain, so that
forward and adjoint are exact and the same operator serves numpy and (differentiable)
torch.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ._validate import ParameterError, check_array, check_int, check_mask, check_range
from .operator import ForwardOperator, check_keep, is_numpy, like, through_numpy


def _as_torch_csr(matrix: sp.csr_matrix):
    import warnings

    import torch

    with warnings.catch_warnings():
        # torch flags sparse CSR as beta; matmul and its backward are what is used here.
        warnings.simplefilter("ignore", UserWarning)
        return torch.sparse_csr_tensor(
            torch.from_numpy(matrix.indptr.astype(np.int64)),
            torch.from_numpy(matrix.indices.astype(np.int64)),
            torch.from_numpy(matrix.data.astype(np.float32)),
            size=matrix.shape,
            check_invariants=False,
        )



def _gaussian_taps(sigma_px: float) -> np.ndarray:
    """Normalised 1-D Gaussian taps out to 3 sigma (a single tap of 1 for sigma 0)."""
    if sigma_px <= 0:
        return np.ones(1, np.float32)
    radius = max(1, int(np.ceil(3 * sigma_px)))
    g = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma_px) ** 2)
    return (g / g.sum()).astype(np.float32)


#: Largest step (sensor px) between the blur levels a field-dependent PSF is blended from.
BLUR_LEVEL_STEP_PX = 1.0

#: Taps times pixels from which one Gaussian blurs the sensor by FFT rather than by two 1-D
#: filters (2 cores, the operator's blur in one run: 29 taps on 766 x 991 pixels 8.3 against
#: 29.5 ms; a bare FFT against the filters: 13 taps on 340 x 420 pixels 1.8 against 1.3 ms).
FFT_BLUR_WORK = 4_000_000


def field_weights(grid, shape) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear weights of a (G_rows, G_cols) grid of regions' values at every sensor pixel.

    The values belong to the centres of equal regions tiling the sensor and are
    interpolated between them, constant beyond the outer centres.

    Returns
    -------
    (G_rows, rows) and (G_cols, cols) ndarrays
        The weight of each region's row (column) at each pixel's row (column); a pixel's
        weight for region (i, j) is their product, and a pixel's weights sum to 1.
    """
    def along(count: int, length: int) -> np.ndarray:
        centres = (np.arange(count) + 0.5) * length / count - 0.5
        return np.stack([np.interp(np.arange(length), centres, np.eye(count)[k]) for k in range(count)])

    return along(grid[0], shape[0]), along(grid[1], shape[1])


def sigma_map(geometry: Geometry, shape) -> np.ndarray:
    """The PSF's Gaussian sigma (sensor px) at every sensor pixel, (rows, cols).

    ``geometry.psf_sigma_field_px`` interpolated between the centres of its regions
    (:func:`field_weights`); ``geometry.psf_sigma_px`` everywhere when the field is empty.
    """
    field = np.asarray(geometry.psf_sigma_field_px, np.float64)
    if field.size == 0:
        return np.full(tuple(shape), max(geometry.psf_sigma_px, 0.0))
    w_rows, w_cols = field_weights(field.shape, shape)
    return w_rows.T @ field @ w_cols


class _Blur:
    """The optics' blur on the sensor: the measured kernels (:class:`_KernelBlur`), or a
    Gaussian whose sigma may vary across the field; one Gaussian of many taps on a large
    sensor (:data:`FFT_BLUR_WORK`) by FFT (:class:`_GaussianFFT`), otherwise by two 1-D filters.

    A field-dependent blur is a per-pixel blend of Gaussian blurs at a few levels of sigma
    (at most :data:`BLUR_LEVEL_STEP_PX` apart): the two levels around a pixel's sigma,
    weighted so that the blend's variance is the pixel's ``sigma^2``. Each level is the one
    below it blurred again by the Gaussian of the difference of their variances, so the
    levels cost short kernels: ``B = sum_k W_k C_k ... C_1 C_0`` with each ``C`` separable,
    zero-padded (light beyond the sensor is lost) and so its own adjoint, which makes the
    adjoint ``C_0 (W_0 + C_1 (W_1 + ...))`` exact.
    """

    def __init__(self, geometry: Geometry, shape):
        self.kernels, self.gaussian, self.weights = None, None, None
        self.support = None
        """Where the kernel is not zero (odd sides, centred) when the blur is computed by FFT,
        whose rounding (1e-7 of the peak) lands everywhere; None: exactly zero beyond the kernel."""
        if np.size(geometry.psf_kernels):
            kernels = np.asarray(geometry.psf_kernels, np.float32)
            self.kernels = _KernelBlur(kernels, shape)
            support = kernels.reshape(-1, *kernels.shape[2:]).max(0) > 0
            self.support = support | support[::-1, ::-1]
            return
        sigma = sigma_map(geometry, shape)
        low, high = float(sigma.min()), float(sigma.max())
        count = 1 if high - low < 1e-3 else int(np.ceil((high - low) / BLUR_LEVEL_STEP_PX)) + 1
        levels = np.linspace(low, high, count)
        self.taps = [_gaussian_taps(levels[0])] + [_gaussian_taps(float(np.sqrt(b * b - a * a)))
                                                   for a, b in zip(levels[:-1], levels[1:], strict=True)]
        if 1 < len(self.taps[0]) and count == 1 and len(self.taps[0]) * shape[0] * shape[1] >= FFT_BLUR_WORK:
            self.gaussian = _GaussianFFT(self.taps[0], shape)
            self.support = np.ones((len(self.taps[0]),) * 2, bool)
        if count > 1:
            upper = np.clip(np.searchsorted(levels, sigma, side="right"), 1, count - 1)
            v_low, v_high = levels[upper - 1] ** 2, levels[upper] ** 2
            w_high = np.clip((sigma**2 - v_low) / (v_high - v_low), 0.0, 1.0)
            weights = np.zeros((count, *sigma.shape), np.float32)
            i, j = np.indices(sigma.shape)
            weights[upper - 1, i, j] = 1.0 - w_high
            weights[upper, i, j] = w_high
            self.weights = weights

    def __call__(self, image, transpose: bool = False):
        """The blur of a (rows, cols) image (numpy or torch), or its adjoint."""
        if not is_numpy(image) and image.device.type == "cpu":
            # scipy's 1-D filters are 2-3 times faster than torch's convolutions on the CPU.
            return through_numpy(image, lambda a: self._apply(a, transpose), lambda g: self._apply(g, not transpose))
        return self._apply(image, transpose)

    def _apply(self, image, transpose: bool):
        if self.kernels is not None:
            return self.kernels(image, transpose)
        if self.gaussian is not None:
            return self.gaussian(image)
        if self.weights is None:
            return _separable(image, self.taps[0])
        weights = like(self.weights, image)
        if transpose:
            z = weights[-1] * image
            for k in range(len(self.taps) - 1, 0, -1):
                z = _separable(z, self.taps[k]) + weights[k - 1] * image
            return _separable(z, self.taps[0])
        level = _separable(image, self.taps[0])
        out = weights[0] * level
        for k in range(1, len(self.taps)):
            level = _separable(level, self.taps[k])
            out = out + weights[k] * level
        return out


class _KernelBlur:
    """The blur of measured kernels across the field: ``B u = sum_r W_r (K_r * u)``.

    ``K_r`` is region r's kernel (centred, odd sides), ``W_r`` the diagonal of its
    bilinear weights (:func:`field_weights`), and ``*`` a convolution, zero beyond the
    sensor's edges (light beyond it is lost). Each region's convolution is computed by FFT
    only where its weight is not zero (between its neighbours' centres), from the image
    within the kernel's reach of there, which keeps the cost near that of one convolution
    of the whole sensor for any grid; its adjoint ``sum_r K_r^T * (W_r y)`` is computed the
    same way and is exact.
    """

    def __init__(self, kernels: np.ndarray, shape):
        from scipy import fft

        grid, side = kernels.shape[:2], kernels.shape[-1]
        self.radius = side // 2
        self.shape = tuple(shape)
        w_rows, w_cols = field_weights(grid, shape)
        self.regions = []
        for i in range(grid[0]):
            rows = np.flatnonzero(w_rows[i] > 0)
            for j in range(grid[1]):
                cols = np.flatnonzero(w_cols[j] > 0)
                if not (rows.size and cols.size):  # more regions than the sensor has pixels
                    continue
                span = ((int(rows[0]), int(rows[-1]) + 1), (int(cols[0]), int(cols[-1]) + 1))
                window = self._window(span)
                weight = np.outer(w_rows[i, span[0][0]:span[0][1]], w_cols[j, span[1][0]:span[1][1]])
                self.regions.append((window, weight, fft.rfft2(kernels[i, j].astype(np.float64), s=window[0])))
        self._converted = {}

    def _window(self, span) -> tuple:
        """A region's FFT window: its size, and the slices of the region in the image (where its
        weight is not zero), of the image within the kernel's reach of it, of that part in the
        window, and of the region's valid output in the window. The image's rows
        a0 - r .. a1 + r (and columns) are the window's 0 .. h + 2r."""
        from scipy import fft

        r = self.radius
        size = tuple(fft.next_fast_len(b - a + 2 * r, real=True) for a, b in span)
        reach = [(max(a - r, 0), min(b + r, n)) for (a, b), n in zip(span, self.shape, strict=True)]
        return (size,
                tuple(slice(a, b) for a, b in span),
                tuple(slice(lo, hi) for lo, hi in reach),
                tuple(slice(lo - (a - r), hi - (a - r)) for (lo, hi), (a, _) in zip(reach, span, strict=True)),
                tuple(slice(2 * r, 2 * r + b - a) for a, b in span))

    def _constants(self, backend: _FFT) -> list:
        """Each region's (spectrum, weight) in the backend's precision and device, converted once
        per device and dtype (a GPU would otherwise copy them at every call)."""
        key = backend.key()
        if key not in self._converted:
            self._converted[key] = [(backend.array(spectrum), backend.array(weight))
                                    for _, weight, spectrum in self.regions]
        return self._converted[key]

    def __call__(self, image, transpose: bool):
        backend = _FFT(image)
        out = backend.zeros(self.shape)
        for (window_of, _, _), (spectrum, weight) in zip(self.regions, self._constants(backend), strict=True):
            size, region, image_part, inner, valid = window_of
            window = backend.zeros(size)
            if transpose:
                window[valid] = weight * image[region]
                full = backend.irfft2(backend.rfft2(window, size) * spectrum.conj(), size)
                out[image_part] = out[image_part] + full[inner]
            else:
                window[inner] = image[image_part]
                full = backend.irfft2(backend.rfft2(window, size) * spectrum, size)
                out[region] = out[region] + weight * full[valid]
        return out


class _GaussianFFT:
    """A separable kernel's zero-padded convolution by FFT: the symmetric ``taps`` along both
    axes, light beyond the sensor lost, as :func:`_separable` computes it. Symmetric, so
    its own adjoint."""

    def __init__(self, taps: np.ndarray, shape):
        from scipy import fft

        self.radius, self.shape = len(taps) // 2, tuple(shape)
        self.size = tuple(fft.next_fast_len(n + 2 * self.radius, real=True) for n in self.shape)
        kernel = np.zeros(self.size)
        kernel[:len(taps), :len(taps)] = np.outer(taps, taps)
        self.spectrum = fft.rfft2(kernel)
        self._converted = {}

    def __call__(self, image):
        backend = _FFT(image)
        if (key := backend.key()) not in self._converted:
            self._converted[key] = backend.array(self.spectrum)
        full = backend.irfft2(backend.rfft2(image, self.size) * self._converted[key], self.size)
        r, (rows, cols) = self.radius, self.shape
        part = full[r:r + rows, r:r + cols]
        return np.ascontiguousarray(part) if backend.numpy else part.contiguous()


class _FFT:
    """Real FFTs, zeros and constants in the backend (numpy or torch) of ``reference``."""

    def __init__(self, reference):
        self.reference = reference
        self.numpy = is_numpy(reference)

    def key(self) -> tuple:
        """What the backend's constants depend on: the library, device and precision."""
        if self.numpy:
            return ("numpy", self.reference.dtype.itemsize < 8)
        return ("torch", str(self.reference.device), str(self.reference.dtype))

    def zeros(self, shape):
        if self.numpy:
            return np.zeros(shape, self.reference.dtype)
        return self.reference.new_zeros(shape)

    def array(self, value: np.ndarray):
        """``value`` (float64 or complex128) at the reference's precision."""
        if self.numpy:
            single = self.reference.dtype.itemsize < 8
            return value.astype(np.complex64 if np.iscomplexobj(value) else np.float32) if single else value
        import torch

        if np.iscomplexobj(value):
            dtype = torch.complex128 if self.reference.dtype == torch.float64 else torch.complex64
            return torch.as_tensor(value, dtype=dtype, device=self.reference.device)
        return like(value, self.reference)

    def rfft2(self, a, size):
        if self.numpy:
            from scipy import fft

            return fft.rfft2(a, s=size, workers=-1)
        import torch

        return torch.fft.rfft2(a, s=size)

    def irfft2(self, a, size):
        if self.numpy:
            from scipy import fft

            return fft.irfft2(a, s=size, workers=-1).astype(self.reference.dtype, copy=False)
        import torch

        return torch.fft.irfft2(a, s=size)


def blur(geometry: Geometry, image: np.ndarray) -> np.ndarray:
    """The optics' blur of ``geometry`` (its kernels, or its Gaussian) on a (rows, cols) image.

    Zero beyond the image's edges, as :class:`SensorGridOperator` blurs its sensor image.
    """
    image = check_array("image", image, ndim=2).astype(np.float32)
    return _Blur(_check_geometry(geometry), image.shape)(image)


def _separable(image, taps: np.ndarray):
    """``image`` (rows, cols) filtered along both axes by symmetric ``taps``, zero beyond its edges."""
    if len(taps) == 1:
        return image
    if is_numpy(image):
        from scipy.ndimage import convolve1d

        image = convolve1d(image, taps, axis=0, mode="constant")
        return convolve1d(image, taps, axis=1, mode="constant")
    import torch.nn.functional as F

    kernel = like(taps, image)
    radius = len(taps) // 2
    out = F.conv2d(image[None, None], kernel.reshape(1, 1, -1, 1), padding=(radius, 0))
    return F.conv2d(out, kernel.reshape(1, 1, 1, -1), padding=(0, radius))[0, 0]


@functools.cache
def _fixed_sparse_matmul():
    """``a @ x`` differentiable in ``x`` only (to any order), the gradient being ``a_t @ g``.

    torch's own sparse-CSR backward also differentiates the matrix values and is about
    7x slower for these matrices (measured: 0.43 s vs 0.06 s per step at 3.5 M entries).
    """
    import torch

    class FixedSparseMatmul(torch.autograd.Function):
        @staticmethod
        def forward(ctx, x, a, a_t):
            ctx.a, ctx.a_t = a, a_t
            return a @ x

        @staticmethod
        def backward(ctx, grad):
            # Through itself, so that the gradient is differentiable again (a gradient penalty,
            # a Hessian-vector product): a plain product here cut the graph without a word.
            return FixedSparseMatmul.apply(grad, ctx.a_t, ctx.a), None, None

    return FixedSparseMatmul.apply


@dataclass(frozen=True)
class Geometry:
    """How DMD pixels land on the sensor (all in sensor pixels).

    Attributes
    ----------
    matrix : ((float, float), (float, float))
        Sensor (row, col) per DMD (row, col) step: magnification, rotation, inversion.
    offset : (float, float)
        Sensor (row, col) of the centre of DMD pixel (0, 0) at the start of frame 0.
    shear_per_frame : (float, float)
        Sensor (row, col) displacement per frame (the galvo sweep; continuous in time). It
        moves the distorted image rigidly: the distortion terms below are evaluated at the
        position at the start of frame 0 (the optics' distortion is fixed to the DMD
        position, as the bench's dots show: evaluated where the sweep has carried the image,
        it misplaced the last frame's dots by 0.95 px RMS at 714 x 574, against 0.10 px).
    footprint : (float, float)
        Extent of one mirror's image in DMD pixel units along (row, col): the linear fill factor.
    diamond : bool
        Odd DMD rows are displaced by half a pixel towards +n (the DMD's diamond layout,
        ``optics_sim.optics.dmd.DMDConfig``).
    distortion_k1 : float
        Radial distortion about ``centre``: ``p' = c + (p - c) (1 + k1 |p - c|^2)`` (1 / px^2),
        ``p`` the affine position at the start of frame 0.
    centre : (float, float)
        Distortion centre on the sensor (row, col), at the start of frame 0 (the sweep
        carries it with the image).
    distortion_poly : tuple of (float, float)
        Polynomial distortion (field-dependent spot centroids that no radial term
        describes): a sensor (row, col) displacement (px) of ``sum_t c_t u^i v^j`` over the
        terms of orders 2 to N in the order of :func:`distortion_terms`, with
        ``(u, v) = (p - centre) / distortion_scale_px`` and ``p`` the affine position at the
        start of frame 0; added after the radial term. Empty: none.
    distortion_scale_px : float
        The normalising radius of ``distortion_poly`` (sensor px).
    psf_sigma_px : float
        Gaussian blur sigma of the optics on the sensor (sensor px; 0: none), used
        everywhere when ``psf_sigma_field_px`` is empty.
    psf_sigma_field_px : tuple of tuples of float
        The blur sigma (sensor px) across the field: a (G_rows, G_cols) grid of values at the
        centres of equal regions tiling the sensor, interpolated between them
        (:func:`sigma_map`); empty: ``psf_sigma_px`` everywhere.
    psf_kernels : tuple (G_rows, G_cols, k, k) of float
        The blur measured across the field, which replaces the Gaussian when given: a
        kernel (k x k sensor px, k odd, centred; non-negative, each sums to 1) for the centre of each
        of G_rows x G_cols equal regions tiling the sensor, blended bilinearly between
        them (:func:`field_weights`). It blurs the image of the mirrors' footprints, their
        sweep and the pixels' area (what :class:`SensorGridOperator` samples), so it is the
        optics' point spread alone. Empty: the Gaussian.
    """

    matrix: tuple[tuple[float, float], tuple[float, float]]
    offset: tuple[float, float]
    shear_per_frame: tuple[float, float]
    footprint: tuple[float, float] = (1.0, 1.0)
    diamond: bool = False
    distortion_k1: float = 0.0
    centre: tuple[float, float] = (0.0, 0.0)
    distortion_poly: tuple[tuple[float, float], ...] = ()
    distortion_scale_px: float = 1.0
    psf_sigma_px: float = 0.0
    psf_sigma_field_px: tuple[tuple[float, ...], ...] = ()
    psf_kernels: tuple = ()

    def __post_init__(self):
        shapes = {"matrix": ("a 2 x 2 matrix of numbers", lambda s: s == (2, 2)),
                  "offset": ("two numbers (row, col)", lambda s: s == (2,)),
                  "shear_per_frame": ("two numbers (row, col)", lambda s: s == (2,)),
                  "footprint": ("two numbers (row, col) > 0", lambda s: s == (2,)),
                  "centre": ("two numbers (row, col)", lambda s: s == (2,)),
                  "distortion_k1": ("a number", lambda s: s == ()),
                  "distortion_poly": ("pairs (row, col) of numbers, one per term",
                                      lambda s: s == (0,) or (len(s) == 2 and s[1] == 2)),
                  "distortion_scale_px": ("a number > 0", lambda s: s == ()),
                  "psf_sigma_px": ("a number >= 0", lambda s: s == ()),
                  "psf_sigma_field_px": ("a 2-D grid of numbers >= 0 (rows of regions), or empty",
                                         lambda s: s == (0,) or (len(s) == 2 and min(s) > 0)),
                  "psf_kernels": ("a (G_rows, G_cols, k, k) grid of square kernels of odd side k, or empty",
                                  lambda s: s == (0,) or (len(s) == 4 and min(s) > 0 and s[2] == s[3]
                                                          and s[2] % 2 == 1))}
        for name, (allowed, shape_ok) in shapes.items():
            value = getattr(self, name)
            try:
                if isinstance(value, (str, bytes, bool, np.bool_)):
                    raise ValueError
                values = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise ParameterError(f"geometry.{name}", value, allowed) from None
            if not shape_ok(values.shape):
                raise ParameterError(f"geometry.{name}", value, allowed)
            if not np.all(np.isfinite(values)):
                raise ParameterError(f"geometry.{name}", value, "finite numbers")
        if not isinstance(self.diamond, (bool, np.bool_)):
            raise ParameterError("geometry.diamond", self.diamond, "True or False")
        for name, low in (("footprint", 0.0), ("distortion_scale_px", 0.0)):
            if np.any(np.asarray(getattr(self, name), float) <= low):
                raise ParameterError(f"geometry.{name}", getattr(self, name), f"numbers > {low:g}")
        for name in ("psf_sigma_px", "psf_sigma_field_px"):
            if np.any(np.asarray(getattr(self, name), float) < 0):
                raise ParameterError(f"geometry.{name}", getattr(self, name), "blur sigmas >= 0 (sensor px)")
        if np.size(self.psf_kernels):
            kernels = np.asarray(self.psf_kernels, float)
            if kernels.min() < 0:
                raise ParameterError("geometry.psf_kernels", f"kernels with values down to {kernels.min():.3g}",
                                     "non-negative kernels (a point spread is light)")
            sums = kernels.sum(axis=(2, 3))
            if not np.allclose(sums, 1.0, atol=1e-3):
                raise ParameterError("geometry.psf_kernels", f"kernels summing to {sums.min():.4g} to {sums.max():.4g}",
                                     "kernels that each sum to 1 (the flat field holds the throughput)")

    def translated(self, by) -> Geometry:
        """This geometry with its image moved by ``by`` (sensor row, col): the offset and the
        distortion's centre together, as the sweep moves it (a later frame's start, a canvas)."""
        return dataclasses.replace(self, offset=tuple(np.add(self.offset, by).tolist()),
                                   centre=tuple(np.add(self.centre, by).tolist()))

    def dmd_to_sensor(self, m, n, frame_position):
        """Sensor (row, col) of the centre of DMD pixel (m, n) at ``frame_position`` (frames).

        Fractional (m, n) are points of the DMD plane in pixel units; with ``diamond``
        the half-pixel shift of odd rows is applied to ``round(m)``.
        """
        m = np.asarray(m, np.float64)
        n = np.asarray(n, np.float64)
        if self.diamond:
            n = n + 0.5 * (np.floor(m + 0.5) % 2)
        A = np.asarray(self.matrix, np.float64)
        p0 = self.offset[0] + A[0, 0] * m + A[0, 1] * n
        p1 = self.offset[1] + A[1, 0] * m + A[1, 1] * n
        d0, d1 = p0 - self.centre[0], p1 - self.centre[1]
        if self.distortion_k1:
            scale = 1.0 + self.distortion_k1 * (d0 * d0 + d1 * d1)
            p0, p1 = self.centre[0] + d0 * scale, self.centre[1] + d1 * scale
        if self.distortion_poly:
            coef = np.asarray(self.distortion_poly, np.float64)
            terms = distortion_design(d0 / self.distortion_scale_px, d1 / self.distortion_scale_px,
                                      distortion_order(len(coef)))
            p0, p1 = p0 + terms @ coef[:, 0], p1 + terms @ coef[:, 1]
        return p0 + self.shear_per_frame[0] * frame_position, p1 + self.shear_per_frame[1] * frame_position


def distortion_terms(order: int) -> list[tuple[int, int]]:
    """The exponents ``(i, j)`` of ``u^i v^j`` of a polynomial distortion up to ``order``:
    orders 2 to ``order``, each from ``u^k`` to ``v^k`` (orders 0 and 1 are the affine part)."""
    return [(k - j, j) for k in range(2, order + 1) for j in range(k + 1)]


def distortion_order(n_terms: int) -> int:
    """The order of a polynomial distortion of ``n_terms`` coefficients (:func:`distortion_terms`)."""
    order = 1
    while len(distortion_terms(order)) < n_terms:
        order += 1
    if len(distortion_terms(order)) != n_terms:
        raise ParameterError("distortion_poly", f"{n_terms} terms", "the terms of orders 2 to N (3, 7, 12, 18, ...)")
    return order


def distortion_design(u, v, order: int) -> np.ndarray:
    """The polynomial distortion's terms at normalised positions ``(u, v)``: (..., n_terms)."""
    u, v = np.asarray(u, np.float64), np.asarray(v, np.float64)
    return np.stack([u**i * v**j for i, j in distortion_terms(order)], axis=-1)


#: Row sums ``A A^T 1`` below this fraction of the largest are taken as 0 where the blur is
#: computed by FFT (:meth:`SensorGridOperator.row_sums_AAt`): its rounding reaches 4e-7 of the
#: largest there, some of it negative, as large as the true sums of a Gaussian's far corners.
ROW_SUM_FLOOR = 1e-6


class SensorGridOperator(ForwardOperator):
    """Forward model on the sensor grid for a mask, T frames and a calibrated geometry.

    Parameters
    ----------
    mask : (H, W) array
        Coded aperture on the DMD grid.
    T : int
        Number of frames.
    geometry : Geometry
        Mapping from DMD pixels and frames to sensor pixels.
    sensor_shape : (rows, cols)
        Measurement size in sensor pixels.
    gain : (rows, cols) array, optional
        Relative response of each sensor pixel (flat field, relative illumination).
    supersample : int
        Sub-samples per DMD pixel side for the footprint integration (a box of
        ``geometry.footprint``), unless ``footprint_samples`` is given.
    footprint_samples : (K, 2) array, optional
        Points of one mirror's reflecting area as (row, col) offsets from its centre in
        DMD pixel units (e.g. the 45-degree mirrors of a diamond DMD, from
        ``optics_sim.optics.dmd.footprint_samples``), each of equal weight.
    time_samples : int
        Sub-samples per frame for the continuous sweep.
    model_error : float
        The model's own relative error, measured by its calibration
        (:attr:`~physics.ForwardOperator.model_error`; 0: not known).

    Notes
    -----
    Shapes: video ``(T, H, W)`` on the DMD grid; measurement ``(rows, cols)``.
    """

    def __init__(
        self,
        mask,
        T: int,
        geometry: Geometry,
        sensor_shape,
        *,
        gain=None,
        supersample: int = 4,
        time_samples: int = 4,
        footprint_samples=None,
        model_error: float = 0.0,
    ):
        self.mask = check_mask(mask)
        self.T = check_int("T", T, low=1)
        self.geometry = _check_geometry(geometry)
        self.model_error = check_range("model_error", model_error, 0.0, 1.0)
        rows, cols = _check_pair("sensor_shape", sensor_shape)
        self.video_shape = (self.T, *self.mask.shape)
        self.measurement_shape = (rows, cols)
        ss = check_int("supersample", supersample, low=1)
        nt = check_int("time_samples", time_samples, low=1)
        self.gain = None
        if gain is not None:
            gain = check_array("gain", gain, ndim=2)
            if gain.shape != self.measurement_shape:
                raise ParameterError("gain", gain, f"expected shape {self.measurement_shape}")
            if gain.min(initial=0.0) < 0:
                raise ParameterError("gain", gain, "pixel responses >= 0 (0: a dead or held-out pixel)")
            self.gain = gain.astype(np.float32)
        footprint_samples = _footprint(geometry, ss, footprint_samples)
        # A = diag(gain) B P: the blur stays a factor (of separable filters), because
        # multiplied into P it multiplies the entries by the kernel's area (15 GB for a
        # 128 x 128 scene at a pixel ratio of 3).
        self.sampling = self._sampling_matrix(footprint_samples, nt).astype(np.float32)
        if self.sampling.nnz == 0:
            raise ParameterError("geometry", geometry, f"puts no open mirror of the mask on the {rows} x {cols} "
                                 "sensor pixels")
        self.blur = _Blur(geometry, self.measurement_shape)
        self._reach = None
        if self.blur.support is not None:
            # The FFTs' rounding (1e-7 of the peak) lands everywhere; beyond the kernels'
            # reach of the sampled pixels the blur is exactly 0, as it is kept (GAP divides
            # by A A^T 1, which must be 0 where no light can arrive).
            from scipy.ndimage import binary_dilation

            sampled = (np.diff(self.sampling.indptr) > 0).reshape(self.measurement_shape)
            self._reach = binary_dilation(sampled, self.blur.support).astype(np.float32)
        self._torch = None

    def _sampling_matrix(self, footprint: np.ndarray, nt: int) -> sp.csr_matrix:
        rows, cols = self.measurement_shape
        samples = _samples(self.mask, self.T, self.geometry, self.measurement_shape, footprint, nt)
        pixels, voxels, values = (np.concatenate(part) for part in zip(*samples, strict=True))
        shape = (rows * cols, self.T * self.mask.size)
        return sp.csr_matrix((values.astype(np.float32), (pixels, voxels)), shape=shape)

    def _optics(self, image, transpose: bool = False):
        """Blur then gain on a (rows, cols) image (numpy or torch), or their adjoint."""
        gain = None if self.gain is None else like(self.gain, image)
        reach = None if self._reach is None else like(self._reach, image)
        if transpose:
            image = image if gain is None else image * gain
            return self.blur(image if reach is None else image * reach, True)
        image = self.blur(image)
        image = image if reach is None else image * reach
        return image if gain is None else image * gain

    def _forward(self, x):
        if not is_numpy(x) and x.dtype.itemsize < 4:  # half precision: torch's sparse products lack it
            return self._forward(x.float()).to(x.dtype)
        if is_numpy(x):
            y = self.sampling @ x.reshape(-1).astype(np.float32)
        else:
            a, a_t = self._torch_pair(x)
            y = _fixed_sparse_matmul()(x.reshape(-1, 1), a, a_t)
        return self._optics(y.reshape(self.measurement_shape))

    def _adjoint(self, y):
        if not is_numpy(y) and y.dtype.itemsize < 4:
            return self._adjoint(y.float()).to(y.dtype)
        y = self._optics(y.astype(np.float32) if is_numpy(y) else y, transpose=True)
        if is_numpy(y):
            return (self.sampling.T @ y.reshape(-1)).reshape(self.video_shape)
        a, a_t = self._torch_pair(y)
        return _fixed_sparse_matmul()(y.reshape(-1, 1), a_t, a).reshape(self.video_shape)

    def row_sums_AAt(self, reference=None):
        """``A A^T 1`` (:meth:`~physics.ForwardOperator.row_sums_AAt`). With measured kernels,
        or a wide Gaussian (:data:`FFT_BLUR_WORK`), which blur by FFT, values below
        :data:`ROW_SUM_FLOOR` of the largest are 0: there the FFTs' rounding (1e-8 where the
        sum is 0, up to 4e-7 of the largest) is as large as the sum (a Gaussian's far corners
        keep less than 1e-6 of it), and GAP divides by them."""
        sums = super().row_sums_AAt(reference)
        if self.blur.support is None:
            return sums
        if is_numpy(sums):
            return np.where(sums > ROW_SUM_FLOOR * sums.max(initial=0.0), sums, 0.0).astype(sums.dtype)
        return sums.where(sums > ROW_SUM_FLOOR * sums.max(), sums.new_zeros(()))

    def _torch_pair(self, reference):
        """The sampling matrix and its transpose as torch CSR tensors on ``reference``'s device and dtype."""
        if self._torch is None:
            self._torch = (_as_torch_csr(self.sampling), _as_torch_csr(self.sampling.T.tocsr()))
        return tuple(m.to(reference.device, reference.dtype) for m in self._torch)

    def subset(self, keep) -> SensorGridOperator:
        """The same model with the pixels where ``keep`` is false given no response (gain 0)."""
        keep = check_keep(keep, self.measurement_shape)
        restricted = copy.copy(self)
        restricted.gain = keep if self.gain is None else keep * self.gain
        return restricted

    def _restricted(self, cols: np.ndarray):
        """``A`` and ``A^T`` restricted to the voxels ``cols``, on the sampling matrix's columns directly."""
        sub = self.sampling[:, cols].tocsr()
        sub_t = sub.T.tocsr()
        shape = self.measurement_shape

        def matvec(v):
            return self._optics((sub @ np.ravel(v).astype(np.float32)).reshape(shape)).ravel()

        def rmatvec(u):
            return sub_t @ self._optics(np.reshape(u, shape).astype(np.float32), transpose=True).ravel()

        return matvec, rmatvec

def open_response(geometry: Geometry, dmd_shape, sensor_shape, *, frames: int = 1, supersample: int = 4,
                  time_samples: int = 4, footprint_samples=None) -> np.ndarray:
    """What a fully open DMD shows during its first ``frames`` frames under ``geometry``, with its
    blur and no gain.

    Equal to ``SensorGridOperator(ones(dmd_shape), frames, geometry, sensor_shape, ...).forward(ones)``
    (arguments as there; for ``frames > 1`` approximately, below), computed without building
    the sampling matrix: the model a flat-field capture is divided by. For ``frames > 1`` the
    first frame's image (on a canvas that holds what later frames sweep in) is summed
    at each later frame's sweep (the sweep carries the distorted image rigidly), shifted by
    linear interpolation: that keeps the light and its local mean (a 4 px Gaussian's,
    within 0.8 %), not each pixel's share of a mirror lattice finer than the blur (0.3 to
    16 % rms from the sampled sum, by T, lattice and blur: 0.3 % after the bench's 2 px
    blur at 256 x 256 and T = 31).

    Returns
    -------
    (rows, cols) float32 ndarray
    """
    from scipy.ndimage import shift

    rows, cols = _check_pair("sensor_shape", sensor_shape)
    mask = np.ones(_check_pair("dmd_shape", dmd_shape), np.float32)
    geometry = _check_geometry(geometry)
    frames = check_int("frames", frames, low=1)
    footprint = _footprint(geometry, check_int("supersample", supersample, low=1), footprint_samples)
    time_samples = check_int("time_samples", time_samples, low=1)
    sweep = np.asarray(geometry.shear_per_frame, np.float64)
    # The first frame on a canvas wide enough for the light that later frames sweep onto the sensor.
    pad = (np.ceil(np.abs(sweep) * (frames - 1)).astype(int) + 1) if frames > 1 else np.zeros(2, int)
    canvas = (rows + 2 * int(pad[0]), cols + 2 * int(pad[1]))
    first = np.zeros(canvas[0] * canvas[1])
    for pixels, _, values in _samples(mask, 1, geometry.translated(pad), canvas, footprint, time_samples):
        first += np.bincount(pixels, weights=values, minlength=first.size)
    first = first.reshape(canvas)
    image = first + sum((shift(first, k * sweep, order=1, mode="constant") for k in range(1, frames)),
                        np.zeros_like(first))
    image = image[pad[0]:pad[0] + rows, pad[1]:pad[1] + cols]
    return _Blur(geometry, (rows, cols))(np.ascontiguousarray(image, np.float32))


def _check_geometry(geometry) -> Geometry:
    if not isinstance(geometry, Geometry):
        raise ParameterError("geometry", geometry, "a physics.Geometry (how DMD pixels land on the sensor)")
    return geometry


def _check_pair(name: str, shape) -> tuple[int, int]:
    """``shape`` as ``(rows, cols)``: two integers >= 1."""
    if isinstance(shape, (str, bytes)) or not hasattr(shape, "__len__") or len(shape) != 2:
        raise ParameterError(name, shape, "a pair (rows, cols) of integers >= 1")
    return check_int(name, shape[0], low=1), check_int(name, shape[1], low=1)


def _footprint(geometry: Geometry, supersample: int, footprint_samples) -> np.ndarray:
    """Footprint sample offsets (K, 2): those given, else a ``supersample``-square box of ``geometry.footprint``."""
    if footprint_samples is None:
        offs = (np.arange(supersample) + 0.5) / supersample - 0.5
        dm, dn = np.meshgrid(offs * geometry.footprint[0], offs * geometry.footprint[1], indexing="ij")
        footprint_samples = np.stack([dm.ravel(), dn.ravel()], axis=1)
    footprint_samples = check_array("footprint_samples", footprint_samples, ndim=2)
    if footprint_samples.shape[1] != 2 or len(footprint_samples) == 0:
        raise ParameterError("footprint_samples", footprint_samples, "a non-empty (K, 2) array of offsets")
    return footprint_samples


def _samples(mask, T, geometry: Geometry, shape, footprint: np.ndarray, nt: int, block: int = 32768):
    """Per block of mirrors and frame: (sensor pixel index, voxel index, weight), an entry per pixel a voxel reaches.

    The footprint and time samples of a voxel fall on a few pixels; summing them here
    (sorted per voxel) keeps the entries some 25 times fewer than the samples. The
    polynomial distortion is evaluated once per mirror, at its centre (the sweep moves the
    distorted image rigidly; across a footprint it changes by some 0.003 px, and per sample
    it made a 714 x 574 operator 25 times slower to build).
    """
    H, W = mask.shape
    m_all, n_all = np.nonzero(mask > 0)
    taus = (np.arange(nt) + 0.5) / nt
    rows, cols = shape
    per_sample = 1.0 / (len(footprint) * nt)
    diamond = geometry.diamond
    distorted = dataclasses.replace(geometry, diamond=False)
    geometry = dataclasses.replace(distorted, distortion_poly=())
    for first in range(0, len(m_all), block):
        m, n = m_all[first : first + block], n_all[first : first + block]
        weight = mask[m, n] * per_sample
        # The diamond shift belongs to the mirror's row, not to where a sample point falls.
        centre_n = n + 0.5 * (m % 2) if diamond else n
        dm = m[:, None] + footprint[:, 0]
        dn = centre_n[:, None] + footprint[:, 1]
        shift = (0.0, 0.0)
        if distorted.distortion_poly:
            shift = tuple((a - b)[:, None] for a, b in zip(distorted.dmd_to_sensor(m, centre_n, 0.0),
                                                           geometry.dmd_to_sensor(m, centre_n, 0.0), strict=True))
        for k in range(T):
            pixels = np.empty((len(m), nt * len(footprint)), np.int64)
            for t, tau in enumerate(taus):
                p0, p1 = geometry.dmd_to_sensor(dm, dn, k + tau)
                p0, p1 = p0 + shift[0], p1 + shift[1]
                i = np.floor(p0 + 0.5).astype(np.int64)
                j = np.floor(p1 + 0.5).astype(np.int64)
                outside = (i < 0) | (i >= rows) | (j < 0) | (j >= cols)
                pixels[:, t * len(footprint) : (t + 1) * len(footprint)] = np.where(outside, -1, i * cols + j)
            pixels.sort(axis=1)
            starts = np.ones(pixels.shape, bool)
            starts[:, 1:] = pixels[:, 1:] != pixels[:, :-1]
            row, col = np.nonzero(starts)
            flat = row * pixels.shape[1] + col
            counts = np.diff(np.append(flat, pixels.size))
            pixel = pixels[row, col]
            keep = pixel >= 0
            yield pixel[keep], (k * H * W + m * W + n)[row[keep]], (counts * weight[row])[keep]
