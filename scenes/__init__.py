"""Dynamic scenes and video loaders; the bottom layer (imports nothing of ours).

Every video is a float32 ``(T, H, W)`` array in [0, 1] (frame, row, column).

- :func:`load_scene` takes a procedural scene name or a path; :func:`list_scenes`.
- :func:`load_video` reads ``.mat`` (``orig`` (H, W, T)), ``.npy``, image-frame folders
  and GIF/MP4 files, normalises and fits them to a size.
- :mod:`scenes.procedural` holds the generators (``fan``, ``spinner``, ``lightning``,
  ``bars``, ``moving_disc``, ``static_blocks``).
"""

from ._validate import SceneError
from .loaders import fit_size, load_video, normalise
from .registry import SCENES, list_scenes, load_scene

__all__ = [
    "SCENES",
    "SceneError",
    "fit_size",
    "list_scenes",
    "load_scene",
    "load_video",
    "normalise",
]
