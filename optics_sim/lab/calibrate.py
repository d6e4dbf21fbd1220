"""Calibration from a lab folder's files, and a raw shot turned into a measurement with it.

The files of a lab folder (:mod:`~optics_sim.lab.manifest`) feed the same
:func:`~optics_sim.bench.calibration.calibrate` that the simulated bench uses: each
capture is the mean of its raw frames, less the mean dark frame, divided by its LED's
relative power, so the captures and the shots share one radiometric scale (DN per unit
of DMD reflectance during one frame window at the shots' LED power).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np

from physics import Geometry, frame_model_error
from physics._validate import ParameterError, check_choice
from physics.noise import estimate_noise

from ..bench.calibration import (
    DISTORTION_MODELS,
    MAX_EDGE_FRACTION,
    MAX_LIGHT_RATIO,
    MAX_SCALE_FACTOR,
    METHOD_VERSION,
    MIN_DOT_LINES,
    Calibration,
    MissingSpots,
    ScaleMismatch,
    calibrate,
    chiral,
    dots_of,
    sparsest_grid,
    within_factor,
)
from ..coded_aperture import mask_identity
from ..config import to_dict
from ..optics.dmd import footprint_samples
from ..sensor.model import SATURATION_NOTE
from .files import clipped_share, frame_statistics, read_pattern
from .manifest import ORIENTATIONS, LabCamera, LabManifest, MaskFrame, Shot, read_manifest, turned

#: The most of a calibration capture's lit pixels that may reach the ADC's top: a clipped
#: open capture scaled the video wrongly (67 % clipped: 11.1 instead of 18.9 dB) and
#: clipped dots widened the fitted blur, with nothing said.
MAX_CLIPPED_SHARE = 0.001

def _refuse_clipped(stats, signal: np.ndarray, camera: LabCamera, name: str, where, remedy: str) -> None:
    """Refuse frames ``stats`` (:class:`~.files.FrameStatistics`) whose lit pixels of ``signal``
    reach the ADC's top in more than :data:`MAX_CLIPPED_SHARE` of them."""
    clipped, share = clipped_share(stats.clipped, signal)
    if share > MAX_CLIPPED_SHARE:
        raise ParameterError(name, where, f"frames below the ADC's top ({2**camera.adc_bits - 1} DN): {clipped} of "
                             f"its lit pixels reach it ({share:.1%}; at most {MAX_CLIPPED_SHARE:.1%}); {remedy}")


#: The most the four pixels of a 2 x 2 cell may differ in their mean over the lit pixels,
#: as a ratio, where they should agree: a monochrome sensor's open capture, or a colour
#: frame white-balanced by its calibration (the LED's one spectrum reaches every colour).
CELL_CONTRAST = 1.5


def _cell_means(image: np.ndarray) -> np.ndarray:
    """The mean of ``image`` over its lit pixels at each of the four places of a 2 x 2 cell, row-major.

    Lit: where the sum over the 2 x 2 cell around a pixel is above half its 99th percentile,
    the same for every place of the cell (a channel's own level would pick its pixels).
    """
    from scipy.ndimage import uniform_filter

    cells = uniform_filter(np.asarray(image, np.float64), size=2, mode="nearest")
    lit = cells > 0.5 * np.percentile(cells, 99)
    rows, cols = np.indices(image.shape)
    return np.array([image[lit & (rows % 2 == i) & (cols % 2 == j)].mean() for i in (0, 1) for j in (0, 1)])


def _uneven(means: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(means)) and means.max() > CELL_CONTRAST * max(means.min(), 1e-12))


#: The most the two green pixels of a Bayer cell may differ in their mean over an open
#: capture's lit pixels, as a ratio: they sit behind the same filter (real sensors' green
#: imbalance is a few per cent), and a cfa of the wrong phase (RGGB for GBRG) calls a red
#: and a blue pixel green and cost 0.14 dB with nothing said.
GREEN_BALANCE = 1.1


def _ratio(a: float, b: float) -> float:
    return max(a, b) / max(min(a, b), 1e-12)


