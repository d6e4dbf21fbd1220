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


def mask_command(mask_config: MaskConfig, size: tuple[int, int], out_dir: Path, *, overwrite: bool = False) -> dict:
    """Build a coded aperture and write it with its coverage map and description."""
    io.check_output_folder(out_dir, overwrite=overwrite)
    aperture = make_mask(mask_config, size)
    with io.output_folder(out_dir, overwrite=overwrite) as folder:
        return write_mask(folder, aperture.mask, mask_config, aperture.info)


def _bench_setup(config: RunConfig) -> BenchSetup:
    return effective_setup(config.bench_setup, (config.scene.rows, config.scene.cols), config.mask.T)


def optics_command(config: RunConfig, out_dir: Path, *, overwrite: bool = False) -> dict:
    """Write the lens report of the bench that ``config`` sets up (its DMD region is the scene's)."""
    from ..optics.report import write_optics_report

    setup = _bench_setup(config)
    with io.output_folder(out_dir, overwrite=overwrite) as folder:
        summary = write_optics_report(setup.bench, folder)
        io.write_text(folder / "bench_effective.toml", dump_toml(setup.bench))
    return summary


def render_command(config: RunConfig, out_dir: Path, *, overwrite: bool = False, log=print) -> None:
    """Render the per-time-step sensor images of the configured scene and mask (no sensor)."""
    from ..bench.camera import BenchCamera
    from ..render.outputs import write_steps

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
        y = _read_array("measurement", path)
        if y.dtype.kind in "ui" and suffix != ".npy":
            y = y.astype(np.float32) / np.iinfo(y.dtype).max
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
    raw = _read_array("mask", path)
    if raw.dtype.kind not in "biuf":
        raise ParameterError("mask", str(path), f"expected numbers, got dtype {raw.dtype}")
    if path.suffix.lower() == ".npy":
        mask = raw.astype(np.float32)
    else:
        mask = (raw[..., 0] if raw.ndim == 3 else raw) > 0
    if mask.ndim != 2:
        raise ParameterError("mask", str(path), f"expected a 2-D mask, got shape {mask.shape}")
    mask = mask.astype(np.float32)
    if not np.all(np.isfinite(mask)) or mask.min(initial=0.0) < 0:
        raise ParameterError("mask", str(path), "finite transmissions >= 0")
    return mask


def _read_array(name: str, path: Path) -> np.ndarray:
    """An ``.npy`` array or an image file's pixels, else a ParameterError naming ``name``."""
    try:
        if path.suffix.lower() == ".npy":
            return np.asarray(np.load(path, allow_pickle=False))
        import imageio.v3 as iio

        return np.asarray(iio.imread(path))
    except (OSError, ValueError, SyntaxError) as err:  # what numpy and imageio raise for unreadable files
        kind = "a NumPy .npy file" if path.suffix.lower() == ".npy" else "an image file"
        raise ParameterError(name, str(path), f"could not be read as {kind} ({err})") from None


def reconstruct_command(
    measurement: Path,
    mask_path: Path,
    out_dir: Path,
    *,
    T: int | None = None,
    recon: ReconConfig,
    truth: Path | None = None,
    overwrite: bool = False,
    log=print,
) -> dict:
    """Reconstruct a saved ideal-model measurement; with a ground truth, also score it."""
    import reconstruct

    io.check_output_folder(out_dir, overwrite=overwrite)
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
    video = None
    if truth is not None:
        import scenes

        video = scenes.load_video(truth, size=(H, W), frames=T)
    tic = time.perf_counter()
    result = run_reconstruction(y, operator, recon)
    seconds = {"reconstruction": time.perf_counter() - tic}
    header = {"T": T, "method": recon.method, "source": str(measurement)}
    summary = {"T": T, "method": recon.method, "seconds": seconds, "method_info": result.info}
    with io.output_folder(out_dir, overwrite=overwrite) as folder:
        write_reconstruction(folder, result.video, header)
        if video is not None:
            from ..figures import comparison_figure

            summary.update(reconstruct.video_metrics(video, result.video))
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
