"""One run: scene -> measurement -> reconstruction -> metrics (and outputs).

``scenes`` provides the video, ``optics_sim`` the coded aperture and the forward model
(the ideal eq. 1 model, or a shot of the rendered bench), ``reconstruct`` the solver.
Every output folder receives the ``config.toml`` that reproduces it.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from physics import ForwardOperator, StreakOperator
from physics._validate import ParameterError
from physics.noise import add_noise

from ..bench.setup import effective_setup
from ..bench.shot import BenchShot
from ..coded_aperture import make_mask
from ..config import config_hash, get_dotted
from ..provenance import software_versions
from ..sensor.model import SATURATION_NOTE
from .config import ReconConfig, RunConfig, SceneConfig


@dataclass(frozen=True)
class Simulation:
    """A measurement and the forward model that explains it; ``shot`` for the bench model."""

    measurement: np.ndarray
    operator: ForwardOperator
    shot: BenchShot | None = None


def load_scene_video(config: SceneConfig, T: int) -> np.ndarray:
    """The ``(T, rows, cols)`` video of a scene configuration."""
    import scenes

    options = dict(config.options) if config.name in scenes.SCENES else {**config.options, "start": config.start}
    try:
        return scenes.load_scene(config.name, size=(config.rows, config.cols), frames=T, seed=config.seed, **options)
    except ParameterError as err:
        if err.name in config.options:
            raise ParameterError(f"scene.options.{err.name}", err.value, err.allowed) from None
        if err.name in ("frames", "start") and config.name not in scenes.SCENES:  # a video shorter than asked
            name, value = ("scene.start", config.start) if config.start else ("mask.T", T)
            raise ParameterError(name, value, err.allowed) from None
        raise


def check_config(config: RunConfig) -> None:
    """Raise a ParameterError for what would fail later, before any computation.

    T against the scene's width (every row of the mask must hold one sample of each
    frame), a video's length against ``scene.start + T`` (from its header) and, for the
    bench model, its derived settings (:func:`~optics_sim.bench.setup.effective_setup`).
    """
    if config.mask.T > config.scene.cols:
        raise ParameterError("mask.T", config.mask.T, f"at most scene.cols = {config.scene.cols}: every row of "
                             "the mask holds one sample of each frame")
    _check_video_length(config)
    if config.model == "bench":
        effective_setup(config.bench_setup, (config.scene.rows, config.scene.cols), config.mask.T, validate_only=True)


def _check_video_length(config: RunConfig) -> None:
    """A video scene's frames against ``scene.start + mask.T``, from its header (none read)."""
    scene = config.scene
    shape = _stored_shape(scene)
    available = None if shape is None else shape[0]
    if available is not None and scene.start + config.mask.T > available:
        name, value = ("scene.start", scene.start) if scene.start else ("mask.T", config.mask.T)
        raise ParameterError(name, value, f"too few frames: {scene.name!r} has {available}, frames {scene.start}.."
                             f"{scene.start + config.mask.T - 1} requested")


def _stored_shape(scene: SceneConfig) -> tuple[int, int, int] | None:
    """``(T, H, W)`` of a video scene as stored (:func:`scenes.video_shape`); None for a procedural one."""
    import scenes

    if scene.name in scenes.SCENES:
        return None
    try:
        path = scenes.data.data_path(scene.name) if scenes.data.is_data_name(scene.name) else scene.name
        return scenes.video_shape(path, variable=scene.options.get("variable"))
    except ParameterError:  # not a video: loading the scene names it with the scenes there are
        return None


def _scene_files(scene: SceneConfig) -> dict[str, str]:
    """SHA-256 of each file the scene read (a video, a dataset's, the photo scene's image), by
    path: the configuration names a file, whose content may change under its name."""
    import scenes

    if scenes.data.is_data_name(scene.name):
        files = [scenes.data.data_path(scene.name)]
    else:
        files = scenes.scene_files(scene.name, scene.options)
    return {str(Path(f).resolve()): scenes.content_fingerprint(f) for f in files}


def simulate(config: RunConfig, video: np.ndarray, mask: np.ndarray, *, log=print) -> Simulation:
    """Measure ``video`` (T, H, W) through coded aperture ``mask`` (H, W) with the configured model."""
    if config.model == "bench":
        from ..bench.shot import take_shot

        shot = take_shot(config.bench_setup, video, mask, seed=config.seed, log=log)
        return Simulation(shot.measurement, shot.operator, shot)
    operator = StreakOperator(mask, config.mask.T)
    clean = operator.forward(video.astype(np.float32))
    noisy = add_noise(clean, config.noise, np.random.default_rng(config.seed))
    return Simulation(noisy, operator)


def run_reconstruction(y: np.ndarray, operator: ForwardOperator, recon: ReconConfig):
    """Run the configured method on ``(y, operator)``."""
    import reconstruct

    return reconstruct.reconstruct(y, operator, recon.method, **recon.options)