def _check_mosaic(open_signal: np.ndarray, camera: LabCamera) -> None:
    """Refuse a ``camera.cfa`` that the open capture's 2 x 2 cell contradicts.

    A monochrome sensor's four places agree (:data:`CELL_CONTRAST`); a Bayer sensor's two
    greens agree (:data:`GREEN_BALANCE`), which tells the diagonal they lie on (in the
    frames as read, turned by ``camera.orientation``).
    """
    means = _cell_means(open_signal)
    listed = " / ".join(f"{m:.0f}" for m in means)
    cfa = camera.cfa
    if cfa == "none":
        if _uneven(means):
            raise ParameterError("camera.cfa", cfa, f"the sensor's mosaic: the open capture's 2 x 2 cell averages "
                                 f"{listed} DN over its lit pixels, a colour sensor's (cfa = 'GBRG', 'RGGB', "
                                 "'GRBG' or 'BGGR')")
        return
    green = camera.channels(open_signal.shape)[:2, :2].ravel() == 1
    named, other = means[green], means[~green]
    if not np.all(np.isfinite(means)) or _ratio(*named) <= GREEN_BALANCE or _ratio(*other) >= _ratio(*named):
        return
    phases = "'RGGB' or 'BGGR'" if cfa[0] == "G" else "'GBRG' or 'GRBG'"
    raise ParameterError("camera.cfa", cfa, f"the sensor's mosaic: the open capture's 2 x 2 cell averages {listed} "
                         f"DN over its lit pixels; the two it calls green differ {_ratio(*named):.2f} times (at most "
                         f"{GREEN_BALANCE:g}), the other diagonal's {_ratio(*other):.2f} times: a Bayer pattern of "
                         f"the other phase ({phases}; the pattern of the files' top-left 2 x 2 pixels)")


#: How far below 0, in units of one dark frame's noise, a dark-corrected frame's 5th
#: percentile may sit: its unlit pixels are noise about 0 (-1.6 for pure noise), and a
#: dark frame 100 DN too bright put a fifth of a shot's pixels 100 DN below it (-0.8 dB).
DARK_FLOOR_SIGMAS = 4.0


#: How far a dark frame's mean may sit above the dark frames' median: this many times their
#: robust scatter (1.4826 x the median absolute deviation), and at least
#: :data:`DARK_DRIFT_DN`. An open capture or the shot itself listed among 16 darks passed,
#: its light averaged into the dark frame.
DARK_SCATTER_FACTOR = 10.0

#: The least drift of the dark offset allowed between dark frames (DN).
DARK_DRIFT_DN = 2.0


def _check_dark_frames(darks) -> None:
    """Refuse lit frames among three or more dark frames (:data:`DARK_SCATTER_FACTOR`), and the
    brighter of two whose mean levels differ by more than :data:`DARK_DRIFT_DN` (a half-power
    shot beside a real dark calibrated with a residual 20 times the usual)."""
    levels = darks.levels
    if levels.size == 2 and abs(levels[1] - levels[0]) > DARK_DRIFT_DN:
        lit = int(np.argmax(levels))
        raise ParameterError("dark", Path(darks.sources[lit]), f"frames with the LED off: its mean is "
                             f"{levels[lit]:.1f} DN, the other dark frame's {levels[1 - lit]:.1f} DN (at most "
                             f"{DARK_DRIFT_DN:g} DN apart)")
    if levels.size < 3:
        return
    median = float(np.median(levels))
    allowed = max(DARK_DRIFT_DN, DARK_SCATTER_FACTOR * 1.4826 * float(np.median(np.abs(levels - median))))
    lit = np.flatnonzero(levels > median + allowed)
    if lit.size:
        raise ParameterError("dark", Path(darks.sources[lit[0]]), f"frames with the LED off: its mean is "
                             f"{levels[lit[0]]:.1f} DN, the dark frames' median {median:.1f} DN (at most "
                             f"{allowed:.2f} DN above it); {lit.size} of the {levels.size} frames are lit")


#: How far (in the calibration's dark noise) a pixel of given dark frames may stand above the
#: calibration's own dark map, once their common offset is removed, and what share of the
#: pixels may (hot pixels, a longer exposure's dark current); beyond it they hold light.
DARK_LIGHT_SIGMAS = 10.0
DARK_LIGHT_SHARE = 0.05


def _check_darks_against(dark: list[Path], dark_dn: np.ndarray, raw, calibration: Calibration) -> None:
    """Refuse dark frames that are the shot itself, or that hold light: against the calibration's
    dark map (the shot itself gave 9 dB, a half-power shot as the dark 14 dB, without a word)."""
    from scenes import content_fingerprint

    shot = content_fingerprint(raw)
    for path in dark:
        if content_fingerprint(path) == shot:
            raise ParameterError("dark", str(path), f"dark frames (the LED off): this is the shot {Path(raw).name}")
    noise = calibration.dark_noise_dn
    if noise is None or noise <= 0 or dark_dn.shape != calibration.dark_dn.shape:
        return
    excess = dark_dn - calibration.dark_dn
    excess = excess - np.median(excess)
    share = float(np.mean(excess > DARK_LIGHT_SIGMAS * noise))
    if share > DARK_LIGHT_SHARE:
        raise ParameterError("dark", str(dark[0]), f"dark frames (the LED off): {share:.0%} of their pixels stand "
                             f"more than {DARK_LIGHT_SIGMAS:g} times the dark noise ({noise:.2f} DN) above the "
                             f"calibration's dark map (at most {DARK_LIGHT_SHARE:.0%}: hot pixels); they hold light")


