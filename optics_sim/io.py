"""File output: atomic writes and output folders, OpenEXR images with header metadata, 16-bit PNG, previews.

Every writer goes through :func:`atomic_path`, so an interrupted run never leaves a
half-written file behind, and a command writes its folder through :func:`output_folder`,
so a folder holds the outputs of one complete run or nothing.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from physics._validate import ParameterError

PARTIAL = ".partial-"
"""Marks the temporary sibling folder of an output folder being written (``.<name>.partial-XXXX``)."""

OUTPUT_MARK = ".optics-sim-output"
"""An empty file in every output folder (:func:`output_folder`): ``overwrite`` replaces only a
folder that holds it, never one of other files."""


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path next to ``path``; move it into place only on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part" + path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        _plain_mode(tmp, 0o666)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _plain_mode(path: str | Path, mode: int) -> None:
    """Give ``path`` the permission bits a plain open() / mkdir() would (mkstemp / mkdtemp make them private)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, mode & ~umask)


def remove_partials(path: str | Path) -> list[Path]:
    """Delete what killed runs left beside output folder ``path``: its ``.partial-`` siblings."""
    path = Path(path)
    stale = sorted(path.parent.glob(f".{path.name}{PARTIAL}*")) if path.parent.is_dir() else []
    for item in stale:
        shutil.rmtree(item, ignore_errors=True)
    return stale


def check_apart(path: str | Path, others, *, name: str = "out_dir") -> None:
    """Refuse an output folder ``path`` that is or holds any of ``others`` (the command's
    inputs, another output folder: ``{name: path or paths}``), which replacing it whole would
    delete."""
    target = Path(path).resolve()
    for other_name, other in others.items():
        if other is None:
            continue
        for item in other if isinstance(other, (list, tuple)) else [other]:
            where = Path(item).resolve()
            if where.is_relative_to(target):
                raise ParameterError(name, str(path), f"a folder apart from {other_name} ({str(item)!r}): "
                                     "an output folder is replaced whole")


def check_output_folder(path: str | Path, *, overwrite: bool = False, name: str = "out_dir") -> Path:
    """Check that ``path`` can receive a run's outputs, before anything is computed.

    Allowed: a new folder (its parent is created), an empty one, or with ``overwrite`` an
    earlier output folder (one holding :data:`OUTPUT_MARK`; replaced whole when the new
    run is complete). Never the working directory or a folder above it. What killed runs
    left beside it is removed.
    """
    path = Path(path)
    if Path.cwd().resolve().is_relative_to(path.resolve()):
        raise ParameterError(name, str(path), "a folder other than the working directory or one above it "
                             "(outputs replace their folder whole)")
    remove_partials(path)
    if path.exists() and not path.is_dir():
        raise ParameterError(name, str(path), "a folder, not an existing file")
    if path.is_dir() and any(p for p in path.iterdir()):
        ours = (path / OUTPUT_MARK).is_file()
        if not overwrite:
            held = ("earlier outputs (--overwrite, or overwrite=True, replaces it whole)" if ours
                    else "other files than an earlier output's (choose another folder)")
            raise ParameterError(name, str(path), f"a new or empty folder: this one holds {held}")
        if not ours:
            raise ParameterError(name, str(path), f"an earlier output folder to overwrite (one holding "
                                 f"{OUTPUT_MARK}): this one holds other files, which --overwrite would delete")
    parent = path.parent
    for ancestor in (parent, *parent.parents):
        if ancestor.exists():
            if not ancestor.is_dir() or not os.access(ancestor, os.W_OK | os.X_OK):
                raise ParameterError(name, str(path), f"a folder that can be created: {str(ancestor)!r} is "
                                     f"{'not a folder' if not ancestor.is_dir() else 'not writable'}")
            break
    return path


