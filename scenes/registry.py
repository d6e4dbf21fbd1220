"""Scene registry: procedural scenes by name, dataset videos (``cacti:drop40``), video files by path."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from physics._validate import (
    ParameterError,
    check_choice,
    check_int,
    check_known_options,
    check_positive,
    keyword_options,
)

from . import photo, procedural
from .data import DATASETS, is_data_name, pinned_data_path
from .loaders import FRAME_SUFFIXES, VIDEO_SUFFIXES, load_video

#: Name -> generator ``(size, frames, *, seed=0, **options) -> (T, H, W) float32``.
SCENES: dict[str, Callable[..., np.ndarray]] = {
    "fan": procedural.fan,
    "spinner": procedural.spinner,
    "lightning": procedural.lightning,
    "bars": procedural.bars,
    "moving_disc": procedural.moving_disc,
    "static_blocks": procedural.static_blocks,
    "photo": photo.photo,
}

_PATH_SUFFIXES = {".mat", ".npy", *VIDEO_SUFFIXES, *FRAME_SUFFIXES}

#: The options of a video file or dataset video in a run's ``scene.options`` or a study's
#: scene table (:func:`scenes.load_video`'s, but the size and frames the run sets and
#: ``start``, which is ``scene.start``), with their defaults.
VIDEO_OPTIONS = keyword_options(load_video, exclude=("size", "frames", "start"))


def check_video_options(name: str, options: dict, *, prefix: str = "options") -> dict:
    """Return ``options`` if video ``name`` takes them (:data:`VIDEO_OPTIONS`) with allowed values,
    else a ParameterError naming the first other as ``prefix.key``; the file is not read."""
    check_known_options(f"the video {name!r}", options, VIDEO_OPTIONS, prefix=prefix)
    if options.get("white_level") is not None:
        check_positive(f"{prefix}.white_level", options["white_level"])
    variable = options.get("variable")
    if variable is not None and (not isinstance(variable, str)
                                 or not (str(name).lower().endswith(".mat") or is_data_name(name))):
        raise ParameterError(f"{prefix}.variable", variable, "the name of an array of a .mat video")
    return options


def list_scenes() -> list[str]:
    """Names of the procedural scenes and of the dataset videos (``cacti:drop40``, ...), sorted."""
    return sorted(SCENES) + sorted(f"{d}:{v}" for d, dataset in DATASETS.items() for v in dataset.files)


def scene_options(name: str) -> dict:
    """The options of procedural scene ``name`` (its generator's keyword-only parameters but
    ``seed``) with their defaults."""
    check_choice("scene", name, SCENES)
    return keyword_options(SCENES[name], exclude=("seed",))


#: The frame size and count a scene's options are tried at (:func:`check_scene_options`).
_PROBE_SIZE, _PROBE_FRAMES = (16, 16), 2


def check_scene_options(name: str, options: dict, *, prefix: str = "options", values: bool = True) -> dict:
    """Return ``options`` if procedural scene ``name`` takes every one of them with an allowed value,
    else a ParameterError naming the first other (``prefix``: its dotted prefix in the message,
    e.g. ``scene.options``).

    With ``values`` the values are checked by the generator itself on a 16 x 16, two-frame
    scene (once per options), so a study refuses a bad one before its first point, not when
    the point runs; :func:`load_scene`, which runs the generator next, checks the names only.
    """
    check_known_options(f"scene {name!r}", options, scene_options(name), prefix=prefix)
    if values and options:
        err = _probe_error(name, options)
        if err is not None and err.name in options:
            raise ParameterError(f"{prefix}.{err.name}", err.value, err.allowed)
    return options


_PROBED: dict[str, ParameterError | None] = {}
""":func:`_probe_error`'s answers, by scene and options (a study builds many configurations of one scene)."""


def _probe_error(name: str, options: dict) -> ParameterError | None:
    """The ParameterError of scene ``name`` with ``options`` on the probe size, or None."""
    key = json.dumps([name, options], sort_keys=True, default=repr)
    if key not in _PROBED:
        try:
            SCENES[name](_PROBE_SIZE, _PROBE_FRAMES, **options)
            _PROBED[key] = None
        except ParameterError as err:
            _PROBED[key] = err
    return _PROBED[key]