def _note_bit_depth(peak_dn: float, camera: LabCamera, log) -> None:
    """Tell ``log`` when the brightest capture is pinned at the top of a smaller ADC than the one
    lab.toml records: a camera of fewer bits recorded as ``adc_bits = 16`` finds none of its
    clipped pixels (they sit at its own top, far below 2**16 - 1)."""
    bits = next((b for b in (8, 10, 12, 14) if peak_dn < 2**b), None)
    # pinned at that smaller ADC's top: clipped there (a dim capture of a real 14-bit camera is not)
    if bits is not None and camera.adc_bits >= bits + 4 and peak_dn >= 2**bits - 1.5:
        log(f"captures: the brightest is pinned at {peak_dn:.0f} DN, the top of a {bits}-bit ADC, under the "
            f"{camera.adc_bits}-bit range lab.toml records (adc_bits): a {bits}-bit camera? Its clipped pixels are "
            f"found at its own top only with adc_bits = {bits}")


def check_dark_level(signal: np.ndarray, noise_dn: float | None, *, name: str, where) -> None:
    """Refuse dark frames brighter than the frame ``signal`` (DN, dark-corrected) was taken at."""
    if noise_dn is None or noise_dn <= 0:
        return
    floor = float(np.percentile(signal, 5))
    if floor < -DARK_FLOOR_SIGMAS * noise_dn:
        raise ParameterError(name, str(where), f"dark frames at its own dark level: after them its 5th percentile "
                             f"is {floor:.1f} DN, below what their noise ({noise_dn:.2f} DN) explains "
                             f"(-{DARK_FLOOR_SIGMAS:g} times it): darks of another offset, exposure or temperature")


