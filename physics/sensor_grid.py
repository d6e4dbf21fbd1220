"""The calibrated sensor-grid forward model: DMD grid video -> sensor-grid measurement.

A real COSUP frame lives on the 5.5 um sensor grid: one DMD pixel images to about
1.31 sensor pixels, the galvo moves the image by a non-integer number of pixels per
frame (continuously, so each frame is smeared along the sweep), and the optics blur.
:class:`SensorGridOperator` builds that map from a calibrated :class:`Geometry` (see
``optics_sim.bench.calibration``) as a sparse sampling matrix ``P`` (sensor pixels x
voxels ``(T, H, W)``) with the mask folded in, followed by a separable blur and a
per-pixel gain, so that forward and adjoint are exact and the same operator serves
numpy and (differentiable) torch.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ._validate import ParameterError, check_array, check_int
from .operator import ForwardOperator, check_keep, is_numpy, like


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



def _gaussian_blur_1d(n: int, sigma_px: float) -> np.ndarray:
    """(n, n) Gaussian blur along one sensor axis; taps that fall off the sensor are dropped (light is lost)."""
    radius = max(1, int(np.ceil(3 * sigma_px)))
    taps = np.arange(-radius, radius + 1)
    g = np.exp(-0.5 * (taps / sigma_px) ** 2)
    g /= g.sum()
    i = np.arange(n)
    offset = i[None, :] - i[:, None]
    return np.where(np.abs(offset) <= radius, g[np.clip(offset + radius, 0, 2 * radius)], 0.0).astype(np.float32)


@functools.cache
def _fixed_sparse_matmul():
    """``a @ x`` differentiable in ``x`` only, the gradient being ``a_t @ g``.

    torch's own sparse-CSR backward also differentiates the matrix values and is about
    7x slower for these matrices (measured: 0.43 s vs 0.06 s per step at 3.5 M entries).
    """
    import torch

    class FixedSparseMatmul(torch.autograd.Function):
        @staticmethod
        def forward(ctx, x, a, a_t):
            ctx.a_t = a_t
            return a @ x

        @staticmethod
        def backward(ctx, grad):
            return ctx.a_t @ grad, None, None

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
        Sensor (row, col) displacement per frame (the galvo sweep; continuous in time).
    footprint : (float, float)
        Extent of one mirror's image in DMD pixel units along (row, col): the linear fill factor.
    diamond : bool
        Odd DMD rows are displaced by half a pixel towards +n (the DMD's diamond layout,
        ``optics_sim.optics.dmd.DMDConfig``).
    distortion_k1 : float
        Radial distortion about ``centre``: ``p' = c + (p - c) (1 + k1 |p - c|^2)`` (1 / px^2).
    centre : (float, float)
        Distortion centre on the sensor (row, col).
    psf_sigma_px : float
        Gaussian blur of the optics on the sensor (0: none).
    """

    matrix: tuple[tuple[float, float], tuple[float, float]]
    offset: tuple[float, float]
    shear_per_frame: tuple[float, float]
    footprint: tuple[float, float] = (1.0, 1.0)
    diamond: bool = False
    distortion_k1: float = 0.0
    centre: tuple[float, float] = (0.0, 0.0)
    psf_sigma_px: float = 0.0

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
        p0 = self.offset[0] + A[0, 0] * m + A[0, 1] * n + self.shear_per_frame[0] * frame_position
        p1 = self.offset[1] + A[1, 0] * m + A[1, 1] * n + self.shear_per_frame[1] * frame_position
        if self.distortion_k1:
            d0, d1 = p0 - self.centre[0], p1 - self.centre[1]
            scale = 1.0 + self.distortion_k1 * (d0 * d0 + d1 * d1)
            p0, p1 = self.centre[0] + d0 * scale, self.centre[1] + d1 * scale
        return p0, p1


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
    ):
        self.mask = check_array("mask", mask, ndim=2).astype(np.float32)
        self.T = check_int("T", T, low=1)
        self.geometry = geometry
        rows, cols = (check_int("sensor_shape", v, low=1) for v in sensor_shape)
        self.video_shape = (self.T, *self.mask.shape)
        self.measurement_shape = (rows, cols)
        ss = check_int("supersample", supersample, low=1)
        nt = check_int("time_samples", time_samples, low=1)
        footprint_samples = _footprint(geometry, ss, footprint_samples)
        # A = diag(gain) (B_rows x B_cols) P: the blur stays a separable factor, because
        # multiplied into P it multiplies the entries by the kernel's area (15 GB for a
        # 128 x 128 scene at a pixel ratio of 3).
        self.sampling = self._sampling_matrix(footprint_samples, nt).astype(np.float32)
        self.blur = _blur_pair(geometry, self.measurement_shape)
        self.gain = None
        if gain is not None:
            gain = check_array("gain", gain, ndim=2)
            if gain.shape != self.measurement_shape:
                raise ParameterError("gain", gain, f"expected shape {self.measurement_shape}")
            self.gain = gain.astype(np.float32)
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
        blur = None if self.blur is None else tuple(like(b, image) for b in self.blur)
        if transpose and gain is not None:
            image = image * gain
        if blur is not None:
            b_rows, b_cols = blur
            image = b_rows.T @ image @ b_cols if transpose else b_rows @ image @ b_cols.T
        if not transpose and gain is not None:
            image = image * gain
        return image

    def _forward(self, x):
        if is_numpy(x):
            y = self.sampling @ x.reshape(-1).astype(np.float32)
        else:
            a, a_t = self._torch_pair(x)
            y = _fixed_sparse_matmul()(x.reshape(-1, 1), a, a_t)
        return self._optics(y.reshape(self.measurement_shape))

    def _adjoint(self, y):
        y = self._optics(y.astype(np.float32) if is_numpy(y) else y, transpose=True)
        if is_numpy(y):
            return (self.sampling.T @ y.reshape(-1)).reshape(self.video_shape)
        a, a_t = self._torch_pair(y)
        return _fixed_sparse_matmul()(y.reshape(-1, 1), a_t, a).reshape(self.video_shape)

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

