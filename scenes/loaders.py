"""Video loaders: files and folders -> ``(T, H, W)`` float32 videos in [0, 1].

Supported inputs (chosen by suffix, or a folder):

- ``.mat``: MATLAB v4-v7.2 file with an array of shape ``(H, W, T)`` or ``(H, W, 3, T)``
  (RGB): ``variable``, else ``orig`` (the layout of the CACTI benchmark videos), else the
  file's only 3- or 4-dimensional array; read with :func:`scipy.io.loadmat`.
- ``.npy``: an array ``(T, H, W)``, or ``(T, H, W, C)`` with ``C`` = 3 (RGB) or
  4 (RGBA, alpha ignored), reduced to luminance.
- ``.tif`` / ``.tiff``: a multi-page TIFF, one frame per page (grey or RGB), read with
  ``tifffile``.
- a folder of ``.png`` / ``.tif`` / ``.tiff`` / ``.exr`` frames, one frame per file,
  taken in natural name order (``f2`` before ``f10``); EXR frames use their ``Y``
  channel, else the luminance of ``R``, ``G``, ``B``, else their only channel.
- a video file (``.gif`` through Pillow; ``.mp4``, ``.avi``, ``.mov``, ``.mkv``,
  ``.webm`` through imageio's ffmpeg or pyav plugin, which must be installed).

Normalisation: ``white_level``, when given, is the stored value that maps to 1 (4095 for
12-bit data in 16-bit containers, 255 for float data on a 0-255 scale); without it integer
data is divided by the maximum of its dtype (uint8 by 255, uint16 by 65535), so a dark
video stays dark (a warning names the white level of uint16 data that fits in 8, 10, 12
or 14 bits), and float data must lie in [0, 1]: values up to 2 are clipped with a warning,
larger ones refused. Colour is reduced with the Rec. 709 luma weights applied to the
stored values (no gamma decoding).

Size rule: the frames are centre-cropped to the aspect ratio of the requested size, and
then resized with :func:`skimage.transform.resize` (bilinear, Gaussian anti-aliasing
when shrinking) only if the crop is not already the requested size; so only a pure crop
(a size no larger than the source that needs no resize) keeps the source's pixels.
:func:`describe_fit` says which of these a size does.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import re
import warnings
from itertools import islice
from pathlib import Path

import numpy as np

from physics._validate import ParameterError, check_int, check_positive, parse_size

#: Rec. 709 luma weights for R, G, B.
LUMA_WEIGHTS = (0.2126, 0.7152, 0.0722)
FRAME_SUFFIXES = (".png", ".tif", ".tiff", ".exr")
VIDEO_SUFFIXES = (".gif", ".mp4", ".avi", ".mov", ".mkv", ".webm")
STACK_SUFFIXES = (".tif", ".tiff")
#: Float data above this is on another scale (0-255, 0-65535), not [0, 1] with overshoot.
FLOAT_MAX = 2.0
SUPPORTED = (
    ".mat, .npy, multi-page .tif/.tiff, "
    + ", ".join(VIDEO_SUFFIXES)
    + ", or a folder of "
    + "/".join(FRAME_SUFFIXES)
    + " frames"
)


def load_video(path, *, size=None, frames: int | None = None, start: int = 0, white_level: float | None = None,
               variable: str | None = None) -> np.ndarray:
    """Load a video as float32 ``(T, H, W)`` in [0, 1].

    Parameters
    ----------
    path : str or path-like
        A ``.mat``, ``.npy`` or video file, or a folder of image frames (see the module
        docstring for the layouts accepted).
    size : (H, W), int or str such as ``"256x256"``, optional
        Output frame size in pixels; centre-crop to its aspect ratio, then resize. ``None``
        keeps the source size.
    frames : int, optional
        Number of frames T to return, starting at ``start``; ``None`` takes all the rest.
    start : int
        Index of the first frame to return.
    white_level : float, optional
        The stored value that maps to 1 (4095 for 12-bit data in 16-bit containers, 255
        for float data on a 0-255 scale); None: the dtype's maximum for integers, 1 for
        floats (module docstring).
    variable : str, optional
        The array of a ``.mat`` file; None: ``orig``, else its only 3- or 4-D array.

    Returns
    -------
    video : (T, H, W) ndarray of float32
        Frames in [0, 1] (frame, row, column).

    Raises
    ------
    ParameterError
        ``path`` does not exist; unsupported or unreadable file, missing ``orig`` key, wrong dimensionality,
        NaN/Inf values, fewer frames than requested, or a bad ``size``/``frames``/``start``.
    """
    if isinstance(path, str) and not path.strip():
        raise ParameterError("path", path, "a video file or frame folder, not an empty name")
    path = Path(path)
    start = check_int("start", start, low=0)
    if frames is not None:
        frames = check_int("frames", frames, low=1)
    target = None if size is None else parse_size("size", size)
    if white_level is not None:
        check_positive("white_level", white_level)
    if variable is not None and (not isinstance(variable, str) or path.suffix.lower() != ".mat"):
        raise ParameterError("variable", variable, "the name of an array in a .mat file (only .mat files take it)")
    check_video_path(path)
    stop = None if frames is None else start + frames
    stored = _read(path, stop, variable, raw=white_level is not None)
    video = _select_frames(path, stored, start, frames)
    video = normalise(video, name=str(path), white_level=white_level)
    return video if target is None else fit_size(video, target)


def check_video_path(path) -> Path:
    """Return ``path`` if it is a video :func:`load_video` reads: an existing file of a supported
    type or a folder of frames (checked without reading it)."""
    path = Path(path)
    if not path.exists():
        raise ParameterError("path", path, f"an existing video file or frame folder (supported: {SUPPORTED})")
    if path.is_dir():
        if not any(p.is_file() and p.suffix.lower() in FRAME_SUFFIXES for p in path.iterdir()):
            raise ParameterError("path", path, f"folder holds no {'/'.join(FRAME_SUFFIXES)} frames")
    elif path.suffix.lower() in FRAME_SUFFIXES and path.suffix.lower() not in STACK_SUFFIXES:
        raise ParameterError("path", path, "a video, not one image: a folder of frames, or the 'photo' scene with "
                             "scene.options.image set to this file to move the image")
    elif path.suffix.lower() not in (".mat", ".npy", *STACK_SUFFIXES, *VIDEO_SUFFIXES):
        raise ParameterError("path", path, f"unsupported file type {path.suffix.lower()!r}; supported: {SUPPORTED}")
    return path


def video_shape(path, *, variable: str | None = None) -> tuple[int, int, int] | None:
    """``(T, H, W)`` of the video at ``path`` as stored, read from its header where that is
    cheap (``.npy``, ``.mat``, TIFF stacks; a frame folder's count and first frame; a video
    file's container); None for files :func:`load_video` would refuse (it says why)."""
    path = check_video_path(path)
    suffix = path.suffix.lower()
    try:
        if path.is_dir():
            files = _frame_files(path)
            return (len(files), *_read_frame(files[0]).shape[:2])
        if suffix == ".npy":
            shape = np.load(path, allow_pickle=False, mmap_mode="r").shape
            return tuple(int(n) for n in shape[:3]) if len(shape) in (3, 4) else None
        if suffix == ".mat":
            import scipy.io

            shapes = {name: shape for name, shape, _ in scipy.io.whosmat(str(path))}
            shape = shapes.get(_mat_variable(shapes, variable))
            return None if shape is None or len(shape) not in (3, 4) else (int(shape[-1]), *map(int, shape[:2]))
        if suffix in STACK_SUFFIXES:
            import tifffile

            with tifffile.TiffFile(path) as tif:
                return (len(tif.pages), *map(int, tif.pages[0].shape[:2]))
        if suffix == ".gif" or _video_backend_available():
            import imageio.v3 as iio

            shape = iio.improps(path, index=None).shape  # the frames' count from the container
            return (int(shape[0]), int(shape[1]), int(shape[2]))
    except Exception:  # unreadable: load_video says why, with its own message
        return None
    return None


def _crop_shape(rows: int, cols: int, height: int, width: int) -> tuple[int, int]:
    """The centre crop of ``rows x cols`` frames that :func:`fit_size` keeps for ``height x width``:
    as much of the source as the target's aspect ratio allows."""
    if cols * height > rows * width:
        return rows, max(1, round(rows * width / height))
    return max(1, round(cols * height / width)), cols


def describe_fit(source_hw: tuple[int, int], size) -> str:
    """What :func:`fit_size` does to frames of ``source_hw`` for ``size``, in words."""
    rows, cols = source_hw
    height, width = parse_size("size", size)
    crop = _crop_shape(rows, cols, height, width)
    cropped = f"centre crop to {crop[0]}x{crop[1]}" if crop != (rows, cols) else ""
    if crop == (height, width):
        return cropped or "as stored"
    scaled = "shrunk" if crop[0] > height or crop[1] > width else "enlarged"
    return f"{cropped + ', ' if cropped else ''}{scaled} to {height}x{width} (bilinear)"


def content_fingerprint(path) -> str:
    """SHA-256 of the content a scene reads from ``path``: a file's bytes (a video, an image), or
    a frame folder's frame names and bytes.

    A file's is kept per path, inode, size and change time: a study keys its points by it, each run
    records it and a dataset video is checked against its pinned one, which read a large video
    again for every point.
    """
    path = Path(path)
    if path.is_dir():
        digest = hashlib.sha256()
        for file in _frame_files(path):
            digest.update(file.name.encode())
            _update(digest, file)
        return digest.hexdigest()
    stat = path.stat()
    return _file_sha256(str(path.resolve()), stat.st_ino, stat.st_size, stat.st_mtime_ns)


@functools.lru_cache(maxsize=256)
def _file_sha256(path: str, inode: int, size: int, mtime_ns: int) -> str:
    return _update(hashlib.sha256(), path).hexdigest()


def _update(digest, path):
    """``digest`` updated with the bytes of file ``path``, read in 1 MiB blocks."""
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest


def _read(path: Path, stop: int | None, variable: str | None, raw: bool) -> np.ndarray:
    """Read the frames ``(T', H, W)`` (at least the first ``stop`` when known): grey data as stored,
    colour and frame folders scaled to [0, 1] by their dtype as they are combined (``raw``: as stored,
    for a ``white_level`` to scale)."""
    suffix = path.suffix.lower()
    if path.is_dir():
        return _read_folder(path, stop, raw)
    if suffix == ".mat":
        return _read_mat(path, variable, raw)
    if suffix == ".npy":
        return _read_npy(path, raw)
    if suffix in STACK_SUFFIXES:
        return _read_tiff_stack(path, raw)
    return _read_video_file(path, stop, raw)


def _read_mat(path: Path, variable: str | None, raw: bool) -> np.ndarray:
    import scipy.io

    try:
        arrays = {name: shape for name, shape, _ in scipy.io.whosmat(str(path))}
    except NotImplementedError:
        raise ParameterError(
            "path",
            path,
            "MATLAB v7.3 (HDF5) files are not supported; re-save with "
            "save(..., '-v7') or convert the video to a .npy file",
        ) from None
    except Exception as exc:  # scipy raises several types for corrupt files
        raise ParameterError("path", path, f"could not be read as a MATLAB file ({exc})") from None
    found = ", ".join(f"{name} {shape}" for name, shape in sorted(arrays.items())) or "none"
    chosen = _mat_variable(arrays, variable)
    if chosen is None and variable is not None:
        raise ParameterError("variable", variable, f"an array of {str(path)!r}: {found}")
    if chosen is None:
        raise ParameterError("path", path, f"a .mat video needs an 'orig' (H, W, T) array, or one 3- or 4-D "
                             f"array, or the option variable naming it; found: {found}")
    variable = chosen
    try:
        array = scipy.io.loadmat(str(path), variable_names=[variable])[variable]
    except Exception as exc:
        raise ParameterError("path", path, f"could not be read as a MATLAB file ({exc})") from None
    if array.ndim == 4:  # (H, W, C, T)
        return np.moveaxis(_luminance(array, name=f"{path}:{variable}", channel_axis=2, raw=raw), -1, 0)
    if array.ndim != 3:
        raise ParameterError(variable, array.shape, "an (H, W, T) or (H, W, 3, T) array")
    return np.moveaxis(array, -1, 0)


def _mat_variable(shapes: dict, variable: str | None) -> str | None:
    """The array of a .mat file (``shapes``: name -> shape) a video is read from: ``variable``,
    else ``orig``, else the only 3- or 4-D array; None where there is none to take."""
    if variable is not None:
        return variable if variable in shapes else None
    if "orig" in shapes:
        return "orig"
    videos = [name for name, shape in shapes.items() if len(shape) in (3, 4)]
    return videos[0] if len(videos) == 1 else None


def _read_tiff_stack(path: Path, raw: bool) -> np.ndarray:
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            pages = len(tif.pages)
            array = tif.asarray()
    except Exception as exc:
        raise ParameterError("path", path, f"could not be read as a TIFF ({exc})") from None
    if pages < 2:
        raise ParameterError("path", path, "a multi-page TIFF (one frame per page); this one holds one image: a "
                             "folder of frames, or the 'photo' scene with scene.options.image set to it")
    if array.ndim == 4:
        return _luminance(array, name=str(path), channel_axis=-1, raw=raw)
    if array.ndim != 3:
        raise ParameterError("path", path, f"a stack of grey or RGB pages, got shape {array.shape}")
    return array


def _read_npy(path: Path, raw: bool) -> np.ndarray:
    try:
        array = np.load(path, allow_pickle=False, mmap_mode="r")
    except Exception as exc:
        raise ParameterError("path", path, f"could not be read as a .npy array ({exc})") from None
    if array.ndim == 4:
        return _luminance(array, name=str(path), channel_axis=-1, raw=raw)
    if array.ndim != 3:
        raise ParameterError(
            "path", path, f"a .npy video must be (T, H, W) or (T, H, W, 3), got shape {array.shape}"
        )
    return array


def _natural_key(path: Path):
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name)]


