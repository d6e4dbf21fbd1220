"""The command-line tasks besides a run: mask, optics report, render, reconstruct a saved measurement."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from physics import StreakOperator
from physics._validate import ParameterError

from .. import io
from ..bench.setup import BenchSetup, effective_setup, field_psf_for
from ..coded_aperture import MaskConfig, load_mask, make_mask
from ..config import config_hash, dump_toml, load_toml, to_dict
from ..provenance import software_versions
from .config import ReconConfig, RunConfig
from .outputs import write_config, write_mask, write_reconstruction
from .pipeline import check_config, load_scene_video, run_reconstruction


def mask_command(mask_config: MaskConfig, size: tuple[int, int], out_dir: Path, *, overwrite: bool = False) -> dict:
    """Build a coded aperture and write it with its coverage map and description."""
    if size[1] < mask_config.T:
        raise ParameterError("size", tuple(size), f"at least T = {mask_config.T} columns: the coverage map counts "
                             "the samples each sensor pixel receives over the whole sweep")
    io.check_output_folder(out_dir, overwrite=overwrite)
    aperture = make_mask(mask_config, size)
    with io.output_folder(out_dir, overwrite=overwrite) as folder:
        return write_mask(folder, aperture.mask, mask_config, aperture.info)


def _bench_setup(config: RunConfig) -> BenchSetup:
    return effective_setup(config.bench_setup, (config.scene.rows, config.scene.cols), config.mask.T)


def optics_command(config: RunConfig, out_dir: Path, *, overwrite: bool = False) -> dict:
    """Write the lens report of the bench that ``config`` sets up (its DMD region is the scene's):
    ``config.toml``, ``optics.json`` and its figures, ``dmd.json`` (lattice, coverage, grating share into the
    relay, :func:`~optics_sim.optics.grating.dmd_report`; ``throughput``, the optical efficiency
    beyond the render's geometry, :func:`~optics_sim.render.throughput.throughput`), ``psf.json``."""
    import dataclasses
    import math

    from ..optics.grating import dmd_report
    from ..optics.report import write_optics_report
    from ..optics.tracer import cached_tracer
    from ..render.scene import led_azimuth_rad, led_points, raster_coverage
    from ..render.throughput import throughput

    setup = _bench_setup(config)
    with io.output_folder(out_dir, overwrite=overwrite) as folder:
        write_config(folder, config)  # the LED and the mirrors' reflectance ([render]) enter dmd.json
        summary = write_optics_report(setup.bench, folder)
        io.write_text(folder / "bench_effective.toml", dump_toml(setup.bench))
        # The DMD as a grating under the LED (5 x 5 points of its rectangle, towards the DMD centre).
        led = led_points(setup.bench, config.render, 5)
        mirrors = setup.bench.dmd.native()
        dmd = dmd_report(setup.bench.dmd, setup.bench.design_wavelength_nm,
                         -led / np.linalg.norm(led, axis=1, keepdims=True), led_azimuth_rad(mirrors.layout),
                         math.tan(math.asin(summary["working_na_object"])))
        passed = throughput(setup.bench, config.render, cached_tracer(setup.bench))
        dmd["throughput"] = {**dataclasses.asdict(passed), "total": passed.total}
        dmd["coverage_rendered"] = raster_coverage(mirrors)
        io.write_json(folder / "dmd.json", dmd)
        psf = {k: summary[k] for k in ("central_pixel_energy", "airy_zero_um", "strehl", "wavefront_rms_waves",
                                       "working_na_image")}
        io.write_json(folder / "psf.json", {"wavelength_nm": setup.bench.design_wavelength_nm, **psf})
    return {**summary, "dmd": dmd}


def render_command(config: RunConfig, out_dir: Path, *, overwrite: bool = False, log=print) -> None:
    """Render the per-time-step sensor images of the configured scene and mask (no sensor)."""
    from ..bench.camera import BenchCamera
    from ..render.outputs import write_steps

    if config.model != "bench":
        raise ParameterError("model", config.model, "'bench': render renders the bench's optics, which the ideal "
                             "model does not have")
    check_config(config)
    setup = _bench_setup(config)
    io.check_output_folder(out_dir, overwrite=overwrite)
    video = load_scene_video(config.scene, config.mask.T)
    aperture = make_mask(config.mask, video.shape[1:])
    camera = BenchCamera(setup)
    tic = time.perf_counter()
    result, _ = camera.render_shot(video, aperture.mask)
    log(
        f"rendered {len(result.images)} steps of {result.images.shape[1]}x{result.images.shape[2]} in "
        f"{time.perf_counter() - tic:.1f} s"
    )
    with io.output_folder(out_dir, overwrite=overwrite) as folder:
        write_config(folder, config)
        write_steps(folder, result, extra_header={"config_hash": config_hash(config), "T": config.mask.T})
        io.write_text(folder / "bench_effective.toml", dump_toml(setup))
    log(f"per-step images written to {out_dir}")


def load_measurement(path: str | Path) -> np.ndarray:
    """Read a measurement written by ``run`` (EXR, NPY, 16-bit PNG) or a user's own file, as float32 (H, W')."""
    path = Path(path)
    if not path.is_file():
        raise ParameterError("measurement", str(path), "no such file")
    suffix = path.suffix.lower()
    if suffix not in (".exr", ".npy", ".png", ".tif", ".tiff"):
        raise ParameterError("measurement", str(path), "expected an .exr, .npy, .png or .tif file")
    if suffix == ".exr":
        channels, _ = io.read_exr(path, name="measurement")
        if not channels:
            raise ParameterError("measurement", str(path), "an EXR file with at least one channel")
        y = channels.get("Y", next(iter(channels.values())))
    else:
        y = io.read_array("measurement", path)
        if y.dtype.kind in "ui" and suffix != ".npy":
            # a run's PNG records its full scale; another image is taken as [0, 1]
            scale = float(io.png_text(path).get("full_scale", 1.0)) if suffix == ".png" else 1.0
            y = y.astype(np.float32) / np.iinfo(y.dtype).max * scale
    y = np.asarray(y, dtype=np.float32)
    if y.ndim == 3 and y.shape[-1] in (3, 4):
        y = y[..., :3].mean(-1)
    if y.ndim != 2:
        raise ParameterError("measurement", str(path), f"expected a 2-D image, got shape {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ParameterError("measurement", str(path), "contains NaN or Inf values")
    return y


def reconstruct_command(
    measurement: Path,
    mask_path: Path | None,
    out_dir: Path,
    *,
    T: int | None = None,
    recon: ReconConfig,
    truth: Path | None = None,
    calibration: Path | None = None,
    dark: list[Path] | None = None,
    field_psf: bool | None = None,
    overwrite: bool = False,
    log=print,
) -> dict:
    """Reconstruct a saved measurement; with a ground truth, also score it.

    Without ``calibration``: an ideal-model (eq. 1) measurement. With a bench run's own
    ``calibration.npz`` (a simulated calibration): the run's ``measurement`` (scene units),
    explained by the calibrated sensor-grid operator at the run's density, so
    that other methods can be tried on one shot without rendering it again. With a lab
    calibration (``optics-sim calibrate``): ``measurement`` is the raw camera frame, dark-corrected
    (the calibration's dark frames, or ``dark``), scaled by the calibrated throughput and
    explained by the calibrated sensor-grid operator; T, the mask and the LED power
    recorded for it in its folder's ``lab.toml`` are used, and contradictions refused
    (``mask_path`` None: the mask that ``lab.toml`` records for the frame); the
    operator's own error measured on a mask frame of that mask, if any, enters the damping
    (``metrics.json``: ``model_error``);
    ``field_psf`` blurs with the calibrated blur across the field, or not; None: as the
    method asks (``CameraConfig.field_psf``).
    """
    import reconstruct

    io.check_apart(out_dir, {"measurement": measurement, "mask": mask_path, "calibration": calibration,
                             "dark": dark, "truth": truth})
    io.check_output_folder(out_dir, overwrite=overwrite)
    if not Path(measurement).is_file():
        raise ParameterError("measurement", str(measurement), "no such file")
    if mask_path is None:
        mask_path = _recorded_mask(Path(measurement), calibration)
    mask = load_mask(mask_path)
    H, W = mask.shape
    lab_toml, power = None, 1.0
    if calibration is not None:
        from ..bench.calibration import load_calibration
        from ..lab.calibrate import check_shot, lab_measurement

        cal = load_calibration(calibration)
        T, power, lab_toml = check_shot(measurement, mask, cal, T, log=log)
        if cal.camera is None:
            if dark:
                raise ParameterError("dark", [str(d) for d in dark], "only with a lab calibration: a run's "
                                     "measurement is dark-corrected")
            y = _run_measurement(Path(measurement), cal)
        else:
            y = lab_measurement(measurement, cal, dark=dark, led_relative_power=power, log=log)
        field_psf = field_psf_for(field_psf, recon.method)
        operator = cal.operator(mask, field_psf=field_psf)
        if operator.model_error:
            log(f"the operator's own error, measured on the mask frame: {operator.model_error:.2%} of the signal")
    else:
        if dark:
            raise ParameterError("dark", [str(d) for d in dark], "only with a calibration (--calibration)")
        if field_psf:
            raise ParameterError("field_psf", True, "only with a calibration (--calibration)")
        field_psf = False
        y = load_measurement(measurement)
        if y.shape[0] != H or y.shape[1] < W:
            raise ParameterError("mask", str(mask_path), f"shape {mask.shape} does not match the measurement "
                                 f"{y.shape}")
        inferred = y.shape[1] - W + 1
        if T is None:
            T = inferred
        elif T != inferred:
            raise ParameterError("T", T, f"the measurement ({y.shape}) and the mask ({mask.shape}) imply "
                                 f"T = {inferred}")
        operator = StreakOperator(mask, T)
    video = None if truth is None else _truth_video(Path(truth), (H, W), T)
    tic = time.perf_counter()
    result = run_reconstruction(y, operator, recon)
    seconds = {"reconstruction": time.perf_counter() - tic}
    header = {"T": T, "method": recon.method, "source": str(measurement)}
    # every input by path and content, the method's options: what reproduces it
    inputs = {"measurement": measurement, "mask": mask_path, "calibration": calibration, "truth": truth,
              "lab_toml": lab_toml}
    inputs = {k: _file_record(v) for k, v in inputs.items() if v is not None}
    if dark:
        inputs["dark"] = [_file_record(d) for d in dark]
    summary = {"T": T, "method": recon.method, "recon": to_dict(recon), "field_psf": field_psf, "inputs": inputs,
               "versions": software_versions(), "seconds": seconds, "method_info": result.info}
    if calibration is not None:
        header["calibration"] = str(calibration)
        summary["model_error"] = operator.model_error
        summary["led_relative_power"] = power  # lab.toml's record of the shot (1 without one)
    with io.output_folder(out_dir, overwrite=overwrite) as folder:
        write_reconstruction(folder, result.video, header)
        if video is not None:
            from ..figures import comparison_figure

            summary.update(reconstruct.video_metrics(video, result.video))
            summary["still"] = reconstruct.still_metrics(video)
            comparison_figure(
                folder / "comparison.png",
                video,
                result.video,
                summary["psnr_per_frame"],
                title=f"{recon.method}: PSNR {summary['psnr_db']:.2f} dB, SSIM {summary['ssim']:.3f}",
            )
            log(f"PSNR {summary['psnr_db']:.2f} dB, SSIM {summary['ssim']:.3f}")
        io.write_json(folder / "metrics.json", summary)
    log(f"reconstruction written to {out_dir}")
    return summary


def _file_record(path) -> dict:
    """A file's absolute path and SHA-256 (a dataset video by its name and pinned hash)."""
    import scenes

    if scenes.data.is_data_name(str(path)):
        path = scenes.data.data_path(str(path))
    path = Path(path).resolve()
    return {"path": str(path), "sha256": scenes.content_fingerprint(path)}


def _truth_video(path: Path, size: tuple[int, int], T: int) -> np.ndarray:
    """The ground truth to score against: a video file or dataset video (``cacti:drop40``), or a run's
    ``config.toml`` (its scene, as the run loaded it)."""
    if path.suffix.lower() != ".toml":
        import scenes

        # at its own size: a truth cropped and resized to the mask's scores another video
        name = str(path)
        video = scenes.load_scene(name, frames=T) if scenes.data.is_data_name(name) else scenes.load_video(path,
                                                                                                         frames=T)
        if video.shape[1:] != tuple(size):
            raise ParameterError("truth", str(path), f"a video of {size[0]} x {size[1]} frames (the mask's shape), "
                                 f"not {video.shape[1]} x {video.shape[2]}; a run's config.toml gives its scene as "
                                 "the run loaded it")
        return video
    if not path.is_file():
        raise ParameterError("truth", str(path), "no such file")
    config = load_toml(RunConfig, path)
    if (config.scene.rows, config.scene.cols, config.mask.T) != (*size, T):
        raise ParameterError("truth", str(path), f"a run of {size[0]} x {size[1]} x {T} (the mask's shape and T), "
                             f"not {config.scene.rows} x {config.scene.cols} x {config.mask.T}")
    return load_scene_video(config.scene, T)


def _run_measurement(path: Path, calibration) -> np.ndarray:
    """A bench run's own measurement (scene units, dark- and flat-corrected), for the run's simulated calibration."""
    raw = path.suffix.lower() in (".png", ".tif", ".tiff") and "full_scale" not in io.png_text(path)
    if raw or (path.suffix.lower() == ".exr" and "dn" in io.read_exr(path, name="measurement")[0]):
        raise ParameterError("measurement", str(path), "a run's measurement (measurement.exr, .npy or .png) with a "
                             "run's calibration; a raw frame needs a lab calibration (optics-sim calibrate)")
    y = load_measurement(path)
    if y.shape != tuple(calibration.sensor_shape):
        rows, cols = calibration.sensor_shape
        raise ParameterError("measurement", str(path), f"the calibration's {rows} x {cols} sensor pixels, got "
                             f"{y.shape[0]} x {y.shape[1]}")
    return y


def _recorded_mask(raw: Path, calibration: Path | None) -> Path:
    """The mask file that the ``lab.toml`` beside a raw lab frame records for it."""
    if calibration is None:
        raise ParameterError("mask", None, "a mask file (--mask); only a raw lab frame reconstructed with "
                             "--calibration can take the one its lab.toml records")
    from ..lab.calibrate import SHOT_SEARCH_DEPTH, shot_record

    folder, _, shot = shot_record(raw) or (None, None, None)
    if shot is None:
        raise ParameterError("mask", None, f"a mask file (--mask): no lab.toml in {raw.name}'s folder or the "
                             f"{SHOT_SEARCH_DEPTH} above lists it as a shot")
    return folder / shot.mask


def calibrate_command(lab_dir: Path, out_dir: Path, *, distortion: str = "auto", overwrite: bool = False,
                      log=print) -> dict:
    """Calibrate from a lab folder: ``calibration.npz``, ``calibration.json`` and ``calibration_report.png``
    (``distortion`` as :func:`~optics_sim.bench.calibration.calibrate`'s)."""
    from ..bench.calibration import save_calibration
    from ..figures import calibration_figure
    from ..lab.calibrate import calibrate_lab
    from ..lab.report import calibration_report

    io.check_apart(out_dir, {"lab folder": lab_dir})
    io.check_output_folder(out_dir, overwrite=overwrite)
    calibration = calibrate_lab(lab_dir, distortion=distortion, log=log)
    summary, arrays = calibration_report(lab_dir, calibration)
    with io.output_folder(out_dir, overwrite=overwrite) as folder:
        save_calibration(folder / "calibration.npz", calibration)
        io.write_json(folder / "calibration.json", {**summary, "source": str(lab_dir)})
        calibration_figure(folder / "calibration_report.png", summary, arrays)
    log(f"calibration: {summary['magnification_px']:.4f} sensor px per DMD px, sweep "
        f"{summary['shear_px_per_frame'][1]:.4f} px/frame, residual {summary['residual_px']:.3f} px "
        f"({summary['dots']} dots) -> {out_dir}")
    for sha, error in summary["model_errors"].items():
        log(f"the operator's own error on the mask frame of mask {sha[:12]}...: {error['median_psf']:.2%} "
            f"({error['field_psf']:.2%} with the blur across the field)")
    return summary
