"""The one module that composes the layers: scene -> measurement -> reconstruction -> outputs.

``scenes`` provides the video, ``optics_sim`` the coded aperture and the forward model
(the ideal eq. 1 model, or the rendered bench), ``reconstruct`` the solver. Every
output folder receives the ``config.toml`` that reproduces it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from . import io
from ._validate import ParameterError, check_choice, check_int
from .bench_model import CameraConfig
from .coded_aperture import MaskConfig, coverage_map, make_mask, sampling_statistics
from .config import config_hash, dump_toml, to_dict
from .exposure import ExposureConfig
from .noise import NoiseConfig, add_noise
from .optics.bench import BenchConfig
from .render.render import RenderConfig
from .sensor import SensorConfig
from .streak import StreakOperator

MODELS = ("ideal", "bench")


@dataclass(frozen=True)
class SceneConfig:
    """The dynamic scene: a procedural scene name (see ``scenes.list_scenes()``) or a video path.

    Attributes
    ----------
    name : str
    rows, cols : int
        Size of the DMD pattern region in DMD pixels.
    start : int
        First frame taken from a video file (procedural scenes ignore it).
    seed : int
        Seed of a procedural scene.
    """

    name: str = "fan"
    rows: int = 256
    cols: int = 256
    start: int = 0
    seed: int = 0

    def __post_init__(self):
        check_int("scene.rows", self.rows, low=2)
        check_int("scene.cols", self.cols, low=2)
        check_int("scene.start", self.start, low=0)
        check_int("scene.seed", self.seed, low=0)


@dataclass(frozen=True)
class ReconConfig:
    """Reconstruction method and its options (passed as keyword arguments)."""

    method: str = "nni"
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class RunConfig:
    """Everything one run depends on; saved as ``config.toml`` with its outputs.

    Attributes
    ----------
    scene : SceneConfig
    mask : MaskConfig
        The coded aperture; ``mask.T`` is the number of frames.
    model : {'bench', 'ideal'}
        Forward model: ``bench`` renders the physical bench (Mitsuba: LED, DMD, real
        relay lenses, galvo sweep) and takes a raw frame with the sensor model, then
        calibrates; ``ideal`` is the discrete eq. 1 model.
    noise : NoiseConfig
        Ideal-model noise (the bench's noise is the sensor's).
    recon : ReconConfig
    seed : int
        Seed of the measurement noise.
    bench, render, exposure, sensor, camera
        The bench model's optics, rendering, timing, camera sensor and shot settings
        (see :mod:`optics_sim.bench_model` for the values it derives from the scene).
    """

    scene: SceneConfig = field(default_factory=SceneConfig)
    mask: MaskConfig = field(default_factory=MaskConfig)
    model: Literal["bench", "ideal"] = "bench"
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    recon: ReconConfig = field(default_factory=ReconConfig)
    seed: int = 0
    bench: BenchConfig = field(default_factory=BenchConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    exposure: ExposureConfig = field(default_factory=ExposureConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)

    def __post_init__(self):
        check_choice("model", self.model, MODELS)
        check_int("seed", self.seed, low=0)


@dataclass
class Simulation:
    """A measurement, the forward model that explains it, and what the bench model produced on the way."""

    measurement: np.ndarray
    operator: object
    extras: dict = field(default_factory=dict)


def load_scene_video(config: SceneConfig, T: int) -> np.ndarray:
    """The ``(T, rows, cols)`` video of a scene configuration."""
    import scenes

    options = {} if config.name in scenes.SCENES else {"start": config.start}
    return scenes.load_scene(config.name, size=(config.rows, config.cols), frames=T, seed=config.seed, **options)


def simulate(config: RunConfig, video: np.ndarray, mask: np.ndarray, *, log=print) -> Simulation:
    """Measure ``video`` (T, H, W) through coded aperture ``mask`` (H, W) with the configured model."""
    if config.model == "bench":
        from .bench_model import BenchSetup, simulate_bench

        setup = BenchSetup(config.bench, config.render, config.exposure, config.sensor, config.camera)
        shot = simulate_bench(setup, video, mask, seed=config.seed, log=log)
        return Simulation(shot.pop("measurement"), shot.pop("operator"), shot)
    operator = StreakOperator(mask, config.mask.T)
    clean = operator.forward(video.astype(np.float32))
    noisy = add_noise(clean, config.noise, np.random.default_rng(config.seed))
    return Simulation(noisy, operator)


def run_reconstruction(y: np.ndarray, operator, recon: ReconConfig):
    """Run the configured method on ``(y, operator)``."""
    import reconstruct

    return reconstruct.reconstruct(y, operator, recon.method, **recon.options)


def run(config: RunConfig, out_dir: str | Path | None = None, *, log=print) -> dict:
    """Run scene -> measurement -> reconstruction -> metrics, writing outputs to ``out_dir``.

    Returns
    -------
    dict
        The metrics (also written to ``metrics.json``): ``psnr_db``, ``ssim``,
        ``psnr_per_frame``, ``ssim_per_frame``, ``seconds`` per stage, ``config_hash``.
    """
    import reconstruct

    seconds = {}
    tic = time.perf_counter()
    video = load_scene_video(config.scene, config.mask.T)
    seconds["scene"] = time.perf_counter() - tic
    log(f"scene {config.scene.name!r}: {video.shape[0]} frames of {video.shape[1]}x{video.shape[2]}")

    tic = time.perf_counter()
    aperture = make_mask(config.mask, video.shape[1:])
    seconds["mask"] = time.perf_counter() - tic

    tic = time.perf_counter()
    sim = simulate(config, video, aperture.mask, log=log)
    seconds["measurement"] = time.perf_counter() - tic
    seconds.update({f"measurement.{k}": v for k, v in sim.extras.get("seconds", {}).items()})
    log(f"measurement ({config.model} model): {sim.measurement.shape[0]}x{sim.measurement.shape[1]}")

    tic = time.perf_counter()
    result = run_reconstruction(sim.measurement, sim.operator, config.recon)
    seconds["reconstruction"] = time.perf_counter() - tic
    metrics = reconstruct.video_metrics(video, result.video)
    log(f"reconstruction ({config.recon.method}): PSNR {metrics['psnr_db']:.2f} dB, SSIM {metrics['ssim']:.3f}")

    metrics.update(
        {
            "seconds": seconds,
            "config_hash": config_hash(config),
            "method_info": result.info,
            "mask": aperture.info,
        }
    )
    if "calibration" in sim.extras:
        cal = sim.extras["calibration"]
        metrics["calibration"] = {
            "magnification_px": float(cal.magnification_px),
            "shear_px_per_frame": float(cal.geometry.shear_per_frame[1]),
            "residual_px": float(cal.residual_px),
            "psf_sigma_px": float(cal.geometry.psf_sigma_px),
        }
    if out_dir is not None:
        tic = time.perf_counter()
        write_run_outputs(Path(out_dir), config, video, aperture, sim, result.video, metrics)
        seconds["outputs"] = time.perf_counter() - tic
        io.write_json(Path(out_dir) / "metrics.json", metrics)
        log(f"outputs written to {out_dir}")
    return metrics


def write_config(out_dir: Path, config) -> None:
    """Write ``config.toml`` (and its hash as a comment) into ``out_dir``."""
    io.write_text(out_dir / "config.toml", f"# config_hash = {config_hash(config)}\n" + dump_toml(config))


def write_reconstruction(out_dir: Path, video: np.ndarray, header: dict) -> None:
    """The reconstruction as one EXR (a channel ``frame000`` ... per frame) and a GIF preview."""
    channels = {f"frame{k:03d}": frame for k, frame in enumerate(video)}
    io.write_exr(out_dir / "reconstruction.exr", channels, header)
    io.write_gif(out_dir / "reconstruction.gif", np.clip(video, 0, 1))


def write_measurement(out_dir: Path, y: np.ndarray, header: dict) -> None:
    """The measurement as float EXR, NPY, and a 16-bit PNG scaled to its maximum."""
    peak = float(np.max(y, initial=0.0))
    io.write_exr(out_dir / "measurement.exr", y, {**header, "png_full_scale": peak})
    io.write_npy(out_dir / "measurement.npy", y)
    io.write_png(out_dir / "measurement.png", io.to_uint16(np.clip(y, 0, None), scale=peak if peak > 0 else 1.0))


def write_run_outputs(out_dir: Path, config: RunConfig, video, aperture, sim: Simulation, estimate, metrics) -> None:
    from .figures import comparison_figure, image_figure

    out_dir.mkdir(parents=True, exist_ok=True)
    header = {"config_hash": config_hash(config), "T": config.mask.T, "model": config.model}
    write_config(out_dir, config)
    write_mask(out_dir, aperture.mask, config.mask, aperture.info)
    write_measurement(out_dir, sim.measurement, header)
    if "frame" in sim.extras:
        write_bench_outputs(out_dir, sim.extras, header)
    write_reconstruction(out_dir, estimate, {**header, "method": config.recon.method})
    image_figure(
        out_dir / "measurement_preview.png",
        sim.measurement,
        title=f"COSUP measurement, T = {config.mask.T}, {config.mask.kind} mask",
    )
    comparison_figure(
        out_dir / "comparison.png",
        video,
        estimate,
        metrics["psnr_per_frame"],
        title=f"{config.scene.name}: {config.recon.method}, {config.mask.kind}, "
        f"PSNR {metrics['psnr_db']:.2f} dB, SSIM {metrics['ssim']:.3f}",
    )


def write_bench_outputs(out_dir: Path, extras: dict, header: dict) -> None:
    """The bench shot's per-step irradiance EXRs, the raw camera frame, the calibration and effective setup."""
    from .calibration import save_calibration
    from .render.outputs import write_steps
    from .sensor import write_frame_exr, write_raw16

    write_steps(out_dir / "steps", extras["render"], extra_header=header)
    setup = extras["setup"]
    write_raw16(out_dir / "raw.png", extras["frame"], setup.sensor)
    write_frame_exr(out_dir / "raw.exr", extras["frame"], setup.sensor, extra=header)
    save_calibration(out_dir / "calibration.npz", extras["calibration"])
    io.write_text(out_dir / "bench_effective.toml", dump_toml(setup))