def lab_config_hash(manifest: LabManifest) -> str:
    """Hash of what a lab calibration depends on: camera, DMD, design values, the calibration captures."""
    key = {"method_version": METHOD_VERSION, "camera": to_dict(manifest.camera), "dmd": to_dict(manifest.dmd),
           "design": to_dict(manifest.design), "dark": list(manifest.dark),
           "captures": [to_dict(c) for c in manifest.captures], "pixel_flat": list(manifest.pixel_flat)}
    if manifest.mask_frames:
        key["mask_frames"] = [to_dict(m) for m in manifest.mask_frames]
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def calibrate_lab(folder: str | Path, *, flat_smoothing_px: float = 4.0, distortion: str = "auto",
                  log=print) -> Calibration:
    """Calibrate a bench from the files of a lab folder.

    Parameters
    ----------
    folder : path
        A lab folder (``lab.toml``, dark frames, an ``open`` capture and ``dots`` captures
        at frame 0 and at the shots' last frame ``T - 1``; optionally ``pixel_flat``
        frames of the bare sensor, whose per-pixel response the gain then keeps; optionally
        ``mask_frames``, which measure the operator's own error per coded aperture).
    flat_smoothing_px : float
        As :func:`~optics_sim.bench.calibration.calibrate` (px).
    distortion : str
        As :func:`~optics_sim.bench.calibration.calibrate`.
    log : callable
        Where notes go (a dots pattern calibrated although its spots fill their windows).

    Returns
    -------
    Calibration
        With ``dark_dn`` (the mean dark frame), ``camera`` and, from mask frames,
        ``model_errors`` (:func:`mask_frame_errors`); ``T`` is the last dots capture's
        frame + 1; ``throughput`` is in DN per unit scene value.

    Notes
    -----
    Dots whose spots fill their windows are refused (``DotsTooClose``: show them further
    apart), unless the pattern is already the sparsest grid
    (:func:`~optics_sim.bench.calibration.sparsest_grid`, as a simulated calibration of a
    small region keeps it). Each refusal of the files names its parameter (docs/lab.md).
    """
    check_choice("distortion", distortion, ("auto", *DISTORTION_MODELS))
    folder = Path(folder)
    manifest = read_manifest(folder)
    _check_captures(manifest)
    camera, dmd = manifest.camera, manifest.dmd
    darks = frame_statistics([folder / f for f in manifest.dark], camera, name="dark")
    dark, dark_variance = darks.mean, darks.variance
    # One dark frame has no scatter: its pixel-to-pixel noise (read noise and DSNU) stands in.
    dark_noise = (estimate_noise(dark) if dark_variance is None
                  else float(np.sqrt(np.median(dark_variance) * darks.frames)))
    _check_dark_frames(darks)
    captures, peak = {}, 0.0
    dot_frames = sorted(c.frame for c in manifest.captures if c.kind == "dots")
    if unused := [frame for frame in dot_frames if frame not in (0, dot_frames[-1])]:
        log(f"calibration: the dots captures at frames {unused} are not used, nor read (the calibration reads "
            f"frames 0 and T - 1 = {dot_frames[-1]})")
    for capture in manifest.captures:
        if capture.kind == "dots" and capture.frame in unused:
            continue
        pattern = read_pattern(folder / capture.pattern, dmd.shape, name=f"{capture.kind} pattern")
        if capture.kind == "open" and not np.all(pattern > 0):
            raise ParameterError("open pattern", capture.pattern, "every mirror on")
        stats = frame_statistics([folder / f for f in capture.files], camera, name=f"{capture.kind} capture")
        if stats.mean.shape != dark.shape:
            raise ParameterError(f"{capture.kind} capture", capture.files[0],
                                 f"frames of the dark frames' {dark.shape[0]} x {dark.shape[1]} pixels")
        signal = stats.mean - dark
        check_dark_level(signal, dark_noise, name=f"{capture.kind} capture", where=capture.files[0])
        # a clipped flat is a wrong flat field and scale, clipped dots wrong centroids and blur
        _refuse_clipped(stats, signal, camera, f"{capture.kind} capture", capture.files[0],
                        "take it at a lower LED power (and state it: led_relative_power) or exposure")
        captures[capture.kind, capture.frame] = (pattern, signal / capture.led_relative_power, capture.frames)
        peak = max(peak, float(stats.mean.max()))
    _note_bit_depth(peak, camera, log)
    pixel_response = None
    if manifest.pixel_flat:
        stats = frame_statistics([folder / f for f in manifest.pixel_flat], camera, name="pixel flat")
        if stats.mean.shape != dark.shape:
            raise ParameterError("pixel flat", manifest.pixel_flat[0],
                                 f"frames of the dark frames' {dark.shape[0]} x {dark.shape[1]} pixels")
        flat = stats.mean - dark
        _refuse_clipped(stats, flat, camera, "pixel flat", manifest.pixel_flat[0], "a clipped pixel's response is "
                        "flattened")
        if np.any(flat <= 0):
            raise ParameterError("pixel flat", manifest.pixel_flat[0], "frames lit above the dark level everywhere")
        # Within each colour channel: the light's spectrum on the bare sensor is not the LED's.
        channels = camera.channels(dark.shape)
        pixel_response = flat / np.array([flat[channels == c].mean() if np.any(channels == c) else 1.0
                                          for c in range(int(channels.max()) + 1)])[channels]
    if ("open", 0) in captures:
        _check_mosaic(captures["open", 0][1], camera)
    if ("open", 0) not in captures or 0 not in dot_frames:
        raise ParameterError("lab.toml captures", [f"{k}@{f}" for k, f in captures],
                             "an 'open' and a 'dots' capture at frame 0")
    T = dot_frames[-1] + 1
    flat_frames = captures["open", 0][2]
    for k, shot in enumerate(manifest.shots):
        if shot.T != T:
            raise ParameterError(f"lab.toml shots[{k}].T", shot.T, f"the T of the dots captures (their last frame "
                                 f"{T - 1} + 1 = {T}): the calibration is of the shots' sweep")
    period = dmd.frame_period_s

    def capture(pattern, t_start_s, t_end_s):
        frame = int(round(t_start_s / period))
        kind = "open" if np.all(pattern > 0) else "dots"
        if (kind, frame) not in captures:
            raise ParameterError("lab.toml captures", f"no {kind!r} capture at frame {frame}",
                                 f"'dots' captures at frames 0 and T - 1 = {T - 1}")
        return captures[kind, frame][1]

    dots_pattern = captures["dots", 0][0]
    if T > 1 and not np.array_equal(captures["dots", T - 1][0] > 0, dots_pattern > 0):
        raise ParameterError("dots pattern", f"frame {T - 1}", "the same dots as at frame 0")
    design = manifest.design
    spec = dmd.config()
    check = MAX_EDGE_FRACTION
    dots = dots_of(dots_pattern, dmd.shape)
    if not chiral(dots):
        log("calibration: the dots pattern looks the same mirrored or rotated by 180 degrees, so a camera "
            "mirrored or rotated against the DMD calibrates as well as a right one (and gives a mirrored video): "
            "a pattern without one corner dot tells them apart")
    if sparsest_grid(dots):
        check = None
        log(f"calibration: the dots lie on at most {MIN_DOT_LINES} rows or columns, the sparsest calibration "
            "grid: kept even where their spots fill their windows")
    def calibrated(flips=(False, False), oriented=camera, sweep=design.sweep_px_per_frame):
        """The calibration of the captures turned by ``flips`` as ``oriented`` would read them,
        looked for with the design's sweep ``sweep`` (px per frame)."""
        return calibrate(
            lambda pattern, t0, t1: turned(capture(pattern, t0, t1), flips),
            dmd_shape=dmd.shape,
            T=T,
            sensor_shape=dark.shape,
            frame_period_s=period,
            t0_s=0.0,
            nominal=_nominal_geometry(turned(captures["dots", 0][1], flips), dots, manifest, sweep),
            fill_factor=math.sqrt(dmd.fill_factor),
            config_hash=lab_config_hash(manifest),
            dot_pattern=dots_pattern,
            distortion=distortion,
            footprint_samples=footprint_samples(spec),
            flat_smoothing_px=flat_smoothing_px,
            channels=oriented.channels(dark.shape),
            pixel_response=None if pixel_response is None else turned(pixel_response, flips),
            max_edge_fraction=check,
            max_light_ratio=MAX_LIGHT_RATIO,
            flat_frames=flat_frames,
        )

    try:
        calibration = calibrated()
    except MissingSpots:
        # A mirrored camera: which orientation finds every spot, swept along the columns (the
        # design's sweep may have been written for the frames as stored or as turned).
        own = ORIENTATIONS[camera.orientation]
        for name, flips in ORIENTATIONS.items():
            relative = (own[0] != flips[0], own[1] != flips[1])
            for sweep in dict.fromkeys((design.sweep_px_per_frame, -design.sweep_px_per_frame)):
                if name == camera.orientation and sweep == design.sweep_px_per_frame:
                    continue
                try:
                    trial = calibrated(relative, dataclasses.replace(camera, orientation=name), sweep)
                except ParameterError:
                    continue
                rows, cols = trial.geometry.shear_per_frame
                if T > 1 and sweep != 0 and not (0.5 < cols / sweep < 2 and abs(rows) < 0.25 * abs(cols)):
                    continue  # spots found, but not swept as the design sweeps them (a camera turned by 90 degrees)
                raise ParameterError("camera.orientation", camera.orientation, f"the orientation of the camera's "
                                     f"frames against the DMD: with {name!r} and design.sweep_px_per_frame = "
                                     f"{sweep:.4g} (as the turned frames see it) every dot shown finds its spot: "
                                     "the camera is mirrored or turned against the DMD") from None
        raise ParameterError("camera.orientation", camera.orientation, "an orientation in which every dot shown "
                             "finds its spot and the sweep runs along the columns: none of 'none', 'flip_lr', "
                             "'flip_ud', 'rot180' does (a camera turned by 90 degrees: rotate its files; dead "
                             "mirrors; or a design geometry that misplaces the dots)") from None
    except ScaleMismatch as err:
        raise ParameterError("design.magnification_px", design.magnification_px,
                             f"within a factor {MAX_SCALE_FACTOR:g} of what the dots measure ({err.fitted:.4g} "
                             "sensor px per DMD pitch), or else the dots were not found where the design puts "
                             "them (spots merged or off the sensor)") from None
    if design.sweep_px_per_frame != 0 and T > 1:
        measured = calibration.geometry.shear_per_frame[1]
        if abs(measured) < 0.1 * abs(design.sweep_px_per_frame):
            raise ParameterError("lab.toml captures", f"dots at frame {T - 1}", f"a capture of frame T - 1 = "
                                 f"{T - 1}, whose dots the sweep moved: these sit where frame 0's do ({measured:.3f} "
                                 "px per frame; taken at frame 0, or with the galvo still)")
        if not 0.5 < measured / design.sweep_px_per_frame < 2:
            raise ParameterError("design.sweep_px_per_frame", design.sweep_px_per_frame,
                                 f"within a factor 2 of the measured sweep ({measured:.3f} px per frame)")
    if (negative := int(np.count_nonzero(calibration.gain < 0))):
        # the captures less the darks went below zero: reconstruct refused the gain, under its own name
        raise ParameterError("dark", manifest.dark[0], f"frames with the LED off, darker than every capture: less "
                             f"them, the open capture is negative at {negative} pixels (a lit frame among them?)")
    calibration = dataclasses.replace(calibration, dark_dn=dark.astype(np.float32), dark_noise_dn=dark_noise,
                                      camera=to_dict(camera), dmd=to_dict(dmd))
    errors = {m.mask_sha256: mask_frame_errors(folder, m, calibration, manifest,
                                               0.0 if dark_variance is None else dark_variance)
              for m in manifest.mask_frames}
    return dataclasses.replace(calibration, model_errors=errors or None)


