"""Dynamic scenes and video loaders; on the operator contract layer (imports only ``physics``).

Every video is a float32 ``(T, H, W)`` array in [0, 1] (frame, row, column).

- :func:`load_scene` takes a procedural scene name, a dataset video (``cacti:drop40``,
  :mod:`scenes.data`: ``$COSUP_DATA`` or fetched into the user cache) or a path;
  :func:`list_scenes`.
- :func:`load_video` reads ``.mat`` (``orig`` (H, W, T)), ``.npy``, multi-page TIFFs,
  image-frame folders and GIF/MP4 files, normalises them (``white_level``) and fits them
  to a size; :data:`VIDEO_OPTIONS` are the options a video takes in a run or a study.
- :mod:`scenes.procedural` holds the generators (``fan``, ``spinner``, ``lightning``,
  ``bars``, ``moving_disc``, ``static_blocks``).
"""

from physics._validate import ParameterError

from .data import DATASETS, fetch
from .loaders import (
    check_video_path,
    content_fingerprint,
    describe_fit,
    fit_size,
    load_video,
    normalise,
    video_shape,
)
from .registry import (
    SCENES,
    VIDEO_OPTIONS,
    absolute_files,
    absolute_scene,
    check_scene_options,
    check_video_options,
    list_scenes,
    load_scene,
    scene_files,
    scene_options,
)

SceneError = ParameterError
"""A scene parameter, or the content of a video file, is not allowed (the toolkit's one error class)."""

__all__ = [
    "DATASETS",
    "SCENES",
    "SceneError",
    "VIDEO_OPTIONS",
    "absolute_files",
    "absolute_scene",
    "check_scene_options",
    "check_video_options",
    "check_video_path",
    "content_fingerprint",
    "describe_fit",
    "fetch",
    "fit_size",
    "list_scenes",
    "load_scene",
    "load_video",
    "normalise",
    "scene_files",
    "scene_options",
    "video_shape",
]
