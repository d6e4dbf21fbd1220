"""Reading a lab's files: raw camera frames as DN and DMD patterns."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from physics._validate import ParameterError

from ..coded_aperture import load_mask
from .manifest import LabCamera

RAW_SUFFIXES = (".png", ".tif", ".tiff", ".npy")


def read_raw(path: str | Path, camera: LabCamera, *, name: str = "raw") -> np.ndarray:
    """One raw file as DN (float64): ``(rows, cols)`` for a frame, ``(N, rows, cols)`` for a stack,
    turned by ``camera.orientation``.

    16-bit PNG, TIFF (multi-page: a stack) or ``.npy`` of integers. ``camera.alignment``
    says where ``camera.adc_bits`` data sit in the 16 bits; a file that contradicts it
    (values above the ADC's range when right-aligned, low bits set when left-aligned) is
    refused rather than read at the wrong scale.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in RAW_SUFFIXES:
        raise ParameterError(name, str(path), "a 16-bit .png, .tif/.tiff or an integer .npy")
    if not path.is_file():
        raise ParameterError(name, str(path), "no such file")
    try:
        if suffix == ".npy":
            data = np.load(path, allow_pickle=False)
        else:
            import imageio.v3 as iio

            data = iio.imread(path, index=None, plugin="tifffile") if suffix != ".png" else iio.imread(path)
    except (OSError, ValueError, SyntaxError) as err:
        raise ParameterError(name, str(path), f"could not be read ({err})") from None
    data = np.asarray(data)
    if data.dtype.kind not in "ui":
        raise ParameterError(name, str(path), f"integer DN, not dtype {data.dtype}")
    if data.ndim not in (2, 3):
        raise ParameterError(name, str(path), f"a frame (rows, cols) or a stack (N, rows, cols), got {data.shape}")
    if data.ndim == 3 and data.shape[2] in (3, 4) and data.shape[0] > data.shape[2]:
        # it read as a stack of `rows` frames of `cols` x 3 pixels
        raise ParameterError(name, str(path), f"a raw camera frame (monochrome or Bayer), not an RGB image of "
                             f"{data.shape[0]} x {data.shape[1]} pixels and {data.shape[2]} channels")
    if data.dtype.itemsize * 8 < camera.adc_bits:
        raise ParameterError(name, str(path), f"a file of at least {camera.adc_bits}-bit integers (camera.adc_bits); "
                             f"this one holds {data.dtype.itemsize * 8}-bit values (an 8-bit export loses the DN)")
    if data.min(initial=0) < 0:
        raise ParameterError(name, str(path), f"DN >= 0; this one holds values down to {int(data.min())}")
    bits = camera.adc_bits
    if camera.alignment == "left":
        shift = 16 - bits
        if np.any(data & ((1 << shift) - 1)):
            raise ParameterError(name, str(path), f"camera.alignment = 'left' for {bits}-bit data, but the low "
                                 f"{shift} bits are set: the file is right-aligned")
        data = data >> shift
    elif data.max(initial=0) > 2**bits - 1:
        shift = 16 - bits
        hint = (f"the data look left-aligned (their low {shift} bits are 0): set camera.alignment = 'left'"
                if not np.any(data & ((1 << shift) - 1)) else
                f"they need {int(data.max()).bit_length()} bits: check camera.adc_bits")
        raise ParameterError(name, str(path), f"values up to {int(data.max())} exceed the {bits}-bit range of "
                             f"camera.adc_bits; {hint}")
    return camera.orient(data.astype(np.float64))


def mean_frame(paths: Sequence[str | Path], camera: LabCamera, *, name: str) -> np.ndarray:
    """The mean (rows, cols) DN of every frame of the files ``paths`` (frames and stacks alike)."""
    return frame_statistics(paths, camera, name=name).mean


class FrameStatistics(NamedTuple):
    """What :func:`frame_statistics` finds in a set of raw frames."""

    mean: np.ndarray
    """(rows, cols) mean DN."""
    variance: np.ndarray | None
    """The mean's temporal noise: the frames' scatter over their count (DN^2; None for one frame)."""
    clipped: np.ndarray
    """(rows, cols) bool: at the ADC's top (``2**adc_bits - 1``) in some frame, its light lost."""
    frames: int
    levels: np.ndarray
    """(frames,) each frame's mean DN."""
    sources: tuple[str, ...]
    """Each frame's file (and its index in a stack: ``'dark.tif[3]'``)."""


def frame_statistics(paths: Sequence[str | Path], camera: LabCamera, *, name: str) -> FrameStatistics:
    """The mean DN of every frame of the files ``paths``, its variance and the clipped pixels."""
    total, squares, clipped, count, shape = None, None, None, 0, None
    levels, sources = [], []
    top = 2**camera.adc_bits - 1
    for path in paths:
        data = read_raw(path, camera, name=name)
        frames = data[None] if data.ndim == 2 else data
        levels.extend(frames.mean(axis=(1, 2)))
        sources.extend([str(path)] if data.ndim == 2 else [f"{path}[{k}]" for k in range(len(frames))])
        if shape is None:
            shape = frames.shape[1:]
            total, squares, clipped = np.zeros(shape), np.zeros(shape), np.zeros(shape, bool)
        elif frames.shape[1:] != shape:
            raise ParameterError(name, str(path), f"frames of {shape[0]} x {shape[1]} like the other files, got "
                                 f"{frames.shape[1]} x {frames.shape[2]}")
        total += frames.sum(axis=0)
        squares += np.square(frames).sum(axis=0)
        clipped |= (frames >= top).any(axis=0)
        count += len(frames)
    if count == 0:
        raise ParameterError(name, list(paths), "at least one raw frame")
    mean = total / count
    variance = np.maximum(squares / count - mean**2, 0.0) / (count - 1) if count > 1 else None
    return FrameStatistics(mean, variance, clipped, count, np.asarray(levels), tuple(sources))


def clipped_share(clipped: np.ndarray, signal: np.ndarray) -> tuple[int, float]:
    """How many of the pixels that ``signal`` (dark-corrected DN) shows lit, above a tenth of its
    brightest, are ``clipped`` (:attr:`FrameStatistics.clipped`), and their share of them."""
    lit = signal > 0.1 * max(float(signal.max()), 1e-12)
    count = int(np.count_nonzero(clipped & lit))
    return count, count / max(int(np.count_nonzero(lit)), 1)


def read_pattern(path: str | Path, shape: tuple[int, int], *, name: str = "pattern") -> np.ndarray:
    """A DMD pattern (PNG: non-zero = on; NPY: values in [0, 1]) of ``shape``, as float32."""
    try:
        pattern = load_mask(path)
    except ParameterError as err:
        raise ParameterError(name, str(path), err.allowed) from None
    if pattern.shape != tuple(shape):
        raise ParameterError(name, str(path), f"the DMD's shape {tuple(shape)}, got {pattern.shape}")
    return pattern