def mask_frame_errors(folder: Path, frame: MaskFrame, calibration: Calibration, manifest: LabManifest,
                      dark_variance: np.ndarray | float) -> dict[str, float]:
    """The calibrated operator's relative error on one mask frame, with either blur of
    :meth:`~optics_sim.bench.calibration.Calibration.operator`: ``{"median_psf": e, "field_psf": e}``.

    The frame (:func:`mask_frame_image`) against the operator's image of a uniform scene
    (:func:`physics.frame_model_error`); the variance of the two means (the frames' and the
    dark frames' scatter over their counts) is the noise that it discounts.
    """
    mask, image, noise = mask_frame_image(folder, frame, calibration, manifest, dark_variance=dark_variance)
    models = {name: uniform_image(calibration, mask, field_psf=field_psf)
              for name, field_psf in (("median_psf", False), ("field_psf", True))}
    lit = models["median_psf"] > 0.5 * models["median_psf"].max()
    level = float(image[lit].sum() / models["median_psf"][lit].sum())
    if not within_factor(level, 1.0, MAX_LIGHT_RATIO):
        # a wrong power passed as the operator's own error (39 %), and the damping took it
        raise ParameterError("mask_frames.led_relative_power", frame.led_relative_power,
                             f"the mask frame's LED power relative to the shots': its light is {level:.3g} times "
                             f"what the calibration predicts (at most a factor {MAX_LIGHT_RATIO:g} off; its "
                             "exposure must be the shots')")
    return {name: frame_model_error(image, model, noise) for name, model in models.items()}