def _frame_files(path: Path) -> list[Path]:
    """A folder's frame files, in natural name order (``f2`` before ``f10``)."""
    return sorted((p for p in path.iterdir() if p.is_file() and p.suffix.lower() in FRAME_SUFFIXES),
                  key=_natural_key)


def _read_folder(path: Path, stop: int | None, raw: bool) -> np.ndarray:
    files = _frame_files(path)
    # Scaled per frame, so that frames of different dtypes stack consistently (unless raw).
    images = [_read_frame(f, raw) for f in files[:stop]]
    deep = [int(image.max()) for image in images if image.dtype == np.uint16 and image.size]
    if deep and not raw:
        _warn_if_few_bits(np.array([max(deep)], np.uint16), str(path))
    frames = [_unit_scale(image, raw) for image in images]
    shapes = {f.shape for f in frames}
    if len(shapes) != 1:
        raise ParameterError("path", path, f"all frames must have one size, found {sorted(shapes)}")
    return np.stack(frames)


def _read_frame(path: Path, raw: bool = False) -> np.ndarray:
    """One image file -> ``(H, W)``: grey in its stored dtype, colour as luma (:func:`_luminance`)."""
    try:
        if path.suffix.lower() == ".exr":
            return _read_exr_frame(path)
        import imageio.v3 as iio

        image = iio.imread(path)
    except ParameterError:
        raise
    except Exception as exc:
        raise ParameterError("path", path, f"could not be read as an image ({exc})") from None
    if image.ndim == 3 and image.shape[-1] in (3, 4):
        return _luminance(image, name=str(path), channel_axis=-1, raw=raw)
    if image.ndim != 2:
        hint = " (a multi-page TIFF is a video by itself: give its path)" if image.ndim == 3 else ""
        raise ParameterError("path", path, f"expected a grey or RGB(A) image, got shape {image.shape}{hint}")
    return image


