"""The lab folder's description, ``lab.toml``: the camera, the DMD, the design values and every capture.

A lab folder holds what a COSUP bench produces and nothing of a simulator: raw camera
frames (dark frames, calibration captures, streak shots), the DMD patterns that were
shown, and this description of them. Paths inside it are relative to the folder.

A capture is taken as a shot is: the camera exposes its whole exposure with the galvo
sweeping, and the DMD shows the capture's pattern during ``frames`` frame windows (from
``frame`` to ``frame + frames`` frame periods after the sweep's frame 0; one by default)
and is dark otherwise, so each capture sees the sweep where those frames of a shot see it.
The open capture (the flat field) is best swept over the whole exposure (``frames = T``):
then it lights every pixel where the shots' light reaches it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from physics._validate import ParameterError, check_choice, check_int, check_positive, check_range

from ..config import dump_toml, load_toml
from ..sensor.model import CFA_PATTERNS, bayer_channels

FORMAT = "cosup-lab/1"


#: A camera's orientations against the DMD, each as (rows flipped, columns flipped).
ORIENTATIONS = {"none": (False, False), "flip_lr": (False, True), "flip_ud": (True, False), "rot180": (True, True)}


def turned(frames: np.ndarray, flips: tuple[bool, bool]) -> np.ndarray:
    """``frames`` (..., rows, cols) with their rows and/or columns reversed, as ``flips`` says."""
    rows, cols = flips
    return np.ascontiguousarray(frames[..., ::-1 if rows else 1, ::-1 if cols else 1])


@dataclass(frozen=True)
class LabCamera:
    """What the camera's files need to be read as DN.

    Attributes
    ----------
    adc_bits : int
        Bit depth of the camera's data (12 for a CMV4000 in 12-bit mode).
    alignment : {'right', 'left'}
        How ``adc_bits`` data sit in 16-bit files: 'right' keeps the DN, 'left' shifts them
        into the high bits (``DN << (16 - adc_bits)``).
    exposure_s : float
        Exposure time of every frame (s); dark frames must share it.
    pixel_pitch_um : float
        Sensor pixel pitch (um).
    model : str
        The camera, for the record.
    cfa : str
        'none' (monochrome) or the Bayer pattern of the files' top-left 2 x 2 pixels, read
        row-wise ('GBRG', 'RGGB', 'GRBG', 'BGGR'), as the files store them.
    orientation : {'none', 'flip_lr', 'flip_ud', 'rot180'}
        How the files' frames are turned on reading, so that they show the DMD as the
        patterns do (a camera mirrored against the DMD by its readout or one fold mirror
        more); :func:`~optics_sim.lab.calibrate.calibrate_lab` names the one its dots need.
    """

    adc_bits: int
    alignment: str
    exposure_s: float
    pixel_pitch_um: float
    model: str = ""
    cfa: str = "none"
    orientation: str = "none"

    def __post_init__(self):
        check_int("camera.adc_bits", self.adc_bits, low=8, high=16)
        check_choice("camera.alignment", self.alignment, ("right", "left"))
        check_positive("camera.exposure_s", self.exposure_s)
        check_positive("camera.pixel_pitch_um", self.pixel_pitch_um)
        check_choice("camera.cfa", self.cfa, CFA_PATTERNS)
        check_choice("camera.orientation", self.orientation, ORIENTATIONS)

    def orient(self, frames: np.ndarray) -> np.ndarray:
        """Frames (..., rows, cols) as stored, turned by :attr:`orientation`."""
        return turned(frames, ORIENTATIONS[self.orientation])

    def channels(self, shape: tuple[int, int]):
        """Colour channel (0 R, 1 G, 2 B) of each pixel of a ``shape`` frame (turned as the frames
        are), int8; zeros if monochrome."""
        return self.orient(bayer_channels(self.cfa, shape))


@dataclass(frozen=True)
class LabDMD:
    """The DMD as its datasheet and the bench's driver state it.

    Attributes
    ----------
    rows, cols : int
        The DMD region that patterns cover (pixels: mirrors, or mirror pairs when paired).
    layout : {'square', 'diamond', 'paired'}
        Pixel lattice (diamond: odd rows shifted by half a pitch; paired: the DLP4500's
        square-pixel mode, see :class:`~optics_sim.optics.dmd.DMDConfig`).
    pitch_um : float
        Mirror pitch (um).
    fill_factor : float
        Reflecting area fraction of one mirror cell.
    frame_period_s : float
        Time each pattern is shown in a shot (s): 1e-4 at 10 kHz.
    row_spacing : float
        Centre spacing between rows, in pitches (0.5 for the DLP4500's native array).
    """

    rows: int
    cols: int
    layout: str
    pitch_um: float
    fill_factor: float
    frame_period_s: float
    row_spacing: float = 1.0

    def __post_init__(self):
        check_int("dmd.rows", self.rows, low=4)
        check_int("dmd.cols", self.cols, low=4)
        check_positive("dmd.frame_period_s", self.frame_period_s)
        self.config()  # the geometry's own checks (layout, pitch, fill factor, row spacing)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    def config(self):
        """The :class:`~optics_sim.optics.dmd.DMDConfig` of this DMD's geometry."""
        from ..optics.dmd import DMDConfig

        return DMDConfig(pitch_um=self.pitch_um, layout=self.layout, fill_factor=self.fill_factor, rows=self.rows,
                         cols=self.cols, row_spacing=self.row_spacing)


@dataclass(frozen=True)
class LabDesign:
    """Design values of the bench, only used to find the calibration dots (the fit measures them).

    Attributes
    ----------
    magnification_px : float
        Sensor pixels per DMD pitch (relay magnification x DMD pitch / pixel pitch).
    sweep_px_per_frame : float
        Galvo sweep along the sensor columns per frame period (sensor pixels): negative
        where the image moves towards the first column.
    """

    magnification_px: float
    sweep_px_per_frame: float

    def __post_init__(self):
        check_positive("design.magnification_px", self.magnification_px)
        check_range("design.sweep_px_per_frame", self.sweep_px_per_frame)


@dataclass(frozen=True)
class CaptureSet:
    """Repeated captures of one DMD pattern shown during consecutive frame windows.

    Attributes
    ----------
    kind : {'open', 'dots'}
        'open': every mirror on (the flat field); 'dots': isolated single mirrors.
    pattern : str
        The pattern file (PNG or NPY, DMD shape, non-zero = on).
    frame : int
        The first frame window during which the DMD showed the pattern.
    led_relative_power : float
        LED power relative to the shots' (captures may be brighter to fill the well);
        required: a capture at another power than recorded scales the whole calibration
        (left out, 1.0 was taken: 8.0 dB instead of 18.9 dB on an exported lab).
    files : list of str
        The raw frames (each a frame or a stack), averaged.
    frames : int
        Frame windows the pattern was shown for, from ``frame``: 1 for the dots (a spot
        smeared by one frame's sweep); for the open capture 1 or T, T the better (the
        flat field where every frame's light falls, docs/lab.md).
    """

    kind: str
    pattern: str
    frame: int
    files: tuple[str, ...]
    led_relative_power: float
    frames: int = 1

    def __post_init__(self):
        check_choice("captures.kind", self.kind, ("open", "dots"))
        check_int("captures.frame", self.frame, low=0)
        check_int("captures.frames", self.frames, low=1)
        if self.kind == "dots" and self.frames != 1:
            raise ParameterError("captures.frames", self.frames, "1 for a 'dots' capture (each spot smeared by one "
                                 "frame's sweep)")
        check_positive("captures.led_relative_power", self.led_relative_power)
        if not self.files:
            raise ParameterError("captures.files", list(self.files), "at least one raw frame")


@dataclass(frozen=True, kw_only=True)
class _ThroughMask:
    """What a shot and a mask frame record alike: the coded aperture shown, T and the LED power."""

    mask: str
    mask_sha256: str
    T: int
    led_relative_power: float
    table: ClassVar[str]

    def __post_init__(self):
        check_int(f"{self.table}.T", self.T, low=1)
        check_positive(f"{self.table}.led_relative_power", self.led_relative_power)


@dataclass(frozen=True, kw_only=True)
class Shot(_ThroughMask):
    """One streak shot.

    Attributes
    ----------
    file : str
        The raw frame.
    mask : str
        The coded aperture the DMD showed (PNG or NPY, DMD shape).
    mask_sha256 : str
        SHA-256 of the mask's on/off state (:func:`~optics_sim.coded_aperture.mask_identity`).
    T : int
        Frames of the shot.
    led_relative_power : float
        LED power relative to the reference (1 for shots).
    """

    file: str
    led_relative_power: float = 1.0
    table: ClassVar[str] = "shots"


@dataclass(frozen=True, kw_only=True)
class MaskFrame(_ThroughMask):
    """Repeated raw frames of the coded aperture under uniform light: the calibrated model's own error.

    The DMD shows the mask (scene uniform, every frame window) with the galvo sweeping,
    as in a shot, for ``files`` frames (a stack, or one file per frame: at least two, their
    scatter is the mean's noise). Their mean against the calibrated operator's image of a
    uniform scene is the operator's error for that mask
    (:func:`physics.frame_model_error`), which the reconstruction's damping then knows.

    Attributes
    ----------
    files : list of str
        The raw frames.
    mask, mask_sha256, T
        As for a :class:`Shot` (T: the shots' exposure).
    led_relative_power : float
        LED power relative to the shots'; required, as for a capture.
    """

    files: tuple[str, ...]
    table: ClassVar[str] = "mask_frames"

    def __post_init__(self):
        super().__post_init__()
        if not self.files:
            raise ParameterError("mask_frames.files", list(self.files), "at least one raw file")


@dataclass(frozen=True)
class LabManifest:
    """``lab.toml``: the description of a lab folder (see the module docstring)."""

    camera: LabCamera
    dmd: LabDMD
    design: LabDesign
    dark: tuple[str, ...]
    format: str = FORMAT
    captures: tuple[CaptureSet, ...] = ()
    shots: tuple[Shot, ...] = ()
    pixel_flat: tuple[str, ...] = ()
    """Optional raw frames of the bare sensor under uniform light (no optics: EMVA 1288's
    flat field), at the shots' exposure: their mean less the dark frame, over its mean in
    each colour channel, is each pixel's response (PRNU), which the calibration keeps in
    the gain."""
    mask_frames: tuple[MaskFrame, ...] = ()

    def __post_init__(self):
        if self.format != FORMAT:
            raise ParameterError("format", self.format, f"this version reads {FORMAT!r}")
        if not self.dark:
            raise ParameterError("dark", list(self.dark), "at least one dark frame (LED off, the shots' exposure)")
        # a second entry replaced the first (a wrong power then gave 12.4 dB) with nothing said
        seen = set()
        for k, capture in enumerate(self.captures):
            if (capture.kind, capture.frame) in seen:
                raise ParameterError(f"captures[{k}]", f"{capture.kind} at frame {capture.frame}", "one entry per "
                                     "kind and frame (list all its files in that entry)")
            seen.add((capture.kind, capture.frame))
        files = [os.path.normpath(shot.file) for shot in self.shots]  # ./streak.png is streak.png
        for k, name in enumerate(files):
            if name in files[:k]:
                raise ParameterError(f"shots[{k}].file", self.shots[k].file, "one entry per raw file")


def read_manifest(folder: str | Path, *, check_files: bool = True) -> LabManifest:
    """Read and check ``folder/lab.toml`` (with ``check_files``, the files it names must exist)."""
    folder = Path(folder)
    path = folder / "lab.toml"
    if not path.is_file():
        raise ParameterError("lab folder", str(folder), "a folder with a lab.toml (see docs/lab.md)")
    try:
        manifest = load_toml(LabManifest, path)
    except ParameterError as err:
        raise _with_mask_identity(err, folder, path) from None
    if not check_files:
        return manifest
    names = [*manifest.dark, *(f for c in manifest.captures for f in c.files), *(c.pattern for c in manifest.captures),
             *(s.file for s in manifest.shots), *(s.mask for s in manifest.shots), *manifest.pixel_flat,
             *(f for m in manifest.mask_frames for f in (*m.files, m.mask))]
    for name in names:
        if not (folder / name).is_file():
            raise ParameterError("lab.toml", name, f"names a file that is not in {folder}")
    return manifest


def _with_mask_identity(err: ParameterError, folder: Path, path: Path) -> ParameterError:
    """A missing ``mask_sha256`` named with the value to write (the mask file's identity), which a
    hand-written lab.toml could only get from Python."""
    import tomllib

    table, _, key = err.name.rpartition(".")
    if key != "mask_sha256" or err.value is not None or table not in ("shots", "mask_frames"):
        return err
    try:
        entries = tomllib.loads(path.read_text()).get(table, [])
    except (OSError, tomllib.TOMLDecodeError):
        return err
    for k, entry in enumerate(entries):
        mask = folder / str(entry.get("mask", ""))
        if "mask_sha256" not in entry and entry.get("mask") and mask.is_file():
            from ..coded_aperture import load_mask, mask_identity

            return ParameterError(f"{table}[{k}].mask_sha256", None, f"required: the SHA-256 of the on/off state "
                                  f"of its mask {entry['mask']} (mask_sha256 = \"{mask_identity(load_mask(mask))}\"; "
                                  "optics_sim.coded_aperture.mask_identity), which a reconstruction checks its "
                                  "mask against")
    return err


def write_manifest(folder: Path, manifest: LabManifest) -> Path:
    """Write ``folder/lab.toml``."""
    from .. import io

    return io.write_text(folder / "lab.toml", dump_toml(manifest))
