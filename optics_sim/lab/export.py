"""A simulated bench shot written as a lab would have it: raw frames, DMD patterns, ``lab.toml``.

What is written is what a real bench produces and nothing of the simulator: the raw
streak frame, a stack of dark frames, a stack of frames of the bare sensor under uniform
light (its pixels' response), repeated raw captures of a fully open DMD (shown for the
whole exposure) and of a dot grid (shown during frame 0 and during the last frame),
optionally a mask frame
(the coded aperture under uniform light for a whole exposure), the patterns the DMD
showed, and the camera's, DMD's and design values a lab knows. ``calibrate`` and
``reconstruct`` from these files alone reproduce the run's reconstruction.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from physics._validate import check_int

from .. import io
from ..bench.calibration import calibration_dots, capture_budget
from ..bench.camera import BenchCamera
from ..bench.setup import nominal_geometry
from ..bench.shot import BenchShot, mask_frame_electrons
from ..coded_aperture import mask_identity
from ..sensor import to_raw16, write_raw16
from ..sensor.model import CHANNELS
from .manifest import CaptureSet, LabCamera, LabDesign, LabDMD, LabManifest, MaskFrame, Shot, write_manifest

WELL_FILL = 0.5
"""Calibration captures are lit (by the LED's power) to this fraction of the full well at their peak."""


def export_lab(folder: Path, shot: BenchShot, mask: np.ndarray, *, repeats: int = 16, dark_frames: int = 16,
               seed: int = 0, mask_frame_render_passes: int | None = None) -> LabManifest:
    """Write the lab files of ``shot`` (taken through ``mask``) into ``folder``, which must exist.

    Parameters
    ----------
    folder : Path
        An empty folder.
    shot : BenchShot
        The shot, as :func:`~optics_sim.bench.shot.take_shot` took it.
    mask : (H, W) ndarray
        The coded aperture of the shot.
    repeats : int
        Raw frames per calibration capture (the calibration averages them).
    dark_frames : int
        Dark frames (LED off, the shot's exposure), written as one TIFF stack.
    seed : int
        Seed of the captures' sensor noise.
    mask_frame_render_passes : int or None
        Render passes of a mask frame (``repeats`` raw frames of the mask under uniform
        light, :class:`~optics_sim.lab.manifest.MaskFrame`); None: as many as the shot
        took, where the shot measured its operator's error (``camera.render_noise =
        'match'``), else no mask frame; 0: none. The render's Monte-Carlo noise stays in
        the frame as a fixed pattern, which the lab's estimate cannot tell from the
        model's error (docs/lab.md).

    Returns
    -------
    LabManifest
        What ``lab.toml`` says.
    """
    if mask_frame_render_passes is None:
        passes = shot.render.passes if shot.operator.model_error > 0 else 0
    else:
        passes = check_int("mask_frame_render_passes", mask_frame_render_passes, low=0)
    setup = shot.setup
    camera = BenchCamera(setup)
    cfg, exposure_s = setup.sensor, setup.exposure.exposure_s
    period, T = setup.exposure.frame_period_s, setup.exposure.n_frames
    dmd_shape = setup.bench.dmd.shape
    origin = shot.frame.origin_px
    rng = np.random.default_rng(seed)

    def raw(mean_e):
        frame = camera.sensor.expose_electrons(mean_e, exposure_s=exposure_s, rng=rng, origin_px=origin)
        return to_raw16(frame.dn, cfg.adc_bits)

    for sub in ("dark", "flat", "captures", "patterns"):
        (folder / sub).mkdir()
    write_raw16(folder / "streak.png", shot.frame, cfg)
    zeros = np.zeros(shot.frame.dn.shape)
    _write_tiff_stack(folder / "dark" / "dark.tif", np.stack([raw(zeros) for _ in range(dark_frames)]))
    # The bare sensor under uniform light (the relay removed): its pixels' own response.
    uniform = np.full(zeros.shape, WELL_FILL * cfg.full_well_e)
    _write_tiff_stack(folder / "flat" / "pixel_flat.tif", np.stack([raw(uniform) for _ in range(repeats)]))

    dots = calibration_dots(setup, shot.calibration.dot_spacing)
    patterns = {"open": np.ones(dmd_shape, np.float32), "dots": dots}
    for name, pattern in {**patterns, "mask": mask}.items():
        io.write_png(folder / "patterns" / f"{name}.png", (pattern > 0).astype(np.uint8) * 255)
    captures = []
    # the open DMD swept over the whole exposure (the flat field), the dots for one frame each
    for kind, frame, frames in (("open", 0, T), ("dots", 0, 1), ("dots", T - 1, 1)):
        mean_e = camera.exposure_image(patterns[kind], frame * period, (frame + frames) * period,
                                       seed=8_000_001 + frame + len(captures),
                                       budget=capture_budget(camera, patterns[kind])) * shot.led_scale
        power = _led_power(mean_e, cfg.full_well_e)
        files = []
        for r in range(repeats):
            name = f"captures/{kind}_frame{frame:03d}_{r:02d}.png"
            io.write_png(folder / name, raw(mean_e * power))
            files.append(name)
        captures.append(CaptureSet(kind=kind, pattern=f"patterns/{kind}.png", frame=frame, files=tuple(files),
                                   led_relative_power=power, frames=frames))
    mask_frames = ()
    if passes:
        _, mean_e = mask_frame_electrons(camera, mask, passes=passes)
        mean_e = mean_e * shot.led_scale
        power = _led_power(mean_e, cfg.full_well_e)
        name = "captures/mask_frame.tif"
        _write_tiff_stack(folder / name, np.stack([raw(mean_e * power) for _ in range(repeats)]))
        mask_frames = (MaskFrame(files=(name,), mask="patterns/mask.png", mask_sha256=mask_identity(mask), T=T,
                                 led_relative_power=power),)
    nominal = nominal_geometry(setup)
    dmd = setup.bench.dmd
    manifest = LabManifest(
        camera=LabCamera(adc_bits=cfg.adc_bits, alignment="right", exposure_s=exposure_s,
                         pixel_pitch_um=cfg.pitch_um, model="CMV4000 (simulated)", cfa=_roi_cfa(camera)),
        dmd=LabDMD(rows=dmd_shape[0], cols=dmd_shape[1], layout=dmd.layout, pitch_um=dmd.pitch_um,
                   fill_factor=dmd.fill_factor, frame_period_s=period, row_spacing=dmd.row_spacing),
        design=LabDesign(magnification_px=float(nominal.matrix[1][1]),
                         sweep_px_per_frame=float(nominal.shear_per_frame[1])),
        dark=("dark/dark.tif",),
        pixel_flat=("flat/pixel_flat.tif",),
        captures=tuple(captures),
        shots=(Shot(file="streak.png", mask="patterns/mask.png", mask_sha256=mask_identity(mask), T=T),),
        mask_frames=mask_frames,
    )
    write_manifest(folder, manifest)
    return manifest


def _led_power(mean_e: np.ndarray, full_well_e: float) -> float:
    """The LED power, relative to the shot's, that lights ``mean_e`` to :data:`WELL_FILL` of the
    full well at its peak, to two digits as a lab notes it."""
    return float(f"{WELL_FILL * full_well_e / max(float(mean_e.max()), 1e-30):.2g}")


def _roi_cfa(camera: BenchCamera) -> str:
    """The Bayer pattern of the ROI's top-left 2 x 2 pixels (the files'), or 'none'."""
    if camera.setup.sensor.cfa == "none":
        return "none"
    return "".join(CHANNELS[c] for c in camera.channels[:2, :2].ravel())


def _write_tiff_stack(path: Path, frames: np.ndarray) -> Path:
    import imageio.v3 as iio

    with io.atomic_path(path) as tmp:
        iio.imwrite(tmp, frames, extension=".tiff")
    return path