def _read_exr_frame(path: Path) -> np.ndarray:
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as exr:
        channels = {name: np.asarray(ch.pixels) for name, ch in exr.channels().items()}
    if "Y" in channels:
        return channels["Y"]
    if {"R", "G", "B"} <= channels.keys():
        rgb = np.stack([channels[c] for c in "RGB"], axis=-1)
        return _luminance(rgb, name=str(path), channel_axis=-1)
    if len(channels) == 1:
        return next(iter(channels.values()))
    raise ParameterError(
        "path", path, f"EXR needs a Y, R/G/B or single channel; has {sorted(channels)}"
    )


def _video_backend_available() -> bool:
    return any(importlib.util.find_spec(m) is not None for m in ("imageio_ffmpeg", "av"))


def _read_video_file(path: Path, stop: int | None, raw: bool) -> np.ndarray:
    import imageio.v3 as iio

    if path.suffix.lower() != ".gif" and not _video_backend_available():
        raise ParameterError(
            "path",
            path,
            "reading this video format needs an imageio plugin: "
            "pip install imageio-ffmpeg (or: pip install av)",
        )
    try:
        frames = [_frame_to_grey(f, path, raw) for f in islice(iio.imiter(path), stop)]
    except ParameterError:
        raise
    except Exception as exc:
        raise ParameterError("path", path, f"could not be read as a video ({exc})") from None
    if not frames:
        raise ParameterError("path", path, "the video holds no frames")
    return np.stack(frames)