def open_response(geometry: Geometry, dmd_shape, sensor_shape, *, supersample: int = 4, time_samples: int = 4,
                  footprint_samples=None) -> np.ndarray:
    """What a fully open DMD shows during one frame under ``geometry``, with its blur and no gain.

    Equal to ``SensorGridOperator(ones(dmd_shape), 1, geometry, sensor_shape, ...).forward(ones)``
    (arguments as there), computed without building the sampling matrix: the model a
    flat-field capture is divided by.

    Returns
    -------
    (rows, cols) float32 ndarray
    """
    rows, cols = (check_int("sensor_shape", v, low=1) for v in sensor_shape)
    mask = np.ones(tuple(check_int("dmd_shape", v, low=1) for v in dmd_shape), np.float32)
    footprint = _footprint(geometry, check_int("supersample", supersample, low=1), footprint_samples)
    image = np.zeros(rows * cols)
    for pixels, _, values in _samples(mask, 1, geometry, (rows, cols), footprint,
                                      check_int("time_samples", time_samples, low=1)):
        image += np.bincount(pixels, weights=values, minlength=rows * cols)
    image = image.reshape(rows, cols).astype(np.float32)
    blur = _blur_pair(geometry, (rows, cols))
    return image if blur is None else blur[0] @ image @ blur[1].T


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


def _blur_pair(geometry: Geometry, shape):
    """The separable Gaussian blur (rows, cols matrices) of ``geometry.psf_sigma_px``, or None."""
    if geometry.psf_sigma_px <= 0:
        return None
    return _gaussian_blur_1d(shape[0], geometry.psf_sigma_px), _gaussian_blur_1d(shape[1], geometry.psf_sigma_px)


def _samples(mask, T, geometry: Geometry, shape, footprint: np.ndarray, nt: int, block: int = 32768):
    """Per block of mirrors and frame: (sensor pixel index, voxel index, weight), an entry per pixel a voxel reaches.

    The footprint and time samples of a voxel fall on a few pixels; summing them here
    (sorted per voxel) keeps the entries some 25 times fewer than the samples.
    """
    H, W = mask.shape
    m_all, n_all = np.nonzero(mask > 0)
    taus = (np.arange(nt) + 0.5) / nt
    rows, cols = shape
    per_sample = 1.0 / (len(footprint) * nt)
    diamond = geometry.diamond
    geometry = dataclasses.replace(geometry, diamond=False)
    for first in range(0, len(m_all), block):
        m, n = m_all[first : first + block], n_all[first : first + block]
        weight = mask[m, n] * per_sample
        # The diamond shift belongs to the mirror's row, not to where a sample point falls.
        dm = m[:, None] + footprint[:, 0]
        dn = (n + 0.5 * (m % 2) if diamond else n)[:, None] + footprint[:, 1]
        for k in range(T):
            pixels = np.empty((len(m), nt * len(footprint)), np.int64)
            for t, tau in enumerate(taus):
                p0, p1 = geometry.dmd_to_sensor(dm, dn, k + tau)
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
