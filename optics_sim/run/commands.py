"""The command-line tasks besides a run: mask, optics report, render, reconstruct a saved measurement."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from physics import StreakOperator
from physics._validate import ParameterError

from .. import io
from ..bench.setup import BenchSetup, effective_setup
from ..coded_aperture import MaskConfig, make_mask
from ..config import config_hash, dump_toml
from .config import ReconConfig, RunConfig
from .outputs import write_config, write_mask, write_reconstruction
from .pipeline import load_scene_video, run_reconstruction


def mask_command(mask_config: MaskConfig, size: tuple[int, int], out_dir: Path) -> dict:
    """Build a coded aperture and write it with its coverage map and description."""
    aperture = make_mask(mask_config, size)
    return write_mask(Path(out_dir), aperture.mask, mask_config, aperture.info)


def _bench_setup(config: RunConfig) -> BenchSetup:
    return effective_setup(config.bench_setup, (config.scene.rows, config.scene.cols), config.mask.T)


def optics_command(config: RunConfig, out_dir: Path) -> dict:
    """Write the lens report of the bench that ``config`` sets up (its DMD region is the scene's)."""
    from ..optics.report import write_optics_report

    setup = _bench_setup(config)
    summary = write_optics_report(setup.bench, out_dir)
    io.write_text(Path(out_dir) / "bench_effective.toml", dump_toml(setup.bench))
    return summary


def render_command(config: RunConfig, out_dir: Path, *, log=print) -> None:
    """Render the per-time-step sensor images of the configured scene and mask (no sensor)."""
    from ..bench.camera import BenchCamera
    from ..render.outputs import write_steps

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

        from ..figures import comparison_figure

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
