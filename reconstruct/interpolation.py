"""Per-frame interpolation of the expanded samples (eq. 6): nearest neighbour, linear, cubic.

``linear`` (Delaunay, piecewise linear) and ``cubic`` (Clough-Tocher, C1 piecewise
cubic) come from :mod:`scipy.interpolate`. When every frame is sampled at the same
pixels (an SPCA, or any static mask on the DMD grid) one triangulation serves all
frames and scipy interpolates the T value columns in one call. Pixels outside the
convex hull of the samples take their nearest sample's value.
"""

from __future__ import annotations

import time

import numpy as np
from scipy import interpolate, ndimage, spatial

from physics._validate import ParameterError

from .registry import Reconstruction


def _nearest_fill(values: np.ndarray, known: np.ndarray, indices=None) -> tuple[np.ndarray, np.ndarray]:
    if indices is None:
        if not known.any():
            raise ParameterError("operator", "a frame without samples", "a mask that samples every frame (an open "
                                 "pixel in each; nothing to interpolate)")
        indices = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    return values[tuple(indices)], indices


def nni(y, operator) -> Reconstruction:
    """Nearest-neighbour interpolation of each frame's samples.

    Parameters
    ----------
    y : (H, W') array
        Measurement.
    operator
        Forward model with ``expand``.

    Returns
    -------
    Reconstruction
        ``video`` (T, H, W); ``info['seconds']``.
    """
    start = time.perf_counter()
    video = nearest_fill(operator.expand(y, temporal="auto"))
    return Reconstruction(video, {"seconds": time.perf_counter() - start})


def nearest_fill(samples) -> np.ndarray:
    """Each frame of ``samples`` (:class:`~physics.Samples`) filled from its nearest sample, (T, H, W) float32."""
    out = np.empty(samples.values.shape, np.float32)
    indices = None
    for k in range(out.shape[0]):
        reuse = indices if samples.static_pattern else None
        out[k], indices = _nearest_fill(samples.values[k], samples.known[k], reuse)
    return out


_INTERPOLATORS = {"linear": interpolate.LinearNDInterpolator, "cubic": interpolate.CloughTocher2DInterpolator}


def _scattered(values: np.ndarray, known: np.ndarray, kind: str) -> np.ndarray:
    """Interpolate frames ``values`` (F, H, W) sampled at the common pixels ``known`` (H, W)."""
    if known.sum() < 3:
        raise ParameterError("operator", f"{int(known.sum())} samples per frame", "at least 3 (open mask pixels per "
                             "frame) to triangulate; method 'nni' takes fewer")
    H, W = known.shape
    rows, cols = np.nonzero(known)
    try:
        triangulation = spatial.Delaunay(np.column_stack([rows, cols]).astype(np.float64))
    except spatial.QhullError:
        raise ParameterError("mask", f"{rows.size} samples per frame on one line",
                             f"samples that span an area for {kind} interpolation (nni takes any)") from None
    columns = values[:, rows, cols].T.astype(np.float64)  # (N, F): one interpolant, F value sets
    grid_r, grid_c = np.mgrid[0:H, 0:W]
    field = _INTERPOLATORS[kind](triangulation, columns, fill_value=np.nan)(grid_r.ravel(), grid_c.ravel())
    out = field.T.reshape(values.shape[0], H, W).astype(np.float32)
    outside = np.isnan(out[0])
    if outside.any():
        indices = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
        out[:, outside] = values[:, indices[0][outside], indices[1][outside]]
    return out


def untriangulable(samples) -> str | None:
    """Why some frame's samples cannot be triangulated (fewer than 3, or all on one line), or None."""
    for known in [samples.known[0]] if samples.static_pattern else samples.known:
        rows, cols = np.nonzero(known)
        if rows.size < 3:
            return f"{rows.size} samples per frame"
        points = np.column_stack([rows, cols]).astype(np.float64)
        if np.linalg.matrix_rank(points - points.mean(axis=0)) < 2:
            return f"{rows.size} samples per frame on one line"
    return None


def interpolation_needs(option: str, samples, why: str) -> None:
    """Refuse ``option = True`` of a method whose step ``why`` interpolates samples that cannot be triangulated."""
    if (reason := untriangulable(samples)) is not None:
        raise ParameterError(option, True, f"False for these samples ({reason}): {why}, which needs at least 3 "
                             "per frame that span an area")


def scattered_interpolation(samples, kind: str) -> np.ndarray:
    """Interpolate each frame of :class:`~physics.Samples` with ``kind``.

    Parameters
    ----------
    samples : Samples
        ``values`` and ``known``, both (T, H, W).
    kind : str
        ``'linear'`` or ``'cubic'``.

    Returns
    -------
    (T, H, W) ndarray of float32
    """
    if samples.static_pattern:
        return _scattered(samples.values, samples.known[0], kind)
    return np.concatenate([_scattered(v[None], k, kind) for v, k in zip(samples.values, samples.known, strict=True)])


def _interpolation_method(kind: str):
    def method(y, operator) -> Reconstruction:
        start = time.perf_counter()
        video = scattered_interpolation(operator.expand(y, temporal="auto"), kind)
        return Reconstruction(video, {"seconds": time.perf_counter() - start})

    method.__name__ = kind
    method.__doc__ = f"""{kind.capitalize()} scattered-data interpolation of each frame's samples ({
        "Delaunay, piecewise linear" if kind == "linear" else "Clough-Tocher, C1 piecewise cubic"
    }).

    Parameters
    ----------
    y : (H, W') array
        Measurement.
    operator
        Forward model with ``expand``.

    Returns
    -------
    Reconstruction
        ``video`` (T, H, W); ``info['seconds']``.
    """
    return method


linear = _interpolation_method("linear")
cubic = _interpolation_method("cubic")