def mask_frame_image(folder: Path, frame: MaskFrame, calibration: Calibration, manifest: LabManifest, *,
                     dark_variance: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A mask frame's mask, its frames' mean less the dark frame in scene units, and that image's variance.

    Returns ``(mask (H, W), image (rows, cols), variance (rows, cols))``: the variance is the
    frames' scatter over their count plus ``dark_variance`` (DN^2, the dark mean's), in
    scene units squared.
    """
    mask = read_pattern(folder / frame.mask, manifest.dmd.shape, name="mask frame's mask")
    if mask_identity(mask) != frame.mask_sha256:
        raise ParameterError("mask_frames.mask_sha256", frame.mask_sha256[:12] + "...",
                             f"the SHA-256 of {frame.mask}'s on/off state ({mask_identity(mask)[:12]}...)")
    if frame.T != calibration.T:
        raise ParameterError("mask_frames.T", frame.T, f"the calibration's T = {calibration.T} (its last dots "
                             "frame + 1)")
    mean, variance = frame_statistics([folder / f for f in frame.files], manifest.camera, name="mask frame")[:2]
    if variance is None:
        raise ParameterError("mask_frames.files", list(frame.files), "at least two raw frames (their scatter is "
                             "the mean's noise)")
    if mean.shape != tuple(calibration.sensor_shape):
        raise ParameterError("mask frame", frame.files[0], f"frames of the dark frames' "
                             f"{calibration.sensor_shape[0]} x {calibration.sensor_shape[1]} pixels")
    scale = frame.led_relative_power
    per_dn = calibration.to_scene_units(np.ones(mean.shape), scale=scale).astype(np.float64)
    image = calibration.to_scene_units(mean - calibration.dark_dn, scale=scale)
    return mask, image, (variance + dark_variance) * per_dn**2


def uniform_image(calibration: Calibration, mask: np.ndarray, *, field_psf: bool = False) -> np.ndarray:
    """The lab operator's image (rows, cols) of a uniform scene of value 1 through ``mask`` for the whole exposure."""
    return calibration.operator(mask, field_psf=field_psf).forward(
        np.ones((calibration.T, *mask.shape), np.float32))


def _check_captures(manifest: LabManifest) -> None:
    """The open capture from frame 0 (one at a later frame was read and never used), over one
    frame window or the whole exposure (T: the dots' last frame + 1)."""
    last = max((c.frame for c in manifest.captures if c.kind == "dots"), default=None)
    for k, c in enumerate(manifest.captures):
        if c.kind != "open":
            continue
        if c.frame != 0:
            raise ParameterError(f"lab.toml captures[{k}].frame", c.frame, "0 for the 'open' capture (the flat "
                                 "field, from the exposure's start)")
        if last is not None and c.frames not in (1, last + 1):
            raise ParameterError(f"lab.toml captures[{k}].frames", c.frames, f"1, or T = {last + 1} from frame 0 (the "
                                 "whole exposure; T is the dots' last frame + 1)")