def write_mask(out_dir: Path, mask: np.ndarray, mask_config: MaskConfig, info: dict) -> dict:
    """Write the mask (PNG, NPY), its coverage map (PNG) and ``mask.json``."""
    from .figures import image_figure

    out_dir.mkdir(parents=True, exist_ok=True)
    io.write_npy(out_dir / "mask.npy", mask.astype(np.float32))
    io.write_png(out_dir / "mask.png", (mask > 0).astype(np.uint8) * 255)
    coverage = coverage_map(mask, mask_config.T)
    image_figure(
        out_dir / "coverage.png",
        coverage,
        cmap="viridis",
        colorbar=True,
        title=f"samples per sensor pixel ({mask_config.kind}, T = {mask_config.T})",
    )
    description = {**to_dict(mask_config), **info, **sampling_statistics(mask, mask_config.T)}
    io.write_json(out_dir / "mask.json", description)
    return description


def mask_command(mask_config: MaskConfig, size: tuple[int, int], out_dir: Path) -> dict:
    """Build a coded aperture and write it with its coverage map and description."""
    aperture = make_mask(mask_config, size)
    return write_mask(Path(out_dir), aperture.mask, mask_config, aperture.info)


def _bench_setup(config: RunConfig):
    from .bench_model import BenchSetup, effective_setup

    setup = BenchSetup(config.bench, config.render, config.exposure, config.sensor, config.camera)
    return effective_setup(setup, (config.scene.rows, config.scene.cols), config.mask.T)


