"""What a lab calibration found, as numbers and as the arrays of its report figure."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from physics.noise import lit_pixels

from ..bench.calibration import Calibration, distortion_model, dot_window_radius, dots_of, spot_centroids
from .calibrate import mask_frame_image, uniform_image
from .files import mean_frame, read_pattern
from .manifest import LabCamera, read_manifest


def calibration_report(folder: str | Path, calibration: Calibration) -> tuple[dict, dict]:
    """The summary and the figure arrays of a lab calibration of ``folder``.

    Returns
    -------
    summary : dict
        ``magnification_px``, ``rotation_deg``, ``shear_px_per_frame``, ``distortion_model``
        (``radial``, ``polyN`` or ``none``), ``distortion_k1``, ``psf_sigma_px`` (the median
        blur), ``psf_sigma_field_px`` (the calibrated blur across the field, per region),
        ``psf_kernel_grid`` (the regions of the measured kernels, ``[]`` where the Gaussian
        predicted the dots as well), ``psf_errors`` (each blur model's error on a held-out
        dot capture),
        ``residual_px`` (RMS over the dots, frame 0), ``max_residual_px``,
        ``throughput_dn``, ``gain_p1_p99``, ``dark_mean_dn``, ``dark_rms_dn``, ``dots``,
        ``model_errors`` (the operator's own error per mask frame's mask, ``{}`` without).
    arrays : dict
        ``dots_sensor`` (N, 2) measured centroids; ``residual`` (N, 2) measured - fitted;
        ``distortion`` (N, 2) the fitted distortion; ``gain`` (rows, cols); ``psf`` a list of
        crops, one per region of ``psf_sigma_field_px`` (frame 0's dots nearest to the
        regions' centres), with ``psf_centres`` (row, col); ``psf_kernels`` the measured kernels
        (G_rows, G_cols, k, k), None where the Gaussian was kept; with mask frames that the
        calibration measured, the first's
        ``mask_frame_residual`` (rows, cols): (frame - model) over the model's peak on the
        lit pixels, NaN elsewhere, and its ``mask_frame_error``.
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
    affine = np.stack(dataclasses.replace(geometry, distortion_k1=0.0, distortion_poly=()).dmd_to_sensor(
        dots[:, 0], dots[:, 1], 0.5), axis=1)
    radius = dot_window_radius(dots, geometry.matrix)
    measured = spot_centroids(image, fitted, radius)[0]
    residual = measured - fitted
    ok = np.all(np.isfinite(residual), axis=1)
    r = int(math.ceil(radius))
    rows, cols = image.shape
    A = np.asarray(geometry.matrix)
    field = np.asarray(geometry.psf_sigma_field_px or ((geometry.psf_sigma_px,),))
    crops, centres = [], []
    for gi in range(field.shape[0]):
        for gj in range(field.shape[1]):
            target = np.array([(gi + 0.5) * rows / field.shape[0], (gj + 0.5) * cols / field.shape[1]])
            idx = int(np.nanargmin(np.where(ok, np.linalg.norm(measured - target, axis=1), np.inf)))
            ci, cj = np.round(measured[idx]).astype(int)
            crops.append(image[max(ci - r, 0): ci + r + 1, max(cj - r, 0): cj + r + 1])
            centres.append((float(measured[idx, 0]), float(measured[idx, 1])))
    gain = calibration.gain
    lit = gain != 1
    summary = {
        "magnification_px": calibration.magnification_px,
        "rotation_deg": math.degrees(math.atan2(A[1, 0], A[0, 0])),
        "shear_px_per_frame": list(geometry.shear_per_frame),
        "distortion_model": distortion_model(geometry),
        "distortion_k1": geometry.distortion_k1,
        "psf_sigma_px": geometry.psf_sigma_px,
        "psf_sigma_field_px": field.tolist(),
        "psf_kernel_grid": list(np.shape(geometry.psf_kernels)[:2]),
        "psf_errors": calibration.psf_errors or {},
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
        "model_errors": calibration.model_errors or {},
    }
    arrays = {"dots_sensor": measured[ok], "residual": residual[ok], "distortion": (fitted - affine)[ok],
              "gain": gain, "psf": crops, "psf_centres": centres,
              "psf_kernels": np.asarray(geometry.psf_kernels) if np.size(geometry.psf_kernels) else None}
    frame = manifest.mask_frames[0] if manifest.mask_frames else None
    measured = (calibration.model_errors or {}).get(frame.mask_sha256) if frame else None
    if measured is not None:
        mask, image, _ = mask_frame_image(folder, frame, calibration, manifest)
        model = uniform_image(calibration, mask)
        arrays["mask_frame_residual"] = np.where(lit_pixels(model), (image - model) / np.max(model), np.nan)
        arrays["mask_frame_error"] = measured["median_psf"]
    return summary, arrays
