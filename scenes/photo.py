"""Dynamic scenes from photographs: motions a COSUP camera meets.

``photo(size, frames, *, image, motion, speed)`` moves a grey photograph (one that
scikit-image ships, ``skimage.data``: ``camera``, ``astronaut``, ``coffee``, ``brick``,
``grass``, ``moon``, ``coins``, ...; or an image file of your own) through one kind of
motion, frame k at time k:

- ``pan``: translation by ``speed`` pixels per frame, 30 degrees below the +x axis (the
  content moves right and down: (dx, dy) = speed (cos 30, sin 30));
- ``rotate``: rotation about the centre by ``speed`` degrees per frame, clockwise on the
  image (rows down);
- ``zoom``: scaling about the centre by ``1 + speed`` per frame (``speed = 0.01``: 1 %);
- ``deform``: a smooth sinusoidal displacement field of amplitude ``speed`` pixels,
  travelling one wavelength every 16 frames (non-rigid motion);
- ``flash``: the static image times ``(1 + speed sin(2 pi k / 8)) / (1 + speed)`` (a source
  flashing with a period of 8 frames, no motion; at most the static image's brightness);
- ``occlusion``: the static image behind a dark bar sweeping across at ``speed`` px/frame.

The photograph is first cropped to the frame's aspect ratio and resized to twice the
frame size, the motion applied there (bilinear), then each frame is box-filtered down,
so motion and edges stay anti-aliased. Values are in [0, 1]. Where a motion brings in
content from beyond the crop (a pan's leading edges, a rotation's corners, a zoom out) it
is the crop mirrored at its edge, which moves against the motion: a pan of ``speed`` px
per frame over T frames fills a band of ``speed T`` px so; score motion there with care
(or take a seed's smaller window, whose margins are real content only along one axis).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from physics._validate import ParameterError, check_choice, check_int, check_range, parse_size

from .loaders import FRAME_SUFFIXES, LUMA_WEIGHTS, _read_frame, _unit_scale, _warn_if_few_bits

MOTIONS = ("pan", "rotate", "zoom", "deform", "flash", "occlusion")
_OVERSAMPLE = 2


IMAGES = ("astronaut", "brick", "camera", "cat", "chelsea", "checkerboard", "clock", "coffee", "coins",
          "colorwheel", "grass", "gravel", "horse", "hubble_deep_field", "immunohistochemistry", "logo", "moon",
          "page", "rocket", "text")
"""The photographs of ``skimage.data`` that scikit-image ships in its package (no download)."""


def image_file(image) -> Path | None:
    """The file the ``image`` option names, or None for a photograph of ``skimage.data``."""
    if isinstance(image, str) and image not in IMAGES and Path(image).suffix.lower() in FRAME_SUFFIXES:
        return Path(image)
    return None


def _grey_image(name: str, white_level: float | None = None) -> np.ndarray:
    """A photograph of ``skimage.data`` scaled to a maximum of 1, or an image file scaled like
    a video frame (:mod:`scenes.loaders`: by its dtype or ``white_level``, colour to Rec. 709 luma)."""
    if image_file(name) is not None:
        if not Path(name).is_file():
            raise ParameterError("image", name, f"an existing image file, or a photograph of skimage.data: "
                                 f"{', '.join(IMAGES)}")
        stored = _read_frame(Path(name), raw=white_level is not None)  # colour: luma of the stored values
        if white_level is not None:
            return np.clip(_unit_scale(stored, raw=True) / white_level, 0.0, 1.0)
        _warn_if_few_bits(stored, name)
        return np.clip(_unit_scale(stored), 0.0, 1.0)
    if white_level is not None:
        raise ParameterError("white_level", white_level, "only with an image file of your own (a photograph of "
                             "skimage.data is scaled to its maximum)")
    import skimage.data

    if not isinstance(name, str) or name not in IMAGES:
        raise ParameterError("image", name, f"a photograph of skimage.data ({', '.join(IMAGES)}) or the path of a "
                             f"{'/'.join(FRAME_SUFFIXES)} image file")
    image = np.asarray(getattr(skimage.data, name)(), dtype=np.float64)
    if image.ndim == 3:
        image = image[..., :3] @ np.array(LUMA_WEIGHTS)
    return image / (image.max() or 1.0)


def photo(
    size,
    frames: int,
    *,
    seed: int = 0,
    image: str = "camera",
    motion: str = "pan",
    speed: float = 1.0,
    white_level: float | None = None,
) -> np.ndarray:
    """A photograph in motion (module docstring).

    Parameters
    ----------
    size : (H, W), int or str
        Frame size in pixels.
    frames : int
        Number of frames T.
    seed : int
        0: the central crop of the photograph; another seed: a random window of 90 % of
        that crop's size (the motions themselves are deterministic).
    image : str
        A photograph of ``skimage.data`` (:data:`IMAGES`), or the path of a ``.png``,
        ``.tif`` or ``.exr`` image file (grey or colour, scaled by its dtype).
    motion : {'pan', 'rotate', 'zoom', 'deform', 'flash', 'occlusion'}
    speed : float
        Pixels per frame (``pan``, ``occlusion``), degrees per frame (``rotate``), the
        relative scale change per frame (``zoom``, > -1), the amplitude in pixels
        (``deform``) or of the brightness modulation (``flash``, in [0, 1]).
    white_level : float, optional
        The stored value of an image file that maps to 1 (4095 for 12-bit data in a 16-bit
        file); by default its dtype's maximum, with a warning where uint16 data fit in
        fewer bits (as a video's, :func:`scenes.load_video`).

    Returns
    -------
    (T, H, W) ndarray of float32
    """
    from skimage.transform import resize, warp

    height, width = parse_size("size", size)
    frames = check_int("frames", frames, low=1)
    check_int("seed", seed, low=0)
    check_choice("motion", motion, MOTIONS)
    speed = check_range("speed", speed, -1e3, 1e3)
    if motion == "flash":
        check_range("speed", speed, 0.0, 1.0)
    if motion == "zoom" and frames > 1 and speed <= -1.0:
        # a scale of (1 + speed) per frame: at -1 the image vanishes, below it flips
        raise ParameterError("speed", speed, "a relative scale change per frame > -1 for motion 'zoom'")
    if white_level is not None:
        check_range("white_level", white_level, 1e-12, math.inf)
    source = _grey_image(image, white_level)
    rows, cols = source.shape
    # crop to the frame's aspect ratio, then the oversampled working size
    if cols * height > rows * width:
        crop = (rows, max(1, round(rows * width / height)))
    else:
        crop = (max(1, round(cols * height / width)), cols)
    if seed:
        crop = (max(1, round(0.9 * crop[0])), max(1, round(0.9 * crop[1])))
        rng = np.random.default_rng(seed)
        top, left = int(rng.integers(0, rows - crop[0] + 1)), int(rng.integers(0, cols - crop[1] + 1))
    else:
        top, left = (rows - crop[0]) // 2, (cols - crop[1]) // 2
    big_h, big_w = _OVERSAMPLE * height, _OVERSAMPLE * width
    base = resize(source[top : top + crop[0], left : left + crop[1]], (big_h, big_w), order=1, anti_aliasing=True)
    centre = np.array([(big_w - 1) / 2, (big_h - 1) / 2])
    yy, xx = np.mgrid[0:big_h, 0:big_w].astype(np.float64)
    out = np.empty((frames, height, width), np.float32)
    for k in range(frames):
        if motion in ("pan", "rotate", "zoom"):
            frame = warp(base, _inverse_map(motion, speed, k, centre), order=1, mode="reflect")
        elif motion == "deform":
            phase = 2 * math.pi * k / 16
            amplitude = _OVERSAMPLE * speed
            dy = amplitude * np.sin(2 * math.pi * xx / big_w * 2 + phase)
            dx = amplitude * np.sin(2 * math.pi * yy / big_h * 2 + phase)
            frame = warp(base, np.array([yy - dy, xx - dx]), order=1, mode="reflect")
        elif motion == "flash":
            frame = base * (1.0 + speed * math.sin(2 * math.pi * k / 8)) / (1.0 + speed)
        else:  # occlusion: a dark bar a sixth of the width wide, entering from the left
            edge = _OVERSAMPLE * speed * k - big_w / 6
            frame = np.where((xx >= edge) & (xx < edge + big_w / 6), 0.05, base)
        out[k] = frame.reshape(height, _OVERSAMPLE, width, _OVERSAMPLE).mean(axis=(1, 3))
    return np.clip(out, 0.0, 1.0)


def _inverse_map(motion: str, speed: float, k: int, centre: np.ndarray):
    """Output (col, row) -> source (col, row) of frame ``k`` for ``warp``."""
    from skimage.transform import AffineTransform, EuclideanTransform, SimilarityTransform

    to_centre = EuclideanTransform(translation=-centre)
    back = EuclideanTransform(translation=centre)
    if motion == "pan":
        shift = _OVERSAMPLE * speed * k * np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
        return EuclideanTransform(translation=-shift)
    if motion == "rotate":
        turn = EuclideanTransform(rotation=-math.radians(speed * k))
        return AffineTransform(matrix=back.params @ turn.params @ to_centre.params)
    scale = SimilarityTransform(scale=(1.0 + speed) ** -k)
    return AffineTransform(matrix=back.params @ scale.params @ to_centre.params)
