"""The camera sensor: photons per pixel -> photoelectrons -> digital numbers (DN).

The defaults are the CMOSIS CMV4000 of the FLIR Grasshopper3 cameras (the GS3-U3-41C6C/M
datasheet) as the monochrome GS3-U3-41C6M; the paper's colour GS3-U3-41C6C is the
``cmv4000-colour`` preset (a GBRG mosaic). The parameter set follows ISETCam's sensor
model and the EMVA 1288 standard's linear camera model:

1. expected photoelectrons ``mu_e = QE(lambda) * fill_factor * photons`` (per CFA
   channel), times the PRNU gain pattern;
2. ``electrons = Poisson(mu_e) + Poisson(dark_rate * exposure_s)``, clipped at the
   full well; the dark rate is a DSNU pattern around the mean dark current, scaled
   with temperature (doubling every ``dark_doubling_temp_c``);
3. ``DN = round(K * (electrons + N(0, read_noise_e)) + offset_dn)`` clipped to
   ``[0, 2**adc_bits - 1]``, with the system gain
   ``K = conversion_gain_dn_per_e * analog_gain * 2**(adc_bits - gain_reference_bits)``.

The fixed patterns (PRNU, DSNU) depend only on ``SensorConfig.seed`` and on the
pixel's position on the full array, so a region of interest (ROI) sees the same
pattern values as the full frame. Temporal noise draws from an explicit ``rng``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from physics._validate import (
    ParameterError,
    check_array,
    check_choice,
    check_int,
    check_positive,
    check_range,
)

CFA_PATTERNS = ("none", "GBRG", "RGGB", "GRBG", "BGGR")
CHANNELS = ("R", "G", "B")

#: A shot with more than this share of its pixels at the full well or the ADC's top says so
#: (a bench run over all its pixels, a lab's raw shot over its lit ones): their light is lost.
SATURATION_NOTE = 0.001

#: The flat per-channel QE (``cfa_qe``) holds at the bench's green LED only: a red pixel's QE
#: at 650 nm is 0.4-0.5, not 0.06. Beyond this distance from it (nm) a Bayer sensor needs ``qe_curve``.
CFA_QE_NM, CFA_QE_TOLERANCE_NM = 525.0, 20.0

# Independent random streams of the fixed patterns (mixed with the seed and the row).
_PRNU_STREAM = 1
_DSNU_STREAM = 2

@dataclass(frozen=True)
class SensorConfig:
    """Parameters of the camera sensor, units in the names.

    Parameters
    ----------
    pitch_um : float
        Pixel pitch in micrometres (CMV4000: 5.5).
    array_rows_px, array_cols_px : int
        Size of the full pixel array (CMV4000: 2048 x 2048); ROIs lie inside it.
    qe : float
        Flat quantum efficiency of a monochrome pixel, used when ``qe_curve`` is empty.
        The default 0.60 is the datasheet's peak QE x fill factor at 550 nm, so
        ``fill_factor`` defaults to 1.
    cfa_qe : tuple of 3 floats
        Flat QE of the R, G, B pixels of a Bayer sensor at the LED wavelength,
        used when ``cfa != "none"`` and ``qe_curve`` is empty. *Assumed* (no curve
        published): G 0.50 at 525 nm (bench facts), R 0.06 and B 0.15 (crosstalk
        of the colour filters at 525 nm).
    qe_curve_nm : tuple of float
        Wavelengths (nm, increasing) of a QE curve; empty for flat QE.
    qe_curve : tuple of tuples of float
        QE values on ``qe_curve_nm``: one row for a monochrome sensor, three rows
        (R, G, B) for a Bayer sensor. Linear interpolation, zero outside the curve.
    fill_factor : float
        Fraction of the pixel area that collects light, in (0, 1].
    full_well_e : float
        Full-well capacity in electrons (13 500).
    read_noise_e : float
        Temporal read noise in electrons rms, input referred (13).
    dark_current_e_per_s : float
        Mean dark current at ``dark_reference_temp_c`` in e-/s (125 at 25 C).
    dark_reference_temp_c : float
        The temperature of ``dark_current_e_per_s`` (C).
    dark_doubling_temp_c : float
        The dark current doubles every this many degrees (C) above it.
    temperature_c : float
        The operating temperature (C).
    prnu_rms : float
        Photo-response non-uniformity: rms of the per-pixel gain as a fraction
        (datasheet: < 1 %; default 0.01).
    dsnu_rms_e_per_s : float
        Dark-signal non-uniformity: rms over pixels of the dark current in e-/s at
        the reference temperature. The datasheet gives 3 LSB/s at 10 bit and
        0.075 LSB/e-, i.e. 3 / 0.075 = 40 e-/s.
    conversion_gain_dn_per_e : float
        Conversion gain in DN per electron at ``gain_reference_bits`` and unity
        analog gain (0.075 LSB/e- at 10 bit).
    gain_reference_bits : int
        ADC bit depth at which ``conversion_gain_dn_per_e`` is quoted; the gain
        scales by ``2**(adc_bits - gain_reference_bits)``.
    analog_gain : float
        Linear analog gain (1 = unity; 10**(dB / 20) for a gain in dB).
    offset_dn : float
        Black level added before quantisation, in DN at ``adc_bits``.
    adc_bits : int
        ADC bit depth, 8 to 16 (the camera offers 10 and 12; RAW16 carries 12).
    cfa : str
        ``"none"`` (monochrome) or a Bayer pattern ``"GBRG"``, ``"RGGB"``,
        ``"GRBG"``, ``"BGGR"``, read row-wise from the array's top-left 2 x 2 cell.
        The paper's camera is the colour model (GBRG).
    seed : int
        Seed of the fixed patterns (PRNU, DSNU).
    """

    pitch_um: float = 5.5
    array_rows_px: int = 2048
    array_cols_px: int = 2048
    qe: float = 0.60
    cfa_qe: tuple[float, float, float] = (0.06, 0.50, 0.15)
    qe_curve_nm: tuple[float, ...] = ()
    qe_curve: tuple[tuple[float, ...], ...] = ()
    fill_factor: float = 1.0
    full_well_e: float = 13_500.0
    read_noise_e: float = 13.0
    dark_current_e_per_s: float = 125.0
    dark_reference_temp_c: float = 25.0
    dark_doubling_temp_c: float = 6.5
    temperature_c: float = 25.0
    prnu_rms: float = 0.01
    dsnu_rms_e_per_s: float = 40.0
    conversion_gain_dn_per_e: float = 0.075
    gain_reference_bits: int = 10
    analog_gain: float = 1.0
    offset_dn: float = 40.0
    adc_bits: int = 12
    cfa: str = "none"
    seed: int = 0

    def __post_init__(self):
        check_positive("pitch_um", self.pitch_um)
        # the integers as ints (a float seed from a TOML file failed in numpy, unnamed)
        for name, low, high in (("array_rows_px", 1, None), ("array_cols_px", 1, None), ("gain_reference_bits", 1, 32),
                                ("adc_bits", 8, 16), ("seed", 0, None)):
            object.__setattr__(self, name, check_int(name, getattr(self, name), low=low, high=high))
        check_range("qe", self.qe, 0.0, 1.0)
        if not isinstance(self.cfa_qe, (tuple, list)) or len(self.cfa_qe) != 3:
            raise ParameterError("cfa_qe", self.cfa_qe, "expected three values (R, G, B)")
        for value in self.cfa_qe:
            check_range("cfa_qe", value, 0.0, 1.0)
        check_choice("cfa", self.cfa, CFA_PATTERNS)
        self._check_qe_curve()
        check_range("fill_factor", self.fill_factor, 1e-6, 1.0)
        check_positive("full_well_e", self.full_well_e)
        check_positive("read_noise_e", self.read_noise_e, allow_zero=True)
        check_positive("dark_current_e_per_s", self.dark_current_e_per_s, allow_zero=True)
        check_range("dark_reference_temp_c", self.dark_reference_temp_c, -273.15, 200.0)
        check_positive("dark_doubling_temp_c", self.dark_doubling_temp_c)
        check_range("temperature_c", self.temperature_c, -273.15, 200.0)
        check_range("prnu_rms", self.prnu_rms, 0.0, 1.0)
        check_positive("dsnu_rms_e_per_s", self.dsnu_rms_e_per_s, allow_zero=True)
        check_positive("conversion_gain_dn_per_e", self.conversion_gain_dn_per_e)
        check_positive("analog_gain", self.analog_gain)
        check_positive("offset_dn", self.offset_dn, allow_zero=True)
        if self.offset_dn >= self.dn_max:
            raise ParameterError("offset_dn", self.offset_dn, f"below the ADC's largest output {self.dn_max} "
                                 f"DN at adc_bits = {self.adc_bits} (every pixel would read it)")

    def _check_qe_curve(self):
        if not self.qe_curve_nm and not self.qe_curve:
            return
        nm = np.asarray(self.qe_curve_nm, dtype=float)
        if nm.ndim != 1 or nm.size < 2 or not np.all(np.diff(nm) > 0):
            raise ParameterError("qe_curve_nm", self.qe_curve_nm, "expected >= 2 increasing wavelengths in nm")
        rows = 1 if self.cfa == "none" else 3
        if len(self.qe_curve) != rows or any(len(row) != nm.size for row in self.qe_curve):
            raise ParameterError(
                "qe_curve",
                self.qe_curve,
                f"expected {rows} row(s) of {nm.size} values for cfa={self.cfa!r}",
            )
        values = np.asarray(self.qe_curve, dtype=float)
        if not np.all((values >= 0) & (values <= 1)):
            raise ParameterError("qe_curve", self.qe_curve, "QE values must lie in [0, 1]")

    @property
    def n_channels(self) -> int:
        """Number of colour channels: 1 (monochrome) or 3 (R, G, B)."""
        return 1 if self.cfa == "none" else 3

    @property
    def system_gain_dn_per_e(self) -> float:
        """Overall gain K in DN per electron at ``adc_bits`` and ``analog_gain``."""
        return self.conversion_gain_dn_per_e * self.analog_gain * 2.0 ** (self.adc_bits - self.gain_reference_bits)

    @property
    def dn_max(self) -> int:
        """Largest ADC output, ``2**adc_bits - 1``."""
        return 2**self.adc_bits - 1

    @property
    def pixel_area_mm2(self) -> float:
        """Area of one pixel in mm^2 (the fill factor is part of the QE)."""
        return (self.pitch_um * 1e-3) ** 2

    @property
    def dark_scale(self) -> float:
        """Factor on the dark current at ``temperature_c`` relative to the reference."""
        return 2.0 ** ((self.temperature_c - self.dark_reference_temp_c) / self.dark_doubling_temp_c)


@dataclass(frozen=True)
class SensorFrame:
    """One simulated exposure and its intermediate images, all ``(H, W)``.

    Attributes
    ----------
    signal_e : float32 array
        Expected photoelectrons (after QE, fill factor, CFA and PRNU; no noise).
    dark_e : float32 array
        Expected dark electrons (DSNU pattern, temperature, exposure time).
    electrons : float32 array
        Collected electrons with shot noise, clipped at the full well.
    dn : uint16 array
        Raw digital numbers at ``adc_bits``, right-aligned (offset included).
    exposure_s : float
        Exposure time in seconds.
    origin_px : (int, int)
        Array row and column of the ROI's top-left pixel.
    noise_seed : int or None
        Seed of the temporal noise when it was given as an int.
    """

    signal_e: np.ndarray
    dark_e: np.ndarray
    electrons: np.ndarray
    dn: np.ndarray
    exposure_s: float
    origin_px: tuple[int, int]
    noise_seed: int | None


def bayer_channels(cfa: str, shape: tuple[int, int], origin_px: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Colour channel of each pixel of a ``shape`` region whose top-left pixel is the array's
    ``origin_px``, ``(H, W)`` int8: 0 R, 1 G, 2 B; zeros for ``cfa = 'none'``.

    ``cfa`` is the pattern of the array's top-left 2 x 2 cell, read row-wise.
    """
    if cfa == "none":
        return np.zeros(shape, np.int8)
    cell = np.array([CHANNELS.index(c) for c in cfa], np.int8).reshape(2, 2)
    rows = (origin_px[0] + np.arange(shape[0])) % 2
    cols = (origin_px[1] + np.arange(shape[1])) % 2
    return cell[rows[:, None], cols[None, :]]