def optics_command(config: RunConfig, out_dir: Path) -> dict:
    """Write the lens report of the bench that ``config`` sets up (its DMD region is the scene's)."""
    from .optics.report import write_optics_report

    setup = _bench_setup(config)
    summary = write_optics_report(setup.bench, out_dir)
    io.write_text(Path(out_dir) / "bench_effective.toml", dump_toml(setup.bench))
    return summary


def render_command(config: RunConfig, out_dir: Path, *, log=print) -> None:
    """Render the per-time-step sensor images of the configured scene and mask (no sensor)."""
    from .bench_model import BenchCamera
    from .render.outputs import write_steps

    video = load_scene_video(config.scene, config.mask.T)
    aperture = make_mask(config.mask, video.shape[1:])
    setup = _bench_setup(config)
    camera = BenchCamera(setup)
    tic = time.perf_counter()
    result, _ = camera.render_shot(video, aperture.mask)
    log(
        f"rendered {len(result.images)} steps of {result.images.shape[1]}x{result.images.shape[2]} in "
        f"{time.perf_counter() - tic:.1f} s"
    )
    out_dir = Path(out_dir)
    write_config(out_dir, config)
    write_steps(out_dir, result, extra_header={"config_hash": config_hash(config), "T": config.mask.T})
    io.write_text(out_dir / "bench_effective.toml", dump_toml(setup))
    log(f"per-step images written to {out_dir}")