@contextlib.contextmanager
def output_folder(path: str | Path, *, overwrite: bool = False, name: str = "out_dir"):
    """Yield a temporary folder beside ``path``; when the block succeeds it becomes ``path``.

    Checks ``path`` first (:func:`check_output_folder`). On success an earlier folder at
    ``path`` (only with ``overwrite``) is replaced whole, so no file of an earlier run
    survives; on failure or interruption the temporary folder is deleted and ``path`` is
    untouched.
    """
    path = check_output_folder(path, overwrite=overwrite, name=name)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}{PARTIAL}", dir=path.parent))
    except OSError as err:
        raise ParameterError(name, str(path), f"a folder that can be created ({err.strerror})") from None
    old = None
    try:
        _plain_mode(tmp, 0o777)
        (tmp / OUTPUT_MARK).touch()
        yield tmp
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}{PARTIAL}old-", dir=path.parent))
            os.replace(path, old / path.name)
            try:
                os.replace(tmp, path)
            except BaseException:
                os.replace(old / path.name, path)
                raise
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def write_text(path: str | Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as strict JSON: a non-finite float (a diverged candidate's held-out
    error, a PSNR of a perfect frame) as null, which every JSON reader takes."""
    text = json.dumps(_finite(data), indent=2, sort_keys=True, default=_json_default, allow_nan=False)
    return write_text(path, text + "\n")


def _finite(value):
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    if isinstance(value, (float, np.floating)) and not math.isfinite(value):
        return None
    return value


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def write_npy(path: str | Path, array: np.ndarray) -> Path:
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, np.asarray(array))
    return Path(path)


def _header_value(value):
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, str):
        return value
    return json.dumps(value, default=_json_default)


def write_exr(
    path: str | Path, channels: dict[str, np.ndarray] | np.ndarray, header: dict[str, Any] | None = None
) -> Path:
    """Write float32 channels of equal shape ``(H, W)`` to an OpenEXR file.

    Parameters
    ----------
    path : path
        Output file.
    channels : dict of name -> (H, W) array, or one (H, W) array (channel ``Y``)
        Pixel data; stored as 32-bit float, ZIP compressed.
    header : dict, optional
        Extra header attributes (numbers and strings stored natively, the rest as JSON).
    """
    import OpenEXR

    if not isinstance(channels, dict):
        channels = {"Y": channels}
    data = {name: np.ascontiguousarray(np.asarray(arr, dtype=np.float32)) for name, arr in channels.items()}
    shapes = {arr.shape for arr in data.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise ValueError(f"channels must be 2-D arrays of one shape, got shapes {sorted(shapes)}")
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for key, value in (header or {}).items():
        hdr[key] = _header_value(value)
    with atomic_path(path) as tmp:
        with OpenEXR.File(hdr, data) as exr:
            exr.write(str(tmp))
    return Path(path)


def read_exr(path: str | Path, *, name: str = "path") -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read an OpenEXR file: ``(channels, header)`` with float32 ``(H, W)`` channels.

    A missing or unreadable file is a ParameterError naming ``name``.
    """
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise ParameterError(name, str(path), "no such file")
    try:
        with OpenEXR.File(str(path), separate_channels=True) as exr:
            channels = {key: np.array(ch.pixels, dtype=np.float32) for key, ch in exr.channels().items()}
            header = dict(exr.header())
    except Exception as err:  # noqa: BLE001  (OpenEXR raises several types for damaged files)
        raise ParameterError(name, str(path), f"could not be read as an OpenEXR file ({type(err).__name__}: "
                             f"{err})") from None
    return channels, header


def to_uint16(image: np.ndarray, *, scale: float | None = None) -> np.ndarray:
    """Scale a non-negative float image to uint16 (``scale`` maps to 65535; default the maximum)."""
    image = np.asarray(image, dtype=np.float64)
    top = float(scale) if scale is not None else float(image.max(initial=0.0))
    if top <= 0:
        return np.zeros(image.shape, np.uint16)
    return np.clip(np.round(image / top * 65535.0), 0, 65535).astype(np.uint16)


def write_png(path: str | Path, image: np.ndarray, *, text: dict | None = None) -> Path:
    """Write a uint8 or uint16 image (or a float image in [0, 1], stored as 8 bit) as PNG, with
    ``text`` as its text chunks (:func:`png_text`)."""
    from PIL import Image, PngImagePlugin

    image = np.asarray(image)
    if image.dtype.kind == "f":
        image = np.clip(np.round(image * 255.0), 0, 255).astype(np.uint8)
    info = PngImagePlugin.PngInfo()
    for key, value in (text or {}).items():
        info.add_text(key, str(value))
    with atomic_path(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG", pnginfo=info)
    return Path(path)


def png_text(path: str | Path) -> dict[str, str]:
    """The text chunks of a PNG file (empty where it has none or is not a PNG)."""
    from PIL import Image

    try:
        with Image.open(path) as image:
            return dict(getattr(image, "text", {}))
    except OSError:
        return {}


def write_gif(path: str | Path, video: np.ndarray, *, fps: float = 8.0) -> Path:
    """Write a ``(T, H, W)`` video in [0, 1] as a looping GIF preview."""
    import imageio.v3 as iio

    frames = np.clip(np.round(np.asarray(video) * 255.0), 0, 255).astype(np.uint8)
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, frames, extension=".gif", duration=1000.0 / fps, loop=0)
    return Path(path)


def read_array(name: str, path: Path) -> np.ndarray:
    """An ``.npy`` array or an image file's pixels, else a ParameterError naming ``name``."""
    try:
        if path.suffix.lower() == ".npy":
            return np.asarray(np.load(path, allow_pickle=False))
        import imageio.v3 as iio

        return np.asarray(iio.imread(path))
    except (OSError, ValueError, SyntaxError) as err:  # what numpy and imageio raise for unreadable files
        kind = "a NumPy .npy file" if path.suffix.lower() == ".npy" else "an image file"
        raise ParameterError(name, str(path), f"could not be read as {kind} ({err})") from None