def _nominal_geometry(dots_image: np.ndarray, dots: np.ndarray, manifest: LabManifest, sweep: float) -> Geometry:
    """Design geometry placed where the frame-0 capture of the ``dots`` (N, 2 DMD pixels) lights
    the sensor (their light's centroid against theirs), sweeping ``sweep`` sensor px per frame
    (the design's, or the design's reversed)."""
    dmd, design = manifest.dmd, manifest.design
    s = design.magnification_px
    s_row = s * dmd.row_spacing
    diamond = dmd.layout == "diamond"
    light = np.clip(dots_image - np.median(dots_image), 0.0, None)
    cores = int(np.count_nonzero(light > 0.5 * light.max())) if light.max() > 0 else 0
    if cores < 4:
        raise ParameterError("dots capture at frame 0", f"{cores} pixels above half its peak",
                             "at least 4: dots that light the sensor")
    # The spots' light only: on a sparse frame the background's noise would pull the centroid
    # towards the sensor's centre (tens of px on a 714 x 574 frame at 5 DN of noise).
    light = np.where(light > 0.1 * light.max(), light, 0.0)
    ii, jj = np.indices(light.shape)
    ci, cj = float((ii * light).sum() / light.sum()), float((jj * light).sum() / light.sum())
    m = dots[:, 0].astype(float)
    n = dots[:, 1] + (0.5 * (dots[:, 0] % 2) if diamond else 0.0)
    return Geometry(
        matrix=((s_row, 0.0), (0.0, s)),
        offset=(ci - s_row * m.mean(), cj - s * n.mean() - sweep * 0.5),
        shear_per_frame=(0.0, sweep),
        footprint=(math.sqrt(dmd.fill_factor),) * 2,
        diamond=diamond,
    )


def lab_measurement(raw: str | Path, calibration: Calibration, *, dark: list[Path] | None = None,
                    led_relative_power: float = 1.0, log=None) -> np.ndarray:
    """A raw shot in the calibration's scene units: (DN - dark) / (throughput x LED power), float32.

    Parameters
    ----------
    raw : path
        The raw streak frame (one frame; a stack is averaged).
    calibration : Calibration
        A lab calibration (:func:`calibrate_lab`).
    dark : list of paths, optional
        Dark frames to subtract instead of the calibration's.
    led_relative_power : float
        The shot's LED power relative to the calibration's reference.
    log : callable, optional
        Told when the frame is a stack (its mean is taken) and when its pixels reach the
        ADC's top (their light is lost).
    """
    if calibration.camera is None or calibration.dark_dn is None:
        raise ParameterError("calibration", "a simulated calibration",
                             "a lab calibration (optics-sim calibrate) for a raw frame")
    camera = LabCamera(**calibration.camera)
    stats = frame_statistics([raw], camera, name="raw")
    image = stats.mean
    if dark:
        darks = frame_statistics(dark, camera, name="dark")
        _check_dark_frames(darks)
        dark_dn = darks.mean
    else:
        dark_dn = calibration.dark_dn
    for name, shape in (("raw", image.shape), ("dark", dark_dn.shape)):
        if shape != tuple(calibration.sensor_shape):
            raise ParameterError(name, str(raw if name == "raw" else dark[0]),
                                 f"frames of the calibration's {calibration.sensor_shape[0]} x "
                                 f"{calibration.sensor_shape[1]} pixels, got {shape[0]} x {shape[1]}")
    if dark and np.median(dark_dn) > np.median(image):
        raise ParameterError("dark", str(dark[0]), f"dark frames (no light): these are brighter than the shot "
                             f"(median {np.median(dark_dn):.1f} DN against its {np.median(image):.1f})")
    if dark:
        _check_darks_against(dark, darks.mean, raw, calibration)
    signal = image - dark_dn
    check_dark_level(signal, calibration.dark_noise_dn, name="dark" if dark else "raw",
                     where=dark[0] if dark else raw)
    if calibration.colour_response is not None:
        if _uneven(means := _cell_means(signal / calibration.colour_response)):
            raise ParameterError("raw", str(raw), f"a frame of the calibration's colour mosaic: white-balanced, "
                                 f"its 2 x 2 cell averages {' / '.join(f'{m:.3g}' for m in means)} over its lit "
                                 "pixels where they should agree (the sensor region moved by a pixel, or another "
                                 "cfa)")
    if log is not None:
        if stats.frames > 1:
            log(f"raw: the mean of its {stats.frames} frames")
        clipped, share = clipped_share(stats.clipped, signal)
        if share > SATURATION_NOTE:
            log(f"raw: {clipped} of its lit pixels ({share:.1%}) at the ADC's top ({2**camera.adc_bits - 1} DN): "
                "their light is lost and the video there too dark (a lower LED power or exposure keeps it)")
    return calibration.to_scene_units(signal, scale=led_relative_power)