SENSOR_PRESETS = {
    "cmv4000-mono": {},
    "cmv4000-colour": {"cfa": "GBRG"},
}
"""Named sensors: the CMV4000 of the monochrome camera (GS3-U3-41C6M, the defaults) and of
the colour one (GS3-U3-41C6C, the paper's camera: a GBRG Bayer mosaic, ``cfa_qe``)."""


def sensor_preset(name: str) -> SensorConfig:
    """The :class:`SensorConfig` of a named sensor (:data:`SENSOR_PRESETS`)."""
    check_choice("camera preset", name, tuple(SENSOR_PRESETS))
    return SensorConfig(**SENSOR_PRESETS[name])


class Sensor:
    """The sensor model of a :class:`SensorConfig`.

    Parameters
    ----------
    config : SensorConfig
        Sensor parameters.
    """

    def __init__(self, config: SensorConfig | None = None):
        self.config = config if config is not None else SensorConfig()
        self._patterns: dict[tuple, np.ndarray] = {}

    # -- geometry -------------------------------------------------------------
    def roi_origin(self, shape: tuple[int, int], origin_px: tuple[int, int] | None = None) -> tuple[int, int]:
        """Return the ROI's top-left array pixel, centring it when ``origin_px`` is None.

        Raises :class:`ParameterError` when the ROI does not fit on the array.
        """
        cfg = self.config
        rows, cols = shape
        if origin_px is None:
            origin_px = ((cfg.array_rows_px - rows) // 2, (cfg.array_cols_px - cols) // 2)
        r0 = check_int("origin_px[0]", origin_px[0], low=0)
        c0 = check_int("origin_px[1]", origin_px[1], low=0)
        if r0 + rows > cfg.array_rows_px or c0 + cols > cfg.array_cols_px:
            raise ParameterError(
                "origin_px",
                (r0, c0),
                f"an ROI of {rows} x {cols} pixels must fit on the {cfg.array_rows_px} x {cfg.array_cols_px} array",
            )
        return r0, c0

    def channel_map(self, shape: tuple[int, int], origin_px: tuple[int, int] | None = None) -> np.ndarray:
        """Colour channel of each pixel, ``(H, W)`` int8: 0 R, 1 G, 2 B; zeros if mono."""
        return bayer_channels(self.config.cfa, shape, self.roi_origin(shape, origin_px))

    # -- spectral response ----------------------------------------------------
    def quantum_efficiency(self, wavelengths_nm=None) -> np.ndarray:
        """Effective QE (QE x fill factor) per channel.

        Parameters
        ----------
        wavelengths_nm : (B,) array_like or None
            Wavelengths in nm. None uses the flat QE and requires that no curve is set.

        Returns
        -------
        ndarray
            ``(C, B)`` for wavelengths, or ``(C, 1)`` for flat QE; C is 1 or 3.
        """
        cfg = self.config
        if wavelengths_nm is not None:
            wavelengths_nm = np.atleast_1d(np.asarray(wavelengths_nm, dtype=float))
            if not np.all(np.isfinite(wavelengths_nm) & (wavelengths_nm > 0)):
                raise ParameterError("wavelengths_nm", wavelengths_nm, "finite positive wavelengths in nm")
        if not cfg.qe_curve:
            flat = np.array([cfg.qe] if cfg.cfa == "none" else cfg.cfa_qe, dtype=float)[:, None]
            if wavelengths_nm is None:
                return flat * cfg.fill_factor
            return np.broadcast_to(flat, (flat.shape[0], wavelengths_nm.size)) * cfg.fill_factor
        if wavelengths_nm is None:
            raise ParameterError("wavelengths_nm", None, "required when SensorConfig.qe_curve is set")
        curve = np.array([np.interp(wavelengths_nm, cfg.qe_curve_nm, row, left=0.0, right=0.0) for row in cfg.qe_curve])
        return curve * cfg.fill_factor

    def mean_photoelectrons(
        self, photons, *, wavelengths_nm=None, origin_px: tuple[int, int] | None = None
    ) -> np.ndarray:
        """Expected photoelectrons without PRNU: QE x fill factor x photons, per CFA pixel.

        Parameters
        ----------
        photons : (H, W) or (B, H, W) array_like
            Photons arriving per pixel per exposure; ``(B, H, W)`` holds one image
            per wavelength band (photons of that band).
        wavelengths_nm : float or (B,) array_like, optional
            Wavelength of the image or centre wavelength of each band, in nm.
        origin_px : (int, int), optional
            ROI position on the array (for the Bayer phase); default centred.

        Returns
        -------
        (H, W) float64 ndarray
        """
        photons = check_array("photons", photons, ndim=(2, 3)).astype(float)
        if np.any(photons < 0):
            raise ParameterError("photons", photons, "photon counts must be >= 0")
        stack = photons if photons.ndim == 3 else photons[None]
        if wavelengths_nm is not None:
            wavelengths_nm = np.atleast_1d(np.asarray(wavelengths_nm, dtype=float))
            if wavelengths_nm.size != stack.shape[0]:
                raise ParameterError(
                    "wavelengths_nm",
                    wavelengths_nm,
                    f"expected {stack.shape[0]} wavelength(s), one per photon image",
                )
        elif photons.ndim == 3:
            raise ParameterError("wavelengths_nm", None, "required for a (B, H, W) spectral photon stack")
        qe = self.quantum_efficiency(wavelengths_nm)
        qe = np.broadcast_to(qe, (qe.shape[0], stack.shape[0]))
        channel = self.channel_map(stack.shape[1:], origin_px)
        # Electrons of each channel, then pick the channel of each pixel.
        per_channel = np.tensordot(qe, stack, axes=(1, 0))
        return np.take_along_axis(per_channel, channel[None].astype(np.intp), axis=0)[0]

    # -- fixed patterns -------------------------------------------------------
    def _row_normals(self, stream: int, shape: tuple[int, int], origin: tuple[int, int]) -> np.ndarray:
        # One generator per array row, so the value of a pixel does not depend on the ROI.
        r0, c0 = origin
        out = np.empty(shape, np.float64)
        for i in range(shape[0]):
            row = np.random.default_rng([self.config.seed, stream, r0 + i]).standard_normal(self.config.array_cols_px)
            out[i] = row[c0 : c0 + shape[1]]
        return out

    def _pattern(self, stream: int, shape, origin) -> np.ndarray:
        key = (stream, tuple(shape), tuple(origin))
        if key not in self._patterns:
            self._patterns[key] = self._row_normals(stream, tuple(shape), tuple(origin))
        return self._patterns[key]

    def prnu_gain(self, shape: tuple[int, int], origin_px: tuple[int, int] | None = None) -> np.ndarray:
        """Per-pixel photo-response gain ``1 + prnu_rms * z`` (>= 0), ``(H, W)``."""
        origin = self.roi_origin(shape, origin_px)
        return np.maximum(1.0 + self.config.prnu_rms * self._pattern(_PRNU_STREAM, shape, origin), 0.0)

    def dark_rate_e_per_s(self, shape: tuple[int, int], origin_px: tuple[int, int] | None = None) -> np.ndarray:
        """Per-pixel dark current in e-/s at ``temperature_c`` (mean + DSNU, >= 0), ``(H, W)``."""
        cfg = self.config
        origin = self.roi_origin(shape, origin_px)
        rate = cfg.dark_current_e_per_s + cfg.dsnu_rms_e_per_s * self._pattern(_DSNU_STREAM, shape, origin)
        return np.maximum(rate, 0.0) * cfg.dark_scale

    # -- exposure -------------------------------------------------------------
    def expose(
        self,
        photons,
        *,
        exposure_s: float,
        rng,
        wavelengths_nm=None,
        origin_px: tuple[int, int] | None = None,
    ) -> SensorFrame:
        """Simulate one exposure from photons per pixel.

        Parameters
        ----------
        photons : (H, W) or (B, H, W) array_like
            Photons arriving per pixel during the exposure (see :meth:`mean_photoelectrons`).
        exposure_s : float
            Exposure time in seconds (sets the dark signal).
        rng : numpy.random.Generator or int
            Generator (or seed) of the temporal noise.
        wavelengths_nm : float or (B,) array_like, optional
            Wavelength(s) of the photon image(s) in nm.
        origin_px : (int, int), optional
            ROI position on the array; default centred.

        Returns
        -------
        SensorFrame
        """
        signal = self.mean_photoelectrons(photons, wavelengths_nm=wavelengths_nm, origin_px=origin_px)
        return self.expose_electrons(signal, exposure_s=exposure_s, rng=rng, origin_px=origin_px)

    def expose_electrons(
        self, mean_e, *, exposure_s: float, rng, origin_px: tuple[int, int] | None = None, render_variance_e=None
    ) -> SensorFrame:
        """Simulate one exposure from expected photoelectrons (QE already applied).

        Use this when the renderer sampled wavelengths from LED x QE
        (:class:`optics_sim.radiometry.WavelengthSampler`), so that its output is
        already in photoelectrons; PRNU, noise, saturation and the ADC are applied here.

        Parameters
        ----------
        mean_e : (H, W) array_like
            Expected photoelectrons per pixel per exposure, >= 0.
        exposure_s : float
            Exposure time in seconds.
        rng : numpy.random.Generator or int
            Generator (or seed) of the temporal noise.
        origin_px : (int, int), optional
            ROI position on the array; default centred.
        render_variance_e : (H, W) array_like, optional
            Variance (electrons^2) that ``mean_e`` already carries: the Monte-Carlo noise
            of a render, which estimates the expected electrons from rays. The shot noise
            then draws only what the render has not put in, a Poisson count of mean
            ``max(signal - variance, 0)`` plus the rest of the signal, so the electrons
            keep the signal's mean and the shot noise's variance wherever the render's
            variance is below the signal. None: ``mean_e`` is exact.

        Returns
        -------
        SensorFrame
        """
        cfg = self.config
        mean_e = check_array("mean_e", mean_e, ndim=2).astype(float)
        if np.any(mean_e < 0):
            raise ParameterError("mean_e", mean_e, "expected photoelectrons must be >= 0")
        if render_variance_e is not None:
            render_variance_e = check_array("render_variance_e", render_variance_e, ndim=2)
            if render_variance_e.shape != mean_e.shape or np.any(render_variance_e < 0):
                raise ParameterError("render_variance_e", f"shape {render_variance_e.shape}",
                                     f"values >= 0 of the shape of mean_e {mean_e.shape}")
        exposure_s = check_positive("exposure_s", exposure_s, allow_zero=True)
        generator, noise_seed = as_generator(rng)
        origin = self.roi_origin(mean_e.shape, origin_px)
        prnu = self.prnu_gain(mean_e.shape, origin)
        signal = mean_e * prnu
        drawn = signal if render_variance_e is None else np.maximum(signal - render_variance_e * prnu**2, 0.0)
        dark = self.dark_rate_e_per_s(mean_e.shape, origin) * exposure_s
        # Inverse-CDF draws from a fixed stream of uniforms: each pixel's count depends on
        # its own mean only. numpy's Poisson sampler consumes a data-dependent number of
        # uniforms, so a last-digit change of one mean (parallel sums in the render are not
        # bit-reproducible) reshuffled the noise of every later pixel.
        electrons = (poisson_quantile(generator.random(signal.shape), drawn) + (signal - drawn)
                     + poisson_quantile(generator.random(dark.shape), dark))
        electrons = np.minimum(electrons, cfg.full_well_e)
        dn = self.electrons_to_dn(electrons, rng=generator)
        return SensorFrame(
            signal.astype(np.float32),
            dark.astype(np.float32),
            electrons.astype(np.float32),
            dn,
            exposure_s,
            origin,
            noise_seed,
        )

    def electrons_to_dn(self, electrons, *, rng) -> np.ndarray:
        """Read out electrons: read noise, gain, offset, ADC rounding and clipping.

        Parameters
        ----------
        electrons : (H, W) array_like
            Collected electrons.
        rng : numpy.random.Generator or int
            Generator (or seed) of the read noise.

        Returns
        -------
        (H, W) uint16 ndarray
            DN in ``[0, 2**adc_bits - 1]``.
        """
        cfg = self.config
        generator, _ = as_generator(rng)
        electrons = np.asarray(electrons, dtype=float)
        noisy = electrons + cfg.read_noise_e * generator.standard_normal(electrons.shape)
        analog = cfg.system_gain_dn_per_e * noisy + cfg.offset_dn
        return np.clip(np.floor(analog + 0.5), 0, cfg.dn_max).astype(np.uint16)


def poisson_quantile(u, mean, *, max_steps: int = 64) -> np.ndarray:
    """The ``u`` quantile of Poisson(``mean``), elementwise: the smallest k with P(K <= k) >= u.

    Parameters
    ----------
    u : array_like
        Probabilities in [0, 1).
    mean : array_like
        Poisson means (>= 0), the shape of ``u``.
    max_steps : int
        Bound on the unit corrections of the Cornish-Fisher start (a few suffice).

    Returns
    -------
    float64 ndarray
        The counts, the shape of ``u`` (equal to ``scipy.stats.poisson.ppf``, 10 times faster).
    """
    from scipy import special

    # a generator's 0.0 (one draw in 2^53) gave NaN electrons: the quantiles of the 53-bit grid's ends
    u = np.clip(np.asarray(u, np.float64), 2.0**-53, 1.0 - 2.0**-53)
    mean = np.broadcast_to(np.asarray(mean, np.float64), u.shape).reshape(-1)
    z = special.ndtri(u).reshape(-1)
    k = np.maximum(np.floor(mean + np.sqrt(mean) * z + (z * z - 1) / 6), 0.0)
    uf = u.reshape(-1)
    below = special.pdtr(k, mean) < uf
    up = np.flatnonzero(below)
    down = np.flatnonzero(~below & (k > 0))
    down = down[special.pdtr(k[down] - 1, mean[down]) >= uf[down]]
    for _ in range(max_steps):
        if not (up.size or down.size):
            break
        k[up] += 1
        up = up[special.pdtr(k[up], mean[up]) < uf[up]]
        k[down] -= 1
        down = down[k[down] > 0]
        down = down[special.pdtr(k[down] - 1, mean[down]) >= uf[down]]
    if up.size or down.size:
        raise RuntimeError(f"poisson_quantile: {up.size + down.size} counts not settled in {max_steps} steps")
    return k.reshape(u.shape)


def as_generator(rng) -> tuple[np.random.Generator, int | None]:
    if isinstance(rng, np.random.Generator):
        return rng, None
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        seed = check_int("rng", rng, low=0)
        return np.random.default_rng(seed), seed
    raise ParameterError("rng", rng, "expected a numpy.random.Generator or a non-negative integer seed")