def _frame_to_grey(frame: np.ndarray, path: Path, raw: bool) -> np.ndarray:
    if frame.ndim == 3 and frame.shape[-1] in (3, 4):
        return _luminance(frame, name=str(path), channel_axis=-1, raw=raw)
    if frame.ndim != 2:
        raise ParameterError("path", path, f"expected grey or RGB(A) frames, got shape {frame.shape}")
    return frame


def _luminance(array: np.ndarray, *, name: str, channel_axis: int, raw: bool = False) -> np.ndarray:
    """Rec. 709 luma of RGB or RGBA data (integer data first scaled to [0, 1], unless ``raw``)."""
    array = np.moveaxis(np.asarray(array), channel_axis, -1)
    if array.shape[-1] not in (3, 4):
        raise ParameterError(name, f"shape {np.asarray(array).shape}", "colour frames with 3 (RGB) or 4 (RGBA) "
                             "channels last: (T, H, W, 3) for a .npy, (H, W, 3, T) for a .mat")
    if not raw:
        _warn_if_few_bits(array[..., :3], name)
    return _unit_scale(array[..., :3], raw) @ np.asarray(LUMA_WEIGHTS)


def _unit_scale(array: np.ndarray, raw: bool = False) -> np.ndarray:
    """Integer data divided by its dtype's maximum, float data as is (float64); ``raw``: all as
    stored, for a ``white_level`` to scale."""
    if array.dtype.kind in "ui" and not raw:
        return array.astype(np.float64) / np.iinfo(array.dtype).max
    return array.astype(np.float64)


