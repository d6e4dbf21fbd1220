"""EMVA 1288 photon-transfer analysis of simulated flat fields.

The linear camera model of EMVA 1288 (release 3.1/4.0, section 4) relates the mean
and the temporal variance of the digital signal y (DN) to the mean number of
electrons mu_e:

    mu_y - mu_y.dark = K * mu_e
    sigma_y^2 - sigma_y.dark^2 = K * (mu_y - mu_y.dark)          (photon transfer)
    sigma_y.dark^2 = K^2 * sigma_d^2 + sigma_q^2,  sigma_q^2 = 1/12 DN^2

Temporal statistics come from pairs of frames A, B at each level, so fixed patterns
cancel: ``sigma_y^2 = var(y_A - y_B) / 2``. The gain K is the slope of the photon
transfer curve fitted (through the dark point) from the dark level up to 70 % of
the saturation point, the level at which the temporal variance peaks. The dark
current is the slope of the dark signal against exposure time, divided by K.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from physics._validate import ParameterError, check_array, check_positive, check_range

from .model import Sensor, as_generator

QUANTISATION_VARIANCE_DN2 = 1.0 / 12.0


@dataclass(frozen=True)
class PhotonTransfer:
    """Result of :func:`analyse_photon_transfer`; arrays are one value per level ``(L,)``.

    Attributes
    ----------
    mean_dn : ndarray
        Dark-subtracted mean signal ``mu_y - mu_y.dark`` in DN.
    variance_dn2 : ndarray
        Dark-subtracted temporal variance ``sigma_y^2 - sigma_y.dark^2`` in DN^2.
    fitted : ndarray of bool
        Levels used in the gain fit.
    dark_mean_dn, dark_variance_dn2 : float
        Mean and temporal variance of the dark pair.
    system_gain_dn_per_e : float
        System gain K (``SensorConfig.system_gain_dn_per_e``, not its datasheet
        ``conversion_gain_dn_per_e`` at 10 bit and unity gain).
    read_noise_e : float
        Dark temporal noise sigma_d in electrons (quantisation removed).
    saturation_mean_dn : float
        Dark-subtracted mean at the variance maximum (EMVA saturation point).
    saturation_capacity_e : float
        ``saturation_mean_dn / K``.
    quantum_efficiency : float or None
        ``mu_e / mu_p`` from the fitted levels when photon counts were given.
    violations : tuple of str
        The EMVA 1288 conditions these data break, each with what it biases (empty when
        none): the series does not reach saturation (its last level is then taken for
        it); dark pixels clip at 0 DN (more than 0.5 %: the black level is too low for the
        read noise, which reads low, and K with it); the dark noise is under 0.49 DN
        (quantisation, not the read noise, sets it).
    """

    mean_dn: np.ndarray
    variance_dn2: np.ndarray
    fitted: np.ndarray
    dark_mean_dn: float
    dark_variance_dn2: float
    system_gain_dn_per_e: float
    read_noise_e: float
    saturation_mean_dn: float
    saturation_capacity_e: float
    quantum_efficiency: float | None
    violations: tuple[str, ...] = ()


#: EMVA 1288's conditions: at most this share of dark pixels clipped, at least this dark noise (DN).
MAX_CLIPPED_DARK = 0.005
MIN_DARK_NOISE_DN = 0.49


@dataclass(frozen=True)
class DarkCurrent:
    """Result of :func:`analyse_dark_current`.

    Attributes
    ----------
    exposure_s, mean_dn, variance_dn2 : ndarray
        Per exposure time: time in s, mean dark signal in DN, temporal variance in DN^2.
    dark_current_e_per_s : float
        Slope of the mean dark signal over time, divided by K.
    dark_current_from_variance_e_per_s : float
        Slope of the temporal variance over time, divided by K^2 (dark shot noise).
    offset_dn : float
        Intercept of the mean dark signal at zero exposure.
    """

    exposure_s: np.ndarray
    mean_dn: np.ndarray
    variance_dn2: np.ndarray
    dark_current_e_per_s: float
    dark_current_from_variance_e_per_s: float
    offset_dn: float


def pair_statistics(frame_a, frame_b) -> tuple[float, float]:
    """Return ``(mean, temporal variance)`` of two frames of the same level (EMVA eq. 4.16).

    Parameters
    ----------
    frame_a, frame_b : (H, W) array_like
        Two exposures of the same scene, in DN.

    Returns
    -------
    mean_dn : float
    variance_dn2 : float
        ``mean((A - B)^2) / 2 - (mean(A) - mean(B))^2 / 2``.
    """
    a = check_array("frame_a", frame_a, ndim=2).astype(float)
    b = check_array("frame_b", frame_b, ndim=2).astype(float)
    if a.shape != b.shape:
        raise ParameterError("frame_b", b, f"expected the shape of frame_a {a.shape}")
    diff = a - b
    return 0.5 * (a.mean() + b.mean()), 0.5 * np.mean(diff**2) - 0.5 * diff.mean() ** 2


def _pairs_statistics(name: str, pairs) -> tuple[np.ndarray, np.ndarray]:
    pairs = check_array(name, pairs, ndim=4)
    if pairs.shape[1] != 2:
        raise ParameterError(name, pairs, "expected shape (L, 2, H, W): two frames per level")
    stats = np.array([pair_statistics(a, b) for a, b in pairs])
    return stats[:, 0], stats[:, 1]


def analyse_photon_transfer(bright_pairs, dark_pair, *, photons=None, fit_fraction: float = 0.7) -> PhotonTransfer:
    """Estimate gain, read noise and saturation from flat-field pairs.

    Parameters
    ----------
    bright_pairs : (L, 2, H, W) array_like
        Two flat-field frames (DN) at each of L illumination levels, same exposure time.
    dark_pair : (2, H, W) array_like
        Two dark frames (DN) at that exposure time.
    photons : (L,) array_like, optional
        Mean photons per pixel of each level, for the quantum efficiency.
    fit_fraction : float
        Upper end of the gain fit as a fraction of the saturation mean (EMVA: 0.7).

    Returns
    -------
    PhotonTransfer
    """
    fit_fraction = check_range("fit_fraction", fit_fraction, 0.05, 1.0)
    mean, variance = _pairs_statistics("bright_pairs", bright_pairs)
    dark_mean, dark_variance = pair_statistics(*check_array("dark_pair", dark_pair, ndim=3))
    mean, variance = mean - dark_mean, variance - dark_variance
    peak = int(np.argmax(variance))
    violations = []
    if peak == mean.size - 1:
        violations.append("saturation not reached: the variance peaks at the last level, taken for the saturation "
                          "point (add brighter levels)")
    clipped = float(np.mean(np.asarray(dark_pair) <= 0))
    if clipped > MAX_CLIPPED_DARK:
        violations.append(f"{clipped:.1%} of the dark pixels at 0 DN: the black level (offset_dn) is too low for "
                          "the dark noise, which reads low (and K with it)")
    if np.sqrt(max(dark_variance, 0.0)) < MIN_DARK_NOISE_DN:
        violations.append(f"dark noise {np.sqrt(max(dark_variance, 0.0)):.2f} DN under {MIN_DARK_NOISE_DN} DN: "
                          "quantisation, not the read noise, sets it")
    saturation = float(mean[peak])
    fitted = (mean > 0) & (mean <= fit_fraction * saturation)
    if fitted.sum() < 2:
        raise ParameterError(
            "bright_pairs",
            bright_pairs,
            f"need >= 2 levels between the dark level and {fit_fraction:.0%} of saturation ({saturation:.1f} DN)",
        )
    # Least squares through the origin, as the standard prescribes.
    gain = float(np.sum(mean[fitted] * variance[fitted]) / np.sum(mean[fitted] ** 2))
    read_noise = float(np.sqrt(max(dark_variance - QUANTISATION_VARIANCE_DN2, 0.0)) / gain)
    qe = None
    if photons is not None:
        photons = np.asarray(photons, dtype=float)
        if photons.shape != mean.shape:
            raise ParameterError("photons", photons, f"expected {mean.size} values, one per level")
        qe = float(np.sum(mean[fitted] * photons[fitted]) / np.sum(photons[fitted] ** 2) / gain)
    return PhotonTransfer(
        mean,
        variance,
        fitted,
        float(dark_mean),
        float(dark_variance),
        gain,
        read_noise,
        saturation,
        saturation / gain,
        qe,
        tuple(violations),
    )


def analyse_dark_current(dark_pairs, exposure_s, *, system_gain_dn_per_e: float) -> DarkCurrent:
    """Estimate the dark current from dark pairs at several exposure times.

    Parameters
    ----------
    dark_pairs : (L, 2, H, W) array_like
        Two dark frames (DN) per exposure time.
    exposure_s : (L,) array_like
        Exposure times in seconds.
    system_gain_dn_per_e : float
        System gain K (from :func:`analyse_photon_transfer`, or ``SensorConfig.system_gain_dn_per_e``).

    Returns
    -------
    DarkCurrent
    """
    gain = check_positive("system_gain_dn_per_e", system_gain_dn_per_e)
    times = np.asarray(exposure_s, dtype=float)
    mean, variance = _pairs_statistics("dark_pairs", dark_pairs)
    if times.shape != mean.shape or np.unique(times).size < 2:
        raise ParameterError("exposure_s", exposure_s, f"expected {mean.size} exposure times, at least two different")
    slope, intercept = np.polyfit(times, mean, 1)
    variance_slope = np.polyfit(times, variance, 1)[0]
    return DarkCurrent(
        times,
        mean,
        variance,
        float(slope / gain),
        float(variance_slope / gain**2),
        float(intercept),
    )


def simulate_flat_pairs(
    sensor: Sensor,
    photons,
    *,
    exposure_s: float,
    shape=(64, 64),
    rng,
    wavelength_nm: float | None = None,
) -> np.ndarray:
    """Simulate two uniform flat-field frames per illumination level.

    Parameters
    ----------
    sensor : Sensor
        Sensor to simulate.
    photons : (L,) array_like
        Photons per pixel per exposure at each level (0 gives dark frames).
    exposure_s : float
        Exposure time in seconds.
    shape : (int, int)
        ROI size in pixels.
    rng : numpy.random.Generator or int
        Temporal noise generator or seed.
    wavelength_nm : float, optional
        Wavelength of the light (needed when the sensor has a QE curve).

    Returns
    -------
    (L, 2, H, W) uint16 ndarray
        DN frames.
    """
    if sensor.config.cfa != "none":
        # its channels mixed, the analysis gave a QE of 0.31 and a meaningless saturation
        raise ParameterError("sensor.cfa", sensor.config.cfa, "'none': analyse a Bayer sensor one channel at a "
                             "time, as a monochrome sensor with that channel's QE")
    generator, _ = as_generator(rng)
    levels = np.atleast_1d(np.asarray(photons, dtype=float))
    return np.stack(
        [
            np.stack(
                [
                    sensor.expose(
                        np.full(shape, level),
                        exposure_s=exposure_s,
                        rng=generator,
                        wavelengths_nm=wavelength_nm,
                    ).dn
                    for _ in range(2)
                ]
            )
            for level in levels
        ]
    )


def simulate_dark_pairs(sensor: Sensor, exposure_s, *, shape=(64, 64), rng) -> np.ndarray:
    """Simulate two dark frames per exposure time; returns ``(L, 2, H, W)`` uint16 DN."""
    generator, _ = as_generator(rng)
    zeros = np.zeros(shape)
    return np.stack(
        [
            np.stack([sensor.expose_electrons(zeros, exposure_s=t, rng=generator).dn for _ in range(2)])
            for t in np.atleast_1d(np.asarray(exposure_s, dtype=float))
        ]
    )