def run(config: RunConfig, out_dir: str | Path | None = None, *, overwrite: bool = False,
        export_lab: str | Path | None = None, log=print) -> dict:
    """Run scene -> measurement -> reconstruction -> metrics, writing outputs to ``out_dir``.

    The configuration and ``out_dir`` are checked before anything is computed; the
    outputs are written to a temporary folder that replaces ``out_dir`` when complete
    (:func:`optics_sim.io.output_folder`), so ``out_dir`` holds one whole run or nothing.
    An ``out_dir`` that holds files is refused unless ``overwrite``. ``export_lab`` (bench
    model only) names a folder that receives the shot as a lab's files
    (:func:`optics_sim.lab.export.export_lab`), under the same rules.

    Returns
    -------
    dict
        The metrics (also written to ``metrics.json``): ``psnr_db``, ``ssim``,
        ``psnr_per_frame``, ``ssim_per_frame``, ``still`` (the scores of a still photograph
        of the scene, :func:`reconstruct.metrics.still_metrics`), ``seconds`` per stage,
        ``config_hash``, ``scene_files`` (the SHA-256 of each file the scene read, by path)
        and ``versions`` (:func:`~optics_sim.provenance.software_versions`).
    """
    import reconstruct

    from .. import io

    check_config(config)
    if out_dir is not None:
        io.check_output_folder(out_dir, overwrite=overwrite)
    if export_lab is not None:
        if config.model != "bench":
            raise ParameterError("export_lab", str(export_lab), "only with model = 'bench' (a lab has a bench)")
        io.check_apart(export_lab, {"--out": out_dir}, name="export_lab")
        if out_dir is not None:
            io.check_apart(out_dir, {"--export-lab": export_lab})
        io.check_output_folder(export_lab, overwrite=overwrite, name="export_lab")
    default = RunConfig()
    for name, why in config.unused_settings().items():
        if get_dotted(config, name) != get_dotted(default, name):
            log(f"{name} = {get_dotted(config, name)!r} is not used: {why}")
    seconds = {}
    tic = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:  # the loader's (a dark 12-bit video): in the log
        warnings.simplefilter("always")
        video = load_scene_video(config.scene, config.mask.T)
    for warning in caught:
        if issubclass(warning.category, UserWarning):  # the loader's; a library's deprecation goes on
            log(f"scene {config.scene.name!r}: {warning.message}")
        else:
            warnings.warn_explicit(warning.message, warning.category, warning.filename, warning.lineno)
    seconds["scene"] = time.perf_counter() - tic
    log(f"scene {config.scene.name!r}: {video.shape[0]} frames of {video.shape[1]}x{video.shape[2]}")
    stored = _stored_shape(config.scene)
    if stored is not None:
        import scenes

        log(f"scene {config.scene.name!r}: stored as {stored[0]} frames of {stored[1]}x{stored[2]}; "
            f"{scenes.describe_fit(stored[1:], video.shape[1:])}")
        # the last axis shortest of a square-ish frame, or far narrower than both (20, 33, 5):
        # frames of 33 x 5 px are rarer than 5 frames of 20 x 33
        narrow = stored[2] < stored[1] <= stored[0] or stored[2] < min(stored[0], stored[1] / 2)
        if str(config.scene.name).lower().endswith(".npy") and narrow:
            log(f"scene {config.scene.name!r}: its last axis is the shortest: was an (H, W, T) array saved as a "
                ".npy, which is read as (T, H, W)?")
    if video.min() == video.max():
        log(f"scene {config.scene.name!r}: every pixel of its {video.shape[0]} frames holds {float(video.min()):.3g}, "
            "so its scores measure nothing (a video file's array is read as (T, H, W))")

    tic = time.perf_counter()
    aperture = make_mask(config.mask, video.shape[1:])
    seconds["mask"] = time.perf_counter() - tic

    tic = time.perf_counter()
    sim = simulate(config, video, aperture.mask, log=log)
    seconds["measurement"] = time.perf_counter() - tic
    if sim.shot is not None:
        seconds.update({f"measurement.{k}": v for k, v in sim.shot.seconds.items()})
    if export_lab is not None:
        from ..lab.export import export_lab as write_lab

        tic = time.perf_counter()
        with io.output_folder(export_lab, overwrite=overwrite, name="export_lab") as folder:
            write_lab(folder, sim.shot, aperture.mask, seed=config.seed)
        seconds["export_lab"] = time.perf_counter() - tic
        log(f"lab files written to {export_lab}")
    log(f"measurement ({config.model} model): {sim.measurement.shape[0]}x{sim.measurement.shape[1]}")

    tic = time.perf_counter()
    result = run_reconstruction(sim.measurement, sim.operator, config.recon)
    seconds["reconstruction"] = time.perf_counter() - tic
    metrics = reconstruct.video_metrics(video, result.video)
    log(f"reconstruction ({config.recon.method}): PSNR {metrics['psnr_db']:.2f} dB, SSIM {metrics['ssim']:.3f}")
    metrics["still"] = reconstruct.still_metrics(video)
    below = [f"{label} {metrics[key]:.{digits}f} against {metrics['still'][key]:.{digits}f}"
             for key, label, digits in (("psnr_db", "PSNR", 2), ("ssim", "SSIM", 3))
             if metrics[key] < metrics["still"][key]]
    if below:
        log(f"the reconstruction scores below a still photograph of the scene (its time mean) in "
            f"{' and '.join(below)}")
    if config.recon.holdout > 0:
        from reconstruct.holdout import holdout_error

        tic = time.perf_counter()
        held = holdout_error(sim.measurement, sim.operator, config.recon.method, fraction=config.recon.holdout,
                             seed=config.seed, **config.recon.options)
        seconds["holdout"] = time.perf_counter() - tic
        metrics.update({"holdout_rmse": held["holdout_rmse"], "holdout_pixels": held["holdout_pixels"]})
        log(f"held-out error ({config.recon.holdout:.0%} of the pixels): {held['holdout_rmse']:.4g}")

    metrics.update(
        {
            "seconds": seconds,
            "config_hash": config_hash(config),
            "scene_files": _scene_files(config.scene),
            "versions": software_versions(),
            "method_info": result.info,
            "mask": aperture.info,
        }
    )
    if sim.shot is not None:
        cal = sim.shot.calibration
        metrics["calibration"] = {
            "magnification_px": float(cal.magnification_px),
            "shear_px_per_frame": float(cal.geometry.shear_per_frame[1]),
            "residual_px": float(cal.residual_px),
            "psf_sigma_px": float(cal.geometry.psf_sigma_px),
            "model_error": float(sim.shot.operator.model_error),
        }
        metrics["render_noise"] = dict(sim.shot.render_noise)
        setup = sim.shot.setup
        frame = sim.shot.frame
        saturated = float(np.mean((frame.electrons >= setup.sensor.full_well_e) | (frame.dn >= setup.sensor.dn_max)))
        # led_scale: the shot's LED power over the configured one (camera.signal_e sets it), which
        # the render's steps (at the configured power) and the raw frame differ by
        # dark pixels clipped at 0 DN: a black level too low for the read noise (a fixed offset_dn at 16 bits)
        black = float(np.mean(frame.dn <= 0))
        metrics["exposure"] = {"led_scale": float(sim.shot.led_scale), "saturated_fraction": saturated,
                               "black_clipped_fraction": black}
        # what the bench derived from other settings (None in the configuration, so a study's
        # table would otherwise not hold the sweep or the ROI it ran)
        bench = setup.bench
        metrics["derived"] = {
            "bench.galvo.span_rad": float(bench.galvo.span_rad),
            "bench.galvo.duration_s": float(bench.galvo.duration_s),
            "bench.galvo.start_s": float(bench.galvo.start_s),
            "bench.roi_rows": int(bench.roi_rows), "bench.roi_cols": int(bench.roi_cols),
            "bench.sensor_pitch_um": float(bench.sensor_pitch_um), "bench.dmd.rows": int(bench.dmd.rows),
            "bench.dmd.cols": int(bench.dmd.cols), "exposure.n_frames": int(setup.exposure.n_frames),
        }
        if saturated > SATURATION_NOTE:
            log(f"sensor: {saturated:.1%} of the pixels at the full well or the ADC's top "
                f"(lower camera.signal_e or sensor.offset_dn / the gain)")
        if black > SATURATION_NOTE:
            noise_dn = max(setup.sensor.read_noise_e * setup.sensor.system_gain_dn_per_e, 0.5)
            log(f"sensor: {black:.1%} of the pixels at 0 DN, their noise clipped: sensor.offset_dn = "
                f"{setup.sensor.offset_dn:g} DN at adc_bits = {setup.sensor.adc_bits} is too low for a read noise "
                f"of {noise_dn:.3g} DN (raise it to {math.ceil(3 * noise_dn)} DN or more)")
        if setup.render.engine != "light_trace" and not setup.render.emissive_dmd:
            from ..optics.tracer import cached_tracer
            from ..render.stray import stray_light

            # The illumination's stray paths into the relay (off-state beam, window reflection).
            fractions = stray_light(setup.bench, setup.render, cached_tracer(setup.bench))
            metrics["stray_light"] = {k: float(v) for k, v in fractions.items()}
    if out_dir is not None:
        from .outputs import write_run_outputs

        tic = time.perf_counter()
        with io.output_folder(out_dir, overwrite=overwrite) as folder:
            write_run_outputs(folder, config, video, aperture, sim.measurement, sim.shot, result.video, metrics)
            seconds["outputs"] = time.perf_counter() - tic
            io.write_json(folder / "metrics.json", metrics)
        log(f"outputs written to {out_dir}")
    return metrics