def _warn_if_few_bits(array: np.ndarray, name: str) -> None:
    """A warning where uint16 data fits in 8, 10, 12 or 14 bits: a camera's data in a 16-bit
    container reads dark (and a PSNR against data range 1 inflated) unless white_level says so."""
    if array.dtype != np.uint16 or not array.size:
        return
    high = int(array.max())
    if high == 0:  # black: no bit depth to tell
        return
    bits = next((b for b in (8, 10, 12, 14) if high < 2**b), None)
    if bits is not None:
        warnings.warn(f"{name}: uint16 data up to {high} fits in {bits} bits, divided by 65535 (a dark video); "
                      f"for {bits}-bit data set the scene option white_level = {2**bits - 1}", stacklevel=4)


def _select_frames(path: Path, video: np.ndarray, start: int, frames: int | None) -> np.ndarray:
    available = video.shape[0]
    needed = start + (frames if frames is not None else 1)
    if available < needed:
        want = f"frames {start}..{needed - 1}" if frames is not None else f"frame {start}"
        raise ParameterError(
            "frames" if frames is not None else "start",
            frames if frames is not None else start,
            f"too few frames: {str(path)!r} has {available}, {want} requested",
        )
    stop = available if frames is None else start + frames
    return np.asarray(video[start:stop])


