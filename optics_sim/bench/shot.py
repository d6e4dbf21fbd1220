"""One bench shot: render -> signal level -> sensor -> dark correction -> calibration -> operator.

One shot of the paper's camera: the DMD shows frame k of the animation (times the
coded aperture) during ``[k, k + 1)`` frame periods, the galvo sweeps continuously, the
relay optics (real doublets, dispersive glass, diffraction) image the DMD onto the
sensor, and the sensor model turns the radiant exposure into a raw frame. A lab
calibration, simulated through the same renderer, maps the frame back to the DMD grid
so that every reconstruction method sees ``(y, operator)`` as with the ideal model.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, replace

import numpy as np

from physics._validate import ParameterError, check_array
from physics.noise import frame_model_error, lit_pixels
from physics.sensor_grid import SensorGridOperator

from ..cache import artifact_cache
from ..radiometry import signal_scale
from ..render.engine import RenderResult, merge_passes
from ..sensor import SensorFrame
from .calibration import Calibration, calibration_for, calibration_key
from .camera import BenchCamera
from .setup import BenchSetup, effective_setup


@dataclass(frozen=True)
class BenchShot:
    """A bench shot and what it was made of.

    Attributes
    ----------
    measurement : (rows, cols) float32 ndarray
        The raw frame in scene units: dark- and offset-corrected, divided by the
        calibrated throughput and the shot's LED scale (and white-balanced on a Bayer
        sensor, :meth:`Calibration.to_scene_units`).
    operator : SensorGridOperator
        The calibrated forward model that explains ``measurement``.
    frame : SensorFrame
        The raw camera frame (DN) and its intermediate images.
    render : RenderResult
        The per-time-step irradiance images.
    calibration : Calibration
    setup : BenchSetup
        The effective setup (every derived setting filled in).
    led_scale : float
        Factor on the LED's configured radiometry that gave ``camera.signal_e``.
    seconds : dict
        Wall time of each stage (``bench_load``, ``render``, ``sensor``, ``calibration``,
        ``operator``; with ``camera.render_noise = 'match'`` also ``model_error``, the
        mask frame of :func:`mask_frame_error`).
    render_noise : dict
        How the render's Monte-Carlo noise entered the frame (:func:`render_noise_report`).
    """

    measurement: np.ndarray
    operator: SensorGridOperator
    frame: SensorFrame
    render: RenderResult
    calibration: Calibration
    setup: BenchSetup
    led_scale: float
    seconds: dict
    render_noise: dict


def take_shot(setup: BenchSetup, video: np.ndarray, mask: np.ndarray, *, seed: int, log=print) -> BenchShot:
    """Take one bench shot of ``video`` (T, H, W) through ``mask`` (H, W) and calibrate.

    Parameters
    ----------
    setup : BenchSetup
        The settings (derived ones are filled in by
        :func:`~optics_sim.bench.setup.effective_setup`).
    video : (T, H, W) ndarray
        Scene in [0, 1].
    mask : (H, W) ndarray
        Coded aperture in [0, 1].
    seed : int
        Seed of the sensor's temporal noise.
    log : callable
        Progress messages.

    Returns
    -------
    BenchShot
        Its ``operator`` blurs with the measured kernels if ``setup.camera.field_psf``, with
        the median Gaussian if it is false or unset (no method is known here; a run resolves
        it for its method, :func:`~optics_sim.bench.setup.field_psf_for`, and
        ``calibration.operator(mask, field_psf=...)`` builds either).
    """

    video, mask = _check_scene(video, mask, setup)
    setup = effective_setup(setup, video.shape[1:], video.shape[0])
    seconds = {}
    tic = time.perf_counter()
    camera = BenchCamera(setup)
    seconds["bench_load"] = time.perf_counter() - tic

    tic = time.perf_counter()
    match = setup.camera.render_noise == "match" and camera.reports_variance
    result, mean_e, variance_e, led_scale = _render(camera, video, mask, match=match)
    seconds["render"] = time.perf_counter() - tic
    if setup.camera.signal_e == 0:
        log(f"camera.signal_e = 0: the LED's own radiometry sets the signal (the pixels' 99th percentile: "
            f"{np.percentile(mean_e, 99):.3g} e-), not a signal level")
    noise = render_noise_report(mean_e, variance_e, "match" if match else "add", result.passes)
    if noise["noise_factor"] is not None:
        hint = " (camera.render_noise = 'match' makes it physical)"
        if match:
            reached = noise["render_variance_ratio"] <= RENDER_VARIANCE_TARGET * 1.05
            hint = "" if reached else (f" ('match' not reached in the {setup.camera.max_render_passes} pass(es) "
                                       "this quality allows: raise camera.quality or camera.max_render_passes)")
        log(f"render noise: {result.passes} pass(es), its variance {noise['render_variance_ratio']:.2f} of the "
            f"shot noise's; the frame's photon noise {noise['noise_factor']:.2f} x the physical{hint}")

    tic = time.perf_counter()
    exposure_s = setup.exposure.exposure_s
    frame = camera.sensor.expose_electrons(mean_e, exposure_s=exposure_s, rng=seed,
                                           render_variance_e=variance_e if match else None)
    cfg = setup.sensor
    dark = camera.sensor.dark_rate_e_per_s(mean_e.shape, frame.origin_px) * exposure_s
    linear_e = (frame.dn.astype(np.float64) - cfg.offset_dn) / cfg.system_gain_dn_per_e - dark
    seconds["sensor"] = time.perf_counter() - tic

    tic = time.perf_counter()
    # the shot's quality goes with its calibration, so that the saved calibration.npz
    # rebuilds this operator (optics-sim reconstruct --calibration)
    calibration = replace(calibration_for(camera, log=log),
                          operator_density=setup.camera.operator_density)
    seconds["calibration"] = time.perf_counter() - tic
    log(
        f"calibration: {calibration.magnification_px:.4f} sensor px per DMD px, shear "
        f"{calibration.geometry.shear_per_frame[1]:.4f} px/frame, residual {calibration.residual_px:.3f} px"
    )

    tic = time.perf_counter()
    field_psf = setup.camera.operator_options["field_psf"]
    operator = calibration.operator(mask, field_psf=field_psf)
    seconds["operator"] = time.perf_counter() - tic
    if match:
        # With the physical noise the operator's own error is no longer small beside it,
        # and the expansion's damping must know it (docs/benchmarks.md).
        tic = time.perf_counter()
        operator.model_error = mask_frame_error(camera, calibration, operator, mask,
                                                passes=mask_frame_passes(result.passes))
        seconds["model_error"] = time.perf_counter() - tic
        # kept with the calibration as a lab's mask frame is
        calibration = calibration.with_model_error(mask, operator.model_error, field_psf=field_psf)
        log(f"operator's own error on a uniform scene through the mask: {operator.model_error:.2%} of the signal")
    measurement = calibration.to_scene_units(linear_e, scale=led_scale)
    return BenchShot(measurement, operator, frame, result, calibration, setup, led_scale, seconds, noise)


def _render(camera: BenchCamera, video: np.ndarray, mask: np.ndarray, *, match: bool):
    """The shot's render at its signal level, with the passes ``match`` (``camera.render_noise``) asks for.

    Returns the render, its expected electrons and their Monte-Carlo variance (None where
    the engine reports none) at the shot's signal level, and that level's factor on the
    LED's configured radiometry.
    """
    from tqdm import tqdm

    cfg = camera.setup.camera

    # A Bayer frame's level is its green pixels' (docs/sensor.md): the other channels at the green
    # ones' yield, so that the smoothing that chooses the brightest does not mix the channels in
    # (it read 1.58 times the level on a GBRG mosaic)
    yields = np.broadcast_to(camera.electrons_per_j_mm2, camera.channels.shape)
    main = yields[camera.channels == (1 if camera.setup.sensor.cfa != "none" else 0)].mean()

    def level(mean_e):
        return signal_scale(mean_e * (main / yields), cfg.signal_e) if cfg.signal_e > 0 else 1.0

    # 'match' first renders two passes: their scatter scales the rays' variance estimate,
    # which the stratified rays can make far too high (10 times for ideal optics).
    first = min(2, cfg.max_render_passes) if match else 1
    with tqdm(total=len(camera.timeline), desc="render", unit="step", disable=None, leave=False) as bar:
        result, mean_e = camera.render_shot(video, mask, progress=lambda done, total: bar.update(1), passes=first)
        scale = level(mean_e)
        if match:
            passes = render_passes(mean_e * scale, camera.electrons_variance(result) * scale**2 * first,
                                   cfg.max_render_passes)
            if passes > first:
                bar.reset(total=len(camera.timeline))
                more, _ = camera.render_shot(video, mask, progress=lambda done, total: bar.update(1),
                                             passes=passes - first, first_pass=first)
                result = merge_passes(result, more)
                mean_e = camera.electrons(result)
                scale = level(mean_e)
    variance_e = camera.electrons_variance(result)
    return result, mean_e * scale, None if variance_e is None else variance_e * scale**2, scale


def mask_frame_passes(shot_passes: int) -> int:
    """Render passes of a mask frame (:func:`mask_frame_error`, the lab export's) for a shot of
    ``shot_passes``: a quarter of them, at least 2 (their scatter scales the variance estimate)."""
    return max(2, shot_passes // 4)


def mask_frame_electrons(camera: BenchCamera, mask: np.ndarray, *, passes: int) -> tuple[RenderResult, np.ndarray]:
    """A mask frame's render and expected electrons at LED scale 1 (rows, cols): a uniform
    scene shown through ``mask`` for the whole exposure, seeded apart from the shots, in
    another sweep than theirs (:meth:`~optics_sim.bench.camera.BenchCamera.other_sweep`)."""
    video = np.ones((camera.setup.exposure.n_frames, *mask.shape), np.float32)
    return camera.other_sweep(2).render_shot(video, mask, passes=passes, first_pass=1 << 20)


def _check_scene(video, mask, setup: BenchSetup) -> tuple[np.ndarray, np.ndarray]:
    """``video`` (T, H, W) and ``mask`` (H, W) as float32, refused by name unless the DMD can show them."""
    video = check_array("video", video, ndim=3).astype(np.float32, copy=False)
    mask = check_array("mask", mask, ndim=2).astype(np.float32, copy=False)
    if mask.shape != video.shape[1:]:
        raise ParameterError("mask", mask.shape, f"the video's frame shape {video.shape[1:]}")
    for name, array in (("video", video), ("mask", mask)):
        if array.size and (array.min() < 0 or array.max() > 1):
            raise ParameterError(name, f"values in [{array.min():.3g}, {array.max():.3g}]",
                                 "values in [0, 1] (the DMD's pattern)")
    if not (mask > 0).any():
        raise ParameterError("mask", "every mirror off", "at least one open mirror")
    if setup.camera.signal_e > 0 and not (video * mask > 0).any():
        raise ParameterError("video", "no light through the mask", "a scene that the mask lets light through "
                             "(camera.signal_e scales the frame to its brightest pixels)")
    return video, mask


def mask_frame_error(camera: BenchCamera, calibration: Calibration, operator: SensorGridOperator,
                     mask: np.ndarray, *, passes: int) -> float:
    """The calibrated operator's own relative error, measured on a mask frame.

    A lab's mask frame is a uniform scene shown through the coded aperture for a whole
    exposure, averaged over many frames (so without temporal noise, through the pixels'
    PRNU). It is rendered here in ``passes`` passes; :func:`physics.frame_model_error` of it,
    less the render's own variance, is the error. Cached per calibration, mask, operator
    (its forward of the uniform scene: the blur and integration it was built with) and
    passes: it holds for every scene shot through them (on the CACTI videos it was 1.33 %
    for all three, their own misfit 1.34 %).
    """
    model = operator.forward(np.ones((calibration.T, *mask.shape), np.float32))

    def render() -> tuple[np.ndarray, np.ndarray]:
        result, mean_e = mask_frame_electrons(camera, mask, passes=passes)
        return mean_e, camera.electrons_variance(result)

    def measure() -> float:
        # one render serves every operator of this calibration and mask (their blurs compared)
        mean_e, variance_e = artifact_cache(frame_key, render, name="mask-frame")
        prnu = camera.sensor.prnu_gain(mean_e.shape)
        per_electron = calibration.to_scene_units(np.ones(mean_e.shape)).astype(np.float64)
        frame = calibration.to_scene_units(mean_e * prnu)
        return frame_model_error(frame, model, variance_e * (prnu * per_electron) ** 2)

    def digest(array) -> str:
        return hashlib.sha256(np.ascontiguousarray(array, np.float32).tobytes()).hexdigest()

    frame_key = {"calibration": calibration_key(camera.setup), "mask": digest(mask), "passes": passes,
                 "sweep": "other"}
    key = {**frame_key, "operator": digest(model), "lit": "p99"}
    return artifact_cache(key, measure, name="model-error")


#: The render's Monte-Carlo variance that ``camera.render_noise = 'match'`` renders down to,
#: as a fraction of the shot noise's. The variance comes from the rays' sum of squares,
#: scaled to the passes' scatter over the lit pixels, so it is right on average but not
#: pixel by pixel (the rays' stratification helps some pixels more). The photon transfer of
#: two shots was 0.93 at a target of 1 (the render's noise overestimated by 8 % where it
#: is brightest) and 1.006 at 0.5 (tests/bench/test_bench_shot.py).
RENDER_VARIANCE_TARGET = 0.5


def render_passes(mean_e: np.ndarray, variance_e: np.ndarray, max_passes: int) -> int:
    """Render passes (at most ``max_passes``) that bring the Monte-Carlo variance of one pass
    to at most :data:`RENDER_VARIANCE_TARGET` of the shot noise's on 90 % of the lit pixels.

    Parameters
    ----------
    mean_e, variance_e : (rows, cols) ndarray
        Expected electrons and the Monte-Carlo variance (electrons^2) of one pass, at the
        shot's signal level.
    max_passes : int
    """
    lit = lit_pixels(mean_e)
    ratio = float(np.percentile(variance_e[lit] / mean_e[lit], 90)) / RENDER_VARIANCE_TARGET
    return int(min(max(math.ceil(ratio - 1e-9), 1), max_passes))


def render_noise_report(mean_e: np.ndarray, variance_e: np.ndarray | None, mode: str, passes: int) -> dict:
    """How the render's noise enters the shot (``BenchShot.render_noise``; median over the lit pixels).

    ``render_variance_ratio`` is the render's Monte-Carlo variance over the shot noise's
    (None where the engine reports none; with one pass, the rays' own estimate, an upper
    bound); ``noise_factor`` the frame's photon-noise standard deviation over the physical
    one: ``sqrt(max(1, ratio))`` when the sensor draws only the missing shot noise
    (``mode`` ``'match'``), ``sqrt(1 + ratio)`` when it adds it all.
    """
    if variance_e is None:
        return {"mode": mode, "passes": int(passes), "render_variance_ratio": None, "noise_factor": None}
    lit = lit_pixels(mean_e)
    ratio = float(np.median(variance_e[lit] / mean_e[lit]))
    factor = math.sqrt(max(1.0, ratio)) if mode == "match" else math.sqrt(1.0 + ratio)
    return {"mode": mode, "passes": int(passes), "render_variance_ratio": ratio, "noise_factor": factor}