def load_measurement(path: str | Path) -> np.ndarray:
    """Read a measurement written by ``run`` (EXR, NPY, 16-bit PNG) or a user's own file, as float32 (H, W')."""
    path = Path(path)
    if not path.is_file():
        raise ParameterError("measurement", str(path), "no such file")
    suffix = path.suffix.lower()
    if suffix == ".exr":
        channels, _ = io.read_exr(path)
        y = channels.get("Y", next(iter(channels.values())))
    elif suffix == ".npy":
        y = np.load(path)
    elif suffix in (".png", ".tif", ".tiff"):
        import imageio.v3 as iio

        raw = iio.imread(path)
        y = raw.astype(np.float32) / (np.iinfo(raw.dtype).max if raw.dtype.kind in "ui" else 1.0)
    else:
        raise ParameterError("measurement", str(path), "expected an .exr, .npy, .png or .tif file")
    y = np.asarray(y, dtype=np.float32)
    if y.ndim == 3 and y.shape[-1] in (3, 4):
        y = y[..., :3].mean(-1)
    if y.ndim != 2:
        raise ParameterError("measurement", str(path), f"expected a 2-D image, got shape {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ParameterError("measurement", str(path), "contains NaN or Inf values")
    return y


def load_mask(path: str | Path) -> np.ndarray:
    """Read a coded aperture from ``.npy`` or a PNG (non-zero = open)."""
    path = Path(path)
    if not path.is_file():
        raise ParameterError("mask", str(path), "no such file")
    if path.suffix.lower() == ".npy":
        mask = np.load(path).astype(np.float32)
    else:
        import imageio.v3 as iio

        raw = iio.imread(path)
        mask = (raw[..., 0] if raw.ndim == 3 else raw) > 0
    if mask.ndim != 2:
        raise ParameterError("mask", str(path), f"expected a 2-D mask, got shape {mask.shape}")
    return mask.astype(np.float32)


def reconstruct_command(
    measurement: Path,
    mask_path: Path,
    out_dir: Path,
    *,
    T: int | None = None,
    recon: ReconConfig,
    truth: Path | None = None,
    log=print,
) -> dict:
    """Reconstruct a saved ideal-model measurement; with a ground truth, also score it."""
    import reconstruct

    y = load_measurement(measurement)
    mask = load_mask(mask_path)
    H, W = mask.shape
    if y.shape[0] != H or y.shape[1] < W:
        raise ParameterError("mask", str(mask_path), f"shape {mask.shape} does not match the measurement {y.shape}")
    inferred = y.shape[1] - W + 1
    if T is None:
        T = inferred
    elif T != inferred:
        raise ParameterError("T", T, f"the measurement ({y.shape}) and the mask ({mask.shape}) imply T = {inferred}")
    operator = StreakOperator(mask, T)
    tic = time.perf_counter()
    result = run_reconstruction(y, operator, recon)
    seconds = {"reconstruction": time.perf_counter() - tic}
    out_dir = Path(out_dir)
    header = {"T": T, "method": recon.method, "source": str(measurement)}
    write_reconstruction(out_dir, result.video, header)
    summary = {"T": T, "method": recon.method, "seconds": seconds, "method_info": result.info}
    if truth is not None:
        import scenes

        from .figures import comparison_figure

        video = scenes.load_video(truth, size=(H, W), frames=T)
        summary.update(reconstruct.video_metrics(video, result.video))
        comparison_figure(
            out_dir / "comparison.png",
            video,
            result.video,
            summary["psnr_per_frame"],
            title=f"{recon.method}: PSNR {summary['psnr_db']:.2f} dB, SSIM {summary['ssim']:.3f}",
        )
        log(f"PSNR {summary['psnr_db']:.2f} dB, SSIM {summary['ssim']:.3f}")
    io.write_json(out_dir / "metrics.json", summary)
    log(f"reconstruction written to {out_dir}")
    return summary