#: How many folders above a raw frame's own are searched for the ``lab.toml`` that lists it
#: (a lab keeps its shots in a subfolder: their record was missed, and the LED power taken as 1).
SHOT_SEARCH_DEPTH = 3


def shot_record(raw: str | Path) -> tuple[Path, LabManifest, Shot | None] | None:
    """The lab folder of a raw frame, its ``lab.toml`` and the shot it lists for the frame.

    The nearest ``lab.toml`` that lists ``raw`` among its shots, in ``raw``'s folder or up
    to :data:`SHOT_SEARCH_DEPTH` folders above; where none lists it, the nearest one, with
    the shot None; None without any. The files it names need not be there: a calibrated
    lab's shots are reconstructed without its calibration captures.
    """
    raw = Path(raw).resolve()
    nearest = None
    for folder in [raw.parent, *raw.parent.parents][: SHOT_SEARCH_DEPTH + 1]:
        if not (folder / "lab.toml").is_file():
            continue
        manifest = read_manifest(folder, check_files=False)
        shot = next((s for s in manifest.shots if (folder / s.file).resolve() == raw), None)
        if shot is not None:
            return folder, manifest, shot
        nearest = nearest or (folder, manifest, None)
    return nearest


CAMERA_IDENTITY = ("cfa", "adc_bits", "alignment", "pixel_pitch_um", "orientation", "exposure_s")
"""What a raw frame and the calibration it is reconstructed with must share (:class:`~.manifest.LabCamera`;
the exposure too: the calibrated throughput is per exposure, and a shot of twice it gave 9 dB)."""

DMD_IDENTITY = ("rows", "cols", "layout", "pitch_um", "fill_factor", "frame_period_s", "row_spacing")
"""What the DMD of a raw frame's ``lab.toml`` and of its calibration must share (:class:`~.manifest.LabDMD`:
the calibrated geometry maps this lattice; the sweep per frame is of this frame period)."""


def check_shot(raw: str | Path, mask: np.ndarray, calibration: Calibration, T: int | None, *,
               log=None) -> tuple[int, float, Path | None]:
    """T and LED power of a raw shot, from the ``lab.toml`` that lists it (:func:`shot_record`);
    refuses contradictions, and tells ``log`` when no ``lab.toml`` lists a lab frame.

    Returns ``(T, led_relative_power, lab_toml)``; ``lab_toml`` the file that lists the shot
    (None where none does).
    """
    raw = Path(raw)
    folder, manifest, recorded = shot_record(raw) or (None, None, None)
    if manifest is not None:
        for part, recorded_part, keys in (("camera", calibration.camera, CAMERA_IDENTITY),
                                          ("dmd", calibration.dmd, DMD_IDENTITY)):
            if recorded_part is None:  # a simulated calibration, or a file from before the record
                continue
            own = dataclasses.asdict(getattr(manifest, part))
            for key in keys:
                if key in recorded_part and own.get(key) != recorded_part[key]:
                    raise ParameterError("calibration", f"{part}.{key} = {recorded_part[key]!r}", f"a calibration "
                                         f"of the {part} that took {raw.name}: its lab.toml records "
                                         f"{part}.{key} = {own.get(key)!r}")
    if tuple(mask.shape) != tuple(calibration.dmd_shape):
        raise ParameterError("mask", mask.shape, f"the calibrated DMD shape {tuple(calibration.dmd_shape)}")
    power = 1.0
    if recorded is not None:
        if mask_identity(mask) != recorded.mask_sha256:
            raise ParameterError("mask", f"sha256 {mask_identity(mask)[:12]}...", f"the mask that lab.toml "
                                 f"records for {raw.name} ({recorded.mask}, sha256 {recorded.mask_sha256[:12]}...)")
        if T is not None and T != recorded.T:
            raise ParameterError("T", T, f"lab.toml records T = {recorded.T} for {raw.name}")
        T, power = recorded.T, recorded.led_relative_power
    elif calibration.camera is not None and log is not None:
        where = f"the lab.toml of {folder} lists no shot {raw.name}" if folder is not None else \
            f"no lab.toml lists {raw.name} as a shot"
        log(f"raw: {where}: T = {calibration.T if T is None else T} and LED power 1 (the calibration's reference) "
            "are taken")
    T = calibration.T if T is None else T
    if T != calibration.T:
        raise ParameterError("T", T, f"the calibration was made for T = {calibration.T} (its last dots frame + 1)")
    return T, power, (folder / "lab.toml" if recorded is not None else None)