def _looks_like_path(text: str) -> bool:
    path = Path(text)
    return path.exists() or path.suffix.lower() in _PATH_SUFFIXES or len(path.parts) > 1


def _absolute(path, base) -> str:
    """``path`` absolute: a relative one from ``base`` where it exists there, else from the working folder."""
    path = Path(path).expanduser()
    if not path.is_absolute() and base is not None and (Path(base) / path).exists():
        path = Path(base) / path
    return str(path.resolve())


def absolute_scene(name: str, base=None) -> str:
    """``name`` as a configuration should save it: a procedural or dataset name as is, a video
    path absolute, so that the configuration reruns from any folder. A relative path is taken
    from ``base`` (a configuration file's folder) where it exists there, else from the working
    folder."""
    if not name.strip() or name in SCENES or is_data_name(name) or not _looks_like_path(name):
        return name
    return _absolute(name, base)


def absolute_files(name: str, options: dict, base=None) -> tuple[str, dict]:
    """A scene's name and options as a configuration should save them: its video path and the
    ``photo`` scene's image file absolute (:func:`absolute_scene`), so that it reruns from any folder."""
    name = absolute_scene(name, base)
    image = photo.image_file(options.get("image")) if name == "photo" else None
    if image is not None:
        options = {**options, "image": _absolute(image, base)}
    return name, options


def scene_files(name: str, options: dict) -> list[Path]:
    """The files a scene reads, whose content a result depends on: a video's (not a dataset's,
    pinned by its hash), the ``photo`` scene's image file; none for a procedural scene."""
    if name in SCENES:
        image = photo.image_file(options.get("image")) if name == "photo" else None
        return [] if image is None else [image]
    return [] if is_data_name(name) else [Path(name)]


def load_scene(
    name_or_path, *, size=None, frames: int | None = None, seed: int = 0, **options
) -> np.ndarray:
    """A procedural scene by name, or a video from a file or folder.

    Parameters
    ----------
    name_or_path : str or path-like
        A name from :func:`list_scenes` (a procedural scene, or a dataset video such as
        ``"cacti:drop40"``, see :mod:`scenes.data`), or a path accepted by
        :func:`scenes.load_video`.
    size : (H, W), int or str such as ``"256x256"``
        Frame size in pixels; required for procedural scenes, ``None`` keeps a file's size.
    frames : int
        Number of frames T; required for procedural scenes, ``None`` takes all of a file.
    seed : int
        Seed of a procedural scene; ignored for files (they are deterministic).
    **options
        Passed on to the generator (e.g. ``blades=3`` for ``fan``) or to
        :func:`scenes.load_video` (e.g. ``start=10``).

    Returns
    -------
    video : (T, H, W) ndarray of float32 in [0, 1]
    """
    if isinstance(name_or_path, str) and not name_or_path.strip():
        raise ParameterError("scene", name_or_path, "a scene name or a video path, not an empty name")
    if isinstance(name_or_path, str) and name_or_path in SCENES:
        if size is None:
            raise ParameterError("size", size, f"procedural scene {name_or_path!r} needs a size (H, W)")
        if frames is None:
            raise ParameterError(
                "frames", frames, f"procedural scene {name_or_path!r} needs a frame count"
            )
        check_scene_options(name_or_path, options, values=False)
        return SCENES[name_or_path](size, frames, seed=check_int("seed", seed, low=0), **options)
    if not isinstance(name_or_path, (str, Path)):
        raise ParameterError("name_or_path", name_or_path, "expected a scene name or a path")
    check_known_options("a video file", options, keyword_options(load_video, exclude=("size", "frames")),
                        prefix="options")
    if is_data_name(name_or_path):
        return load_video(pinned_data_path(name_or_path), size=size, frames=frames, **options)
    if not _looks_like_path(str(name_or_path)):
        raise ParameterError(
            "scene",
            name_or_path,
            "not a known scene name or an existing path; scenes: " + ", ".join(list_scenes()),
        )
    return load_video(name_or_path, size=size, frames=frames, **options)
