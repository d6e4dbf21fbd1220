"""Measurement noise for the ideal model, and a noise estimate of a measurement.

Each draw takes an explicit generator. The physically complete camera model (shot
noise in electrons, read noise, dark current, ADC) is ``optics_sim.sensor``; these are
the ideal model's simple options.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import ParameterError, check_array, check_range

SIGMA_MAX = 1e3
PHOTONS_MAX = 1e12


@dataclass(frozen=True)
class NoiseConfig:
    """Noise added to an ideal measurement.

    Attributes
    ----------
    sigma : float
        Standard deviation of additive Gaussian noise, in units of the scene's full
        scale (the scene is in [0, 1]); 0 disables it; at most 1000.
    photons : float
        Expected photon count for a unit-valued sample; > 0 enables Poisson noise
        (``y ~ Poisson(photons * y) / photons``), 0 disables it; at most 1e12 (the
        Poisson draw of a measurement summing up to 512 frames must stay in range).
    """

    sigma: float = 0.0
    photons: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "sigma", check_range("noise.sigma", self.sigma, 0.0, SIGMA_MAX))
        object.__setattr__(self, "photons", check_range("noise.photons", self.photons, 0.0, PHOTONS_MAX))


#: The largest expected count numpy's Poisson draw takes (its own limit is about 9.2e18).
POISSON_COUNT_MAX = 1e18


def add_noise(y: np.ndarray, config: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """Return a noisy copy of measurement ``y`` ((rows, cols), finite; float32, same shape).

    With ``config.photons`` the negative values of ``y`` count as 0 (no light) before the
    Poisson draw; the Gaussian noise is added after it and is not clipped, so the result
    may be negative, as a camera's offset-subtracted frame is.
    """
    if not isinstance(config, NoiseConfig):
        raise ParameterError("config", config, "a NoiseConfig")
    if not isinstance(rng, np.random.Generator):
        raise ParameterError("rng", rng, "a numpy Generator, e.g. np.random.default_rng(0)")
    out = check_array("y", y, ndim=2).astype(np.float64)
    if config.photons > 0 and (peak := float(out.max(initial=0.0))) * config.photons > POISSON_COUNT_MAX:
        raise ParameterError("noise.photons", config.photons, f"at most {POISSON_COUNT_MAX:g} photons at the "
                             f"measurement's peak ({peak:.3g}): the Poisson draw's range")
    if config.photons > 0:
        out = rng.poisson(np.clip(out, 0, None) * config.photons) / config.photons
    if config.sigma > 0:
        out = out + rng.normal(0.0, config.sigma, size=out.shape)
    return out.astype(np.float32)


def estimate_noise(y: np.ndarray, where: np.ndarray | None = None) -> float:
    """Standard deviation of white noise in an image, from the median absolute Laplacian.

    The 4-neighbour Laplacian of white noise of std s has std ``s * sqrt(20)``; the
    median absolute deviation (times 1.4826) estimates it robustly against edges.

    Parameters
    ----------
    y : (rows, cols) array
    where : (rows, cols) bool array, optional
        The pixels to estimate it on (the Laplacians whose five pixels all lie there):
        a measurement's lit pixels, so that a dark border, whose pixels hold only the
        read noise, does not pull the estimate down. Default: every pixel; also where
        fewer than 9 Laplacians lie there (too few for a median).
    """
    y = check_array("y", y, ndim=2).astype(np.float64)
    if min(y.shape) < 3:
        raise ParameterError("y", y, "an image of at least 3 x 3 pixels")
    lap = 4 * y[1:-1, 1:-1] - y[:-2, 1:-1] - y[2:, 1:-1] - y[1:-1, :-2] - y[1:-1, 2:]
    inside = _laplacians_within(where, y.shape)
    if inside is not None:
        lap = lap[inside]
    return float(1.4826 * np.median(np.abs(lap - np.median(lap))) / np.sqrt(20.0))


def _laplacians_within(where, shape) -> np.ndarray | None:
    """Which Laplacians of an image of ``shape`` have all five pixels in ``where`` ((rows - 2,
    cols - 2) bool), or None: every one (no ``where``, or fewer than 9 within it)."""
    if where is None:
        return None
    where = np.asarray(where, bool)
    if where.shape != tuple(shape):
        raise ParameterError("where", where.shape, f"the shape of y {tuple(shape)}")
    inside = where[1:-1, 1:-1] & where[:-2, 1:-1] & where[2:, 1:-1] & where[1:-1, :-2] & where[1:-1, 2:]
    return inside if inside.sum() >= 9 else None


#: Pixels at least this fraction of an image's 99th percentile are its lit ones
#: (:func:`lit_pixels`).
LIT_FRACTION = 0.1


def lit_pixels(image: np.ndarray) -> np.ndarray:
    """The pixels of ``image`` at least :data:`LIT_FRACTION` of its 99th percentile (bool, its shape)."""
    image = np.asarray(image)
    return image >= LIT_FRACTION * max(float(np.percentile(image, 99)), 1e-30)


def misfit_level(y: np.ndarray, model_error: float = 0.0, where: np.ndarray | None = None,
                 response: np.ndarray | None = None) -> float:
    """The expected misfit (standard deviation per pixel) of a measurement to its model.

    White noise from :func:`estimate_noise` (on the pixels ``where``; default: all, or with
    ``response`` the pixels it lights, :func:`lit_pixels`) and the
    model's own error, ``model_error`` (a fraction of the signal) times the root mean
    square of the lit pixels (:func:`lit_pixels`), added in quadrature. The noise estimate
    sees only the finest scale, where a calibrated model's error (its PSF shape, its
    quadrature of the mirrors and the sweep) hardly shows.

    Parameters
    ----------
    y : (rows, cols) array
        The measurement.
    model_error : float
        The model's relative error, >= 0.
    where : (rows, cols) bool array, optional
        The pixels to estimate the noise on.
    response : (rows, cols) array, optional
        The model's image of a white scene (``A 1``). The noise is then also estimated on
        ``y`` divided by it (and scaled by its median on ``where``), and the smaller of the
        two estimates taken: each reads something else as noise. The plain one reads the
        coded texture that a sharp model puts on the sensor (0.3-0.5 on a noise-free
        measurement of an unblurred multiplexed model, whose expansion it damped 2.5 dB
        below the best; 0.03-0.1 divided), the divided one the amplified noise of weakly
        lit pixels (on bench shots 6-7 % above the plain one). ``where`` must then be
        among its lit pixels.
    """
    y = np.asarray(y, np.float64)
    model_error = check_range("model_error", model_error, 0.0, 1.0)
    flat = y
    if response is not None:
        response = check_array("response", response, ndim=2).astype(np.float64)
        if response.shape != y.shape:
            raise ParameterError("response", response.shape, f"the shape of y {y.shape}")
        lit = lit_pixels(response) if where is None else np.asarray(where, bool)
        enough = _laplacians_within(lit, y.shape) is not None  # (and its shape checked)
        level = float(np.median(response[lit])) if lit.any() else 0.0
        if level <= 0:
            raise ParameterError("response", "no lit pixel", "a model image of a white scene with light")
        if enough:
            # (falling back to every pixel, it would read the zeros put beyond the lit ones)
            flat = np.where(lit, y / np.maximum(response, 1e-12 * level) * level, 0.0)
        where = lit
    noise = estimate_noise(y, where) if flat is y else min(estimate_noise(y, where), estimate_noise(flat, where))
    if not model_error:
        return noise
    lit = lit_pixels(y)
    level = float(np.sqrt(np.mean(y[lit] ** 2))) if lit.any() else 0.0
    return float(np.hypot(noise, model_error * level))


def frame_model_error(frame: np.ndarray, model: np.ndarray, variance: np.ndarray | float = 0.0) -> float:
    """A model's own relative error, from a frame of a known scene and the model's prediction of it.

    The frame is a mean over many exposures (a lab's mask frame: a uniform scene shown
    through the coded aperture), ``variance`` the variance of that mean per pixel (its
    temporal noise). Over the lit pixels of ``model`` (:func:`lit_pixels`), the squared
    misfit less the noise's share, over the frame's power, is the error squared; this is
    the ``model_error`` of :func:`misfit_level`. 0 where the noise explains the misfit.

    Parameters
    ----------
    frame, model : (rows, cols) ndarray
        The measured frame and the model's prediction, in the same units.
    variance : (rows, cols) ndarray or float
        Variance of ``frame``'s noise per pixel (its units squared).

    Returns
    -------
    float
        The relative error, >= 0.
    """
    frame = check_array("frame", frame, ndim=2).astype(np.float64)
    model = check_array("model", model, ndim=2).astype(np.float64)
    variance = check_array("variance", variance, ndim=(0, 2)).astype(np.float64)
    if np.any(variance < 0):
        raise ParameterError("variance", variance if variance.ndim else float(variance), "a noise variance >= 0")
    if frame.shape != model.shape:
        raise ParameterError("frame", frame.shape, f"the model's shape {model.shape}")
    lit = lit_pixels(model)
    power = float(np.sum(frame[lit] ** 2))
    if not lit.any() or power <= 0:
        raise ParameterError("frame", "no signal where the model is lit", "a lit frame of the model's scene")
    if variance.ndim and variance.shape != frame.shape:
        raise ParameterError("variance", variance.shape, f"a float or the frame's shape {frame.shape}")
    variance = np.broadcast_to(variance, frame.shape)
    squared = float(np.sum((frame - model)[lit] ** 2) - np.sum(variance[lit]))
    return float(np.sqrt(max(squared, 0.0) / power))
