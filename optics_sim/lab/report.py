"""What a lab calibration found, as numbers and as the arrays of its report figure."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ..bench.calibration import Calibration, box_variance, dot_window_radius, dots_of, spot_centroids
from .files import mean_frame, read_pattern
from .manifest import LabCamera, read_manifest


def calibration_report(folder: str | Path, calibration: Calibration, *, psf_grid: int = 3) -> tuple[dict, dict]:
    """The summary and the figure arrays of a lab calibration of ``folder``.

    Returns
    -------
    summary : dict
        ``magnification_px``, ``rotation_deg``, ``shear_px_per_frame``, ``distortion_k1``,
        ``psf_sigma_px`` (the operator's, one for the field), ``psf_sigma_grid_px`` (the blur
        across the field: medians of the dots' in ``psf_grid`` x ``psf_grid`` regions),
        ``residual_px`` (RMS over the dots, frame 0), ``max_residual_px``,
        ``throughput_dn``, ``gain_p1_p99``, ``dark_mean_dn``, ``dark_rms_dn``, ``dots``.
    arrays : dict
        ``dots_sensor`` (N, 2) measured centroids; ``residual`` (N, 2) measured - fitted;
        ``distortion`` (N, 2) the fitted radial term; ``gain`` (rows, cols); ``psf`` a list
        of ``psf_grid`` x ``psf_grid`` crops (frame 0's dots nearest to the regions' centres)
        with ``psf_centres`` (row, col).
    """
    folder = Path(folder)
    manifest = read_manifest(folder)
    camera = LabCamera(**calibration.camera)
    capture = next(c for c in manifest.captures if c.kind == "dots" and c.frame == 0)
    pattern = read_pattern(folder / capture.pattern, calibration.dmd_shape)
    image = mean_frame([folder / f for f in capture.files], camera, name="dots capture") - calibration.dark_dn
    dots = dots_of(pattern, calibration.dmd_shape)
    geometry = calibration.geometry
    fitted = np.stack(geometry.dmd_to_sensor(dots[:, 0], dots[:, 1], 0.5), axis=1)
    affine = np.stack(dataclasses.replace(geometry, distortion_k1=0.0).dmd_to_sensor(dots[:, 0], dots[:, 1], 0.5),
                      axis=1)
    radius = dot_window_radius(dots, geometry.matrix)
    measured, variances = spot_centroids(image, fitted, radius)
    residual = measured - fitted
    ok = np.all(np.isfinite(residual), axis=1)
    r = int(math.ceil(radius))
    rows, cols = image.shape
    A = np.asarray(geometry.matrix)
    # Each dot's blur: its second moments less the mirror, in-frame sweep and pixel boxes.
    box = box_variance(A, geometry.footprint[0], geometry.shear_per_frame)
    sigma = np.sqrt(np.clip(np.min(variances - box, axis=1), 0, None))
    crops, centres, sigmas = [], [], []
    edges_i, edges_j = np.linspace(0, rows, psf_grid + 1), np.linspace(0, cols, psf_grid + 1)
    for gi in range(psf_grid):
        for gj in range(psf_grid):
            target = np.array([0.5 * (edges_i[gi] + edges_i[gi + 1]), 0.5 * (edges_j[gj] + edges_j[gj + 1])])
            idx = int(np.nanargmin(np.where(ok, np.linalg.norm(measured - target, axis=1), np.inf)))
            ci, cj = np.round(measured[idx]).astype(int)
            crops.append(image[max(ci - r, 0): ci + r + 1, max(cj - r, 0): cj + r + 1])
            centres.append((float(measured[idx, 0]), float(measured[idx, 1])))
            region = ok & (measured[:, 0] >= edges_i[gi]) & (measured[:, 0] < edges_i[gi + 1]) & (
                measured[:, 1] >= edges_j[gj]) & (measured[:, 1] < edges_j[gj + 1])
            sigmas.append(float(np.median(sigma[region])) if region.any() else float("nan"))
    gain = calibration.gain
    lit = gain != 1
    summary = {
        "magnification_px": calibration.magnification_px,
        "rotation_deg": math.degrees(math.atan2(A[1, 0], A[0, 0])),
        "shear_px_per_frame": list(geometry.shear_per_frame),
        "distortion_k1": geometry.distortion_k1,
        "psf_sigma_px": geometry.psf_sigma_px,
        "psf_sigma_grid_px": np.reshape(sigmas, (psf_grid, psf_grid)).tolist(),
        "residual_px": float(np.sqrt(np.mean((residual[ok] ** 2).sum(axis=1)))),
        "max_residual_px": float(np.max(np.linalg.norm(residual[ok], axis=1))),
        "fit_residual_px": calibration.residual_px,
        "throughput_dn": calibration.throughput,
        "gain_p1_p99": [float(v) for v in np.percentile(gain[lit], [1, 99])] if lit.any() else [1.0, 1.0],
        "dark_mean_dn": float(calibration.dark_dn.mean()),
        "dark_rms_dn": float(calibration.dark_dn.std()),
        "dots": int(ok.sum()),
        "T": calibration.T,
        "config_hash": calibration.config_hash,
    }
    arrays = {"dots_sensor": measured[ok], "residual": residual[ok], "distortion": (fitted - affine)[ok],
              "gain": gain, "psf": crops, "psf_centres": centres}
    return summary, arrays