def normalise(video: np.ndarray, *, name: str = "video", white_level: float | None = None) -> np.ndarray:
    """Map a ``(T, H, W)`` array to float32 in [0, 1].

    With ``white_level`` the values are divided by it and clipped to [0, 1] (with a
    warning when any value lay outside). Without it, 8- and 16-bit unsigned arrays
    (images' pixels) are divided by their dtype's maximum, with a warning when uint16 data
    fits in 8, 10, 12 or 14 bits (a camera's data in a 16-bit container: the video is dark,
    and a PSNR against data range 1 is inflated); other integer arrays (``np.save`` of
    plain integers gives int64) must be >= 0 and are divided by 255 or 65535, the first
    that holds their maximum, with a warning that says so; boolean arrays map to 0 and 1;
    float arrays must be finite and at most :data:`FLOAT_MAX`, and are clipped to [0, 1]
    (with a warning when any value lay outside).

    Parameters
    ----------
    video : (T, H, W) ndarray
        Raw frames.
    name : str
        How errors and warnings refer to the data (a file name).
    white_level : float, optional
        The stored value that maps to 1.

    Returns
    -------
    (T, H, W) ndarray of float32
    """
    video = np.asarray(video)
    if video.ndim != 3:
        raise ParameterError(name, f"shape {video.shape}", "3 dimensions (T, H, W)")
    if video.size == 0:
        raise ParameterError(name, f"shape {video.shape}", "at least one frame of at least 1 x 1 pixels")
    kind = video.dtype.kind
    if kind not in "buif":
        raise ParameterError(name, f"dtype {video.dtype}", "integer, boolean or float data")
    if kind == "f" and not np.all(np.isfinite(video)):
        bad = int(np.count_nonzero(~np.isfinite(video)))
        raise ParameterError(name, f"{bad} NaN or Inf values", "finite values")
    if white_level is not None:
        return _clipped(video.astype(np.float64) / check_positive("white_level", white_level), name,
                        f"divided by white_level = {white_level:g}")
    if kind == "b":
        return video.astype(np.float32)
    if video.dtype in (np.uint8, np.uint16):
        _warn_if_few_bits(video, name)
        return (video.astype(np.float64) / np.iinfo(video.dtype).max).astype(np.float32)
    if kind in "ui":
        low, high = int(video.min()), int(video.max())
        if low < 0:
            raise ParameterError(name, f"{video.dtype} values down to {low}", "integers >= 0 (or float data in "
                                 "[0, 1])")
        if high > 65535:
            raise ParameterError(name, f"{video.dtype} values up to {high}", "integers up to 65535 (16 bits), "
                                 "float data in [0, 1], or the scene option white_level")
        top = 255 if high <= 255 else 65535
        warnings.warn(f"{name}: {video.dtype} data (up to {high}) divided by {top}; save uint8, uint16 or float "
                      "data in [0, 1], or set the scene option white_level, to state the scale", stacklevel=3)
        return (video.astype(np.float64) / top).astype(np.float32)
    high = float(video.max())
    if high > FLOAT_MAX:
        raise ParameterError(name, f"float values up to {high:.4g}", "float data in [0, 1]; for data on another "
                             "scale set the scene option white_level (255 for 0-255 data)")
    return _clipped(video, name, "float values")


def _clipped(video: np.ndarray, name: str, what: str) -> np.ndarray:
    """``video`` clipped to [0, 1] as float32, with a warning when any value lay outside."""
    low, high = float(video.min()), float(video.max())
    if low < 0.0 or high > 1.0:
        warnings.warn(f"{name}: {what} span [{low:.4g}, {high:.4g}]; clipped to [0, 1]", stacklevel=4)
    return np.clip(video, 0.0, 1.0).astype(np.float32)


def fit_size(video: np.ndarray, size) -> np.ndarray:
    """Centre-crop ``(T, H, W)`` frames to the aspect ratio of ``size``, then resize.

    Parameters
    ----------
    video : (T, H, W) ndarray of float
        Frames in [0, 1].
    size : (H, W), int or str
        Target frame size in pixels.

    Returns
    -------
    (T, H, W) ndarray of float32
        The crop itself when it already has the target size, else its bilinear resize
        (Gaussian anti-aliasing when shrinking), clipped to [0, 1].
    """
    height, width = parse_size("size", size)
    video = np.asarray(video)
    if video.ndim != 3:
        raise ParameterError("video", video, f"expected 3 dimensions (T, H, W), got {video.ndim}")
    frames, rows, cols = video.shape
    crop_rows, crop_cols = _crop_shape(rows, cols, height, width)
    top, left = (rows - crop_rows) // 2, (cols - crop_cols) // 2
    video = video[:, top : top + crop_rows, left : left + crop_cols]
    if (crop_rows, crop_cols) == (height, width):
        return video.astype(np.float32, copy=True)
    from skimage.transform import resize

    shrinking = crop_rows > height or crop_cols > width
    out = resize(
        video.astype(np.float64),
        (frames, height, width),
        order=1,
        mode="edge",
        anti_aliasing=shrinking,
        preserve_range=True,
    )
    return np.clip(out, 0.0, 1.0).astype(np.float32)
