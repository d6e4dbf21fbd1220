"""Calibration of a COSUP bench: the mapping sensor <-> (DMD pixel, frame), as a lab measures it.

From calibration captures taken through the same bench (a dot grid shown during the
first and the last frame window, and a fully open DMD), estimate the geometry of
:class:`~physics.Geometry` (magnification, rotation, offset, distortion, shear per
frame, the blur across the field) and a flat field; save them in one file tied to the configuration
hash of the bench, and build the sensor-grid operator from them.

Captures come through a callable ``capture(pattern, t_start_s, t_end_s) -> image``
(``pattern`` (H, W) on the DMD grid in [0, 1]; ``image`` (rows, cols) on the sensor,
linear, dark-subtracted), so :func:`calibrate` never needs the renderer's internals;
:func:`calibration_for` feeds it the simulated captures of a :class:`BenchCamera`
(noise-free, in the LED's configured radiometry) and reuses a calibration per
configuration (a file, the artefact cache).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from physics._validate import ParameterError, check_array, check_choice, check_int
from physics.sensor_grid import (
    Geometry,
    SensorGridOperator,
    blur,
    distortion_design,
    distortion_order,
    distortion_terms,
    open_response,
)

from .. import io
from ..cache import artifact_cache
from ..coded_aperture import mask_identity
from ..config import to_dict
from ..optics.dmd import footprint_samples
from .camera import BenchCamera
from .psf_fit import choose_psf, sharp_image
from .setup import BenchSetup, CameraConfig, nominal_geometry

Capture = Callable[[np.ndarray, float, float], np.ndarray]

FILE_VERSION = 6
"""Version of the ``calibration.npz`` layout (its arrays and description); version 3 added
``model_errors``, version 4 ``operator_density``, version 5 a lab calibration's ``dmd``,
version 6 the measured blur (``geometry.psf_kernels``, ``psf_errors``); versions 2 to 5
are still read."""
READ_VERSIONS = (2, 3, 4, 5, FILE_VERSION)
ARRAYS = ("gain", "footprint_samples", "dark_dn", "colour_response")

METHOD_VERSION = 12
"""Version of what :func:`calibrate` computes; part of every calibration's configuration
hash. Increase it with any change that alters its results, so that calibration files and
cached calibrations made by the older code are refused and rebuilt, not silently reused."""


@dataclass(frozen=True)
class Calibration:
    """What a calibration found, and for which configuration.

    Attributes
    ----------
    geometry : Geometry
    gain : (rows, cols) ndarray
        Flat-field response of each sensor pixel relative to the geometric model.
    dmd_shape : (H, W)
    sensor_shape : (rows, cols)
    T : int
    config_hash : str
        Hash of the optical configuration the captures were taken with.
    throughput : float
        Measurement units per unit scene value: the median ratio of the open-DMD capture
        to the geometric model (divide a measurement by it to work in scene units).
    residual_px : float
        RMS residual of the dot centroids after the fit (sensor pixels).
    footprint_samples : (K, 2) ndarray or None
        One mirror's reflecting area (from the DMD specification), see
        :class:`~physics.SensorGridOperator`; None: a box of ``geometry.footprint``.
    dark_dn : (rows, cols) ndarray or None
        A lab calibration's mean dark frame (DN, offset included), subtracted from its
        raw shots; None for a simulated calibration (whose shots are corrected exactly).
    dark_noise_dn : float or None
        A lab calibration's noise of one dark frame (DN rms: the median over the pixels of
        the dark frames' scatter; with a single dark frame, its pixel-to-pixel noise), by
        which a shot's dark level is judged; None for a simulated one.
    camera : dict or None
        A lab calibration's camera description (:class:`~optics_sim.lab.manifest.LabCamera`
        fields), how its raw shots are read; ``throughput`` is then in DN.
    dmd : dict or None
        A lab calibration's DMD description (:class:`~optics_sim.lab.manifest.LabDMD`
        fields), which a shot's own ``lab.toml`` must match (written since file version
        5; None for a simulated calibration and older files).
    colour_response : (rows, cols) ndarray or None
        A Bayer sensor's white balance: each pixel's channel response relative to the
        most responsive channel (:func:`channel_response`); a measurement is divided by
        it (and by ``throughput``), and ``gain`` is the flat field within each channel.
        None for a monochrome sensor.
    dot_spacing : int or None
        A simulated calibration's mirrors between dots (of :func:`calibration_dots`: the
        configured spacing, less where the region has no room for it
        (:func:`dot_spacing_in`), more where the blur needed); None for a lab's.
    model_errors : dict or None
        The measured error of its operator (relative, of the signal) per coded aperture:
        a lab calibration's from mask frames (:class:`~optics_sim.lab.manifest.MaskFrame`),
        ``{mask_sha256: {"median_psf": e, "field_psf": e}}`` (the two blurs of
        :meth:`operator`); a simulated one's from the shot's mask frame
        (``camera.render_noise = 'match'``), for the blur the shot used.
        :meth:`operator` sets the operator's ``model_error`` from it.
    operator_density : dict or None
        How densely :meth:`operator` integrates each mirror's footprint and sweep
        (``supersample``, ``time_samples``): a bench run's quality
        (:attr:`~optics_sim.bench.setup.CameraConfig.operator_density`), so that its saved
        calibration rebuilds the run's operator exactly; None (a lab's): the default
        quality's, which its mask frames' errors were measured with.
    psf_errors : dict or None
        How well each blur model predicted a held-out dot capture (relative rms error;
        :func:`~optics_sim.bench.psf_fit.choose_psf`): the Gaussians and the measured kernels
        per grid of regions; the best is the calibration's blur. None where not measured
        (T = 1, older files).
    """

    geometry: Geometry
    gain: np.ndarray
    dmd_shape: tuple[int, int]
    sensor_shape: tuple[int, int]
    T: int
    config_hash: str
    throughput: float = 1.0
    residual_px: float = 0.0
    footprint_samples: np.ndarray | None = None
    dark_dn: np.ndarray | None = None
    dark_noise_dn: float | None = None
    camera: dict | None = None
    dmd: dict | None = None
    colour_response: np.ndarray | None = None
    dot_spacing: int | None = None
    model_errors: dict | None = None
    operator_density: dict | None = None
    psf_errors: dict | None = None

    @property
    def magnification_px(self) -> float:
        """Sensor pixels per DMD pixel (geometric mean of the singular values of the matrix)."""
        return _scale_px(self.geometry.matrix)

    def to_scene_units(self, linear: np.ndarray, *, scale: float = 1.0) -> np.ndarray:
        """A dark-corrected frame (the throughput's units) in scene units: divided by
        ``throughput x scale`` and, on a Bayer sensor, white-balanced (float32)."""
        y = np.asarray(linear, np.float64) / (self.throughput * scale)
        if self.colour_response is not None:
            y = y / self.colour_response
        return y.astype(np.float32)

    def operator(self, mask: np.ndarray, *, field_psf: bool = False, **options) -> SensorGridOperator:
        """The sensor-grid forward model of ``mask`` through this calibration.

        ``field_psf``: blur with the calibrated blur across the field (its measured kernels
        where it has them, else its Gaussian sigma across the field) instead of the median
        Gaussian (see ``CameraConfig.field_psf``); ``options`` go to :class:`~physics.SensorGridOperator`,
        integrated at :attr:`operator_density` unless they say otherwise.
        Its ``model_error`` is the one measured for this mask and blur (``model_errors``),
        unless ``options`` give one; 0 where none was measured.
        """
        if tuple(mask.shape) != tuple(self.dmd_shape):
            raise ParameterError("mask", mask, f"expected the calibrated DMD shape {self.dmd_shape}")
        measured = (self.model_errors or {}).get(mask_identity(mask), {}).get(_blur(field_psf))
        if measured is not None and "model_error" not in options:
            options = {**options, "model_error": measured}
        options = {**(self.operator_density or CameraConfig().operator_density), **options}
        return SensorGridOperator(
            mask,
            self.T,
            self.geometry if field_psf else dataclasses.replace(self.geometry, psf_sigma_field_px=(), psf_kernels=()),
            self.sensor_shape,
            gain=self.gain,
            footprint_samples=self.footprint_samples,
            **options,
        )

    def with_model_error(self, mask: np.ndarray, error: float, *, field_psf: bool = False) -> Calibration:
        """This calibration with ``error`` recorded as the measured error of ``mask``'s operator for that
        blur (``model_errors``), as a mask frame measures it."""
        errors = dict(self.model_errors or {})
        key = mask_identity(mask)
        errors[key] = {**errors.get(key, {}), _blur(field_psf): error}
        return dataclasses.replace(self, model_errors=errors)


def _blur(field_psf: bool) -> str:
    """The key of :attr:`Calibration.model_errors` for the operator's blur."""
    return "field_psf" if field_psf else "median_psf"


def save_calibration(path: str | Path, calibration: Calibration) -> Path:
    """Write a calibration as ``.npz`` (the gain map plus a JSON description)."""
    arrays = {"gain": calibration.gain.astype(np.float32)}
    if calibration.footprint_samples is not None:
        arrays["footprint_samples"] = np.asarray(calibration.footprint_samples, np.float64)
    for name in ("dark_dn", "colour_response"):
        if getattr(calibration, name) is not None:
            arrays[name] = np.asarray(getattr(calibration, name), np.float32)
    meta = {k: v for k, v in dataclasses.asdict(calibration).items() if k not in ARRAYS}
    meta["file_version"] = FILE_VERSION
    with io.atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, meta=json.dumps(meta), **arrays)
    return Path(path)


def load_calibration(path: str | Path, *, expected_hash: str | None = None) -> Calibration:
    """Read a calibration file; with ``expected_hash``, refuse one made for another configuration."""
    path = Path(path)
    if not path.is_file():
        raise ParameterError("calibration", str(path), "no such file")
    try:
        with np.load(path) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: data[k] if k in data else None for k in ARRAYS}
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile):
        raise ParameterError("calibration", str(path), "a calibration.npz that optics-sim calibrate or run "
                             "wrote (this one is not)") from None
    if meta.pop("file_version", None) not in READ_VERSIONS:
        raise ParameterError("calibration", str(path), f"was written by another version of the file format "
                             f"(this one reads versions {', '.join(map(str, READ_VERSIONS))}); recalibrate")
    if expected_hash is not None and meta["config_hash"] != expected_hash:
        raise ParameterError(
            "calibration",
            str(path),
            f"was made for configuration {meta['config_hash']}, not this one ({expected_hash}); recalibrate",
        )
    geometry = Geometry(**{k: _tuples(v) for k, v in meta.pop("geometry").items()})
    meta["dmd_shape"], meta["sensor_shape"] = tuple(meta["dmd_shape"]), tuple(meta["sensor_shape"])
    return Calibration(geometry=geometry, **arrays, **meta)


def _tuples(value):
    """JSON lists (nested) as tuples, the form of :class:`~physics.Geometry`'s fields."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def dot_grid(shape: tuple[int, int], spacing: int, *, margin: int | None = None,
             row_spacing: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A pattern of single open DMD pixels every ``spacing`` pixels (every ``row_spacing`` rows, if
    given), less the top-right one; returns ``(pattern, (m, n) of each dot)``.

    The missing corner makes the pattern chiral: a camera mirrored or rotated against the
    DMD puts it elsewhere, and :func:`calibrate` finds no spot where a dot is shown. An odd
    row spacing puts the rows of dots on even and odd DMD rows in turn, so that the
    half-pitch shift of a diamond lattice's odd rows is measured and a layout declared
    wrong is found (:class:`LayoutMismatch`; :func:`calibration_dots` chooses one).
    """
    spacing = check_int("spacing", spacing, low=3)
    row_spacing = spacing if row_spacing is None else check_int("row_spacing", row_spacing, low=3)
    margin = spacing // 2 if margin is None else margin
    ms, ns = dot_lines(shape[0], row_spacing, margin), dot_lines(shape[1], spacing, margin)
    mm, nn = np.meshgrid(ms, ns, indexing="ij")
    keep = ~((mm == ms[0]) & (nn == ns[-1])).ravel()
    dots = np.stack([mm.ravel(), nn.ravel()], axis=1)[keep]
    pattern = np.zeros(shape, np.float32)
    pattern[dots[:, 0], dots[:, 1]] = 1
    return pattern, dots.astype(np.float64)


def dot_lines(length: int, step: int, margin: int) -> np.ndarray:
    """The rows (or columns) of a :func:`dot_grid`'s dots along ``length`` pixels: every ``step``
    from ``margin``, none nearer the far edge than ``margin``."""
    return np.arange(margin, length - margin + 1, step)


def dots_of(pattern: np.ndarray, dmd_shape: tuple[int, int]) -> np.ndarray:
    """The (m, n) of the open pixels of a dot pattern (N, 2), checked: its shape, at least 6 dots, isolated."""
    pattern = np.asarray(pattern)
    if pattern.shape != tuple(dmd_shape):
        raise ParameterError("dot pattern", pattern.shape, f"expected the DMD shape {tuple(dmd_shape)}")
    dots = np.argwhere(pattern > 0).astype(np.float64)
    if len(dots) < 6:
        raise ParameterError("dot pattern", f"{len(dots)} open pixels", "at least 6 isolated dots")
    gap = min_gap(dots)
    if gap < 3:
        raise ParameterError("dot pattern", f"dots {gap:.0f} pixels apart", "dots at least 3 pixels apart")
    return dots


def chiral(dots: np.ndarray) -> bool:
    """Whether dots (N, 2) of (m, n) differ from their mirror images and their 180-degree
    rotation about their centre (a camera flipped against the DMD is then told apart)."""
    dots = np.asarray(dots, np.float64)
    centre = dots.min(axis=0) + dots.max(axis=0)
    own = {tuple(d) for d in dots}
    return all({tuple(d) for d in (np.where(flip, centre - dots, dots))} != own
               for flip in ((True, False), (False, True), (True, True)))


#: The fewest dot rows and columns of a calibration grid (:func:`calibration_dots` keeps at
#: least these in a small region): a pattern with no more in either direction has no
#: sparser grid to show, so its dots are calibrated even where their spots fill their windows.
MIN_DOT_LINES = 4


def sparsest_grid(dots: np.ndarray) -> bool:
    """Whether dots (N, 2) of (m, n) lie on at most :data:`MIN_DOT_LINES` rows or columns."""
    return min(len(np.unique(dots[:, 0])), len(np.unique(dots[:, 1]))) <= MIN_DOT_LINES


def dot_window_radius(dots: np.ndarray, matrix) -> float:
    """Radius (sensor pixels) of the window a dot's centroid is taken in: 0.35 of the dots'
    nearest distance on the sensor under ``matrix`` (rows and columns may differ in scale)."""
    return max(2.5, 0.35 * min_gap(dots @ np.asarray(matrix, np.float64).T))


def box_variance(matrix, fill_factor: float, shear_per_frame) -> np.ndarray:
    """Variance (row, col; sensor px^2) a dot's spot has without any blur: the mirror's box,
    the in-frame sweep's box and the pixel's box; the rest of its variance is the PSF's."""
    scale = np.abs(np.asarray(matrix, np.float64)).sum(axis=1)
    return (fill_factor * scale) ** 2 / 12 + np.asarray(shear_per_frame, np.float64) ** 2 / 12 + 1.0 / 12


def min_gap(points: np.ndarray) -> float:
    """The smallest distance between two of ``points`` (N, 2)."""
    from scipy.spatial import cKDTree

    distances, _ = cKDTree(points).query(points, k=2)
    return float(distances[:, 1].min())


def spot_centroids(image: np.ndarray, predicted: np.ndarray, radius: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Intensity centroids (row, col) of spots near ``predicted`` positions (N, 2), within ``radius`` pixels.

    Returns the centroids; per spot, the intensity-weighted variance (row, col); the
    fraction of each window's light in its outermost ring of pixels (near 0 for a spot that
    the window holds whole; a spot larger than its window, or a neighbour's light, raises it);
    and each window's light above the image's median (NaN where the window leaves the image).
    """
    rows, cols = image.shape
    r = int(np.ceil(radius))
    centroids = np.full(predicted.shape, np.nan)
    variances = np.full(predicted.shape, np.nan)
    edges = np.full(len(predicted), np.nan)
    totals = np.full(len(predicted), np.nan)
    background = float(np.median(image))
    for idx, (pi, pj) in enumerate(predicted):
        i0, j0 = int(round(pi)), int(round(pj))
        if i0 - r < 0 or j0 - r < 0 or i0 + r >= rows or j0 + r >= cols:
            continue
        win = image[i0 - r : i0 + r + 1, j0 - r : j0 + r + 1] - background
        win = np.clip(win, 0, None)
        total = totals[idx] = win.sum()
        if total <= 0:
            continue
        ii, jj = np.mgrid[i0 - r : i0 + r + 1, j0 - r : j0 + r + 1]
        ci, cj = (win * ii).sum() / total, (win * jj).sum() / total
        centroids[idx] = ci, cj
        variances[idx] = (win * (ii - ci) ** 2).sum() / total, (win * (jj - cj) ** 2).sum() / total
        edges[idx] = 1.0 - win[1:-1, 1:-1].sum() / total
    return centroids, variances, edges, totals


#: The most the dots' light per mirror may differ, as a ratio, from the open capture's
#: around them: both show mirrors during frame 0 at their recorded LED power (an open
#: capture swept over later frames too is taken at frame 0's share of it, by the model),
#: so they agree (0.997, 1.001, 0.985 and 1.030 on simulated 48 x 48, 128 x 128,
#: 256 x 256 and 714 x 574 benches with a frame-0 flat; the dots' 10th to 90th percentile
#: within 2 %); an open
#: capture whose power was recorded twice too high scaled the whole video (9.3 instead of
#: 19.7 dB) with nothing said, 1.3 times too high cost 3 dB.
MAX_LIGHT_RATIO = 1.15


def dot_light_ratio(centroids: np.ndarray, light: np.ndarray, open_image: np.ndarray, matrix,
                    radius: float) -> float:
    """The median over dots of a dot's light (its window's, above the image's median) over the
    open capture's light per mirror there (its median in that window times the sensor pixels
    per DMD pixel, ``|det matrix|``)."""
    rows, cols = open_image.shape
    r = int(np.ceil(radius))
    per_mirror = _scale_px(matrix) ** 2
    ratios = []
    for (ci, cj), total in zip(centroids, light, strict=True):
        if not (np.all(np.isfinite((ci, cj))) and np.isfinite(total)):
            continue
        i0, j0 = int(round(ci)), int(round(cj))
        level = float(np.median(open_image[max(i0 - r, 0):min(i0 + r + 1, rows), max(j0 - r, 0):min(j0 + r + 1, cols)]))
        if level > 0:
            ratios.append(total / (level * per_mirror))
    return float(np.median(ratios)) if ratios else float("nan")


#: The least light a dot's window holds, as a fraction of the median window's, for its spot
#: to count as there: a window of noise alone holds a few per cent, a spot near the median.
MIN_SPOT_LIGHT = 0.25


#: The flat field's lit area, as a fraction of its model's peak, for a flat swept over the
#: whole exposure and for one of fewer frames (``calibrate(flat_frames=...)``). On a 714 x 574
#: mask frame (kernels) the swept flat's gain gave 1.33 % / 1.41 % / 1.50 % operator error
#: down to 0.1 / 0.2 / 0.3 of the peak; the first frame's alone 2.11 % / 2.20 % down to
#: 0.5 / 0.9.
FLAT_LIT_FRACTION = 0.1
PARTIAL_FLAT_LIT_FRACTION = 0.5


#: Largest 90th percentile of the dots' light in their windows' outer ring (of
#: :func:`spot_centroids`) for which the spots count as held whole. Measured on the bench's
#: captures: 0.015-0.03 with dots well apart; 0.10 in a 64 x 64 region whose dots 11 px
#: apart cut their 2 px spots symmetrically (residual 0.05 px); 0.33 where 5 px blurs lay
#: 21 px apart at 714 x 574 (residual 0.8 px, against 0.5 px with the dots twice as far).
MAX_EDGE_FRACTION = 0.15

DISTORTION_MODELS = ("none", "radial", "poly3", "poly4", "poly5")
"""Distortion models of :func:`fit_geometry`: affine only; one radial term (``k1``); a
polynomial of orders 2 to 3, 4 or 5 (``Geometry.distortion_poly``)."""


def distortion_unknowns(model: str) -> int:
    """Unknowns per sensor axis of a :data:`DISTORTION_MODELS` fit (affine part included)."""
    return {"none": 3, "radial": 4}.get(model) or 3 + len(distortion_terms(int(model.removeprefix("poly"))))


def distortion_model(geometry: Geometry) -> str:
    """The :data:`DISTORTION_MODELS` name of a geometry's distortion."""
    if geometry.distortion_poly:
        return f"poly{distortion_order(len(geometry.distortion_poly))}"
    return "radial" if geometry.distortion_k1 else "none"


class DotsTooClose(ParameterError):
    """The calibration dots' spots do not fit their windows: the dots must be further apart."""


class MissingSpots(ParameterError):
    """A dot shown has no spot in frame 0 (a camera mirrored or rotated against the DMD, dead mirrors)."""


class LayoutMismatch(ParameterError):
    """The dots sit where the other DMD layout (diamond or square) puts them, not where the declared one does."""


#: A fit's RMS residual (sensor px) above which the other DMD layout is tried on the dots
#: (:class:`LayoutMismatch`); a right layout leaves 0.01-0.1 px, a wrong one half a pitch's
#: image on every odd row (about 0.3 px on a grid of both parities).
LAYOUT_CHECK_PX = 0.2


class ScaleMismatch(ParameterError):
    """The fitted scale is more than :data:`MAX_SCALE_FACTOR` off the design's (``fitted``,
    ``design``: sensor px per DMD px)."""

    def __init__(self, name, value, allowed, *, fitted: float, design: float):
        super().__init__(name, value, allowed)
        self.fitted, self.design = fitted, design


#: The most the calibrated scale (sensor px per DMD px) may differ from the design's, as a
#: factor: the dots are looked for where the design puts them, so a fit this far off found
#: something else (spots merged into one, or off the sensor).
MAX_SCALE_FACTOR = 1.25


def _scale_px(matrix) -> float:
    """Sensor pixels per DMD pixel of a geometry's matrix (geometric mean of its singular values)."""
    return float(np.sqrt(abs(np.linalg.det(np.asarray(matrix, np.float64)))))


def within_factor(value: float, reference: float, factor: float) -> bool:
    """Whether ``value`` is finite and within a factor ``factor`` (> 1) of ``reference`` (> 0)."""
    return bool(np.isfinite(value) and reference / factor <= value <= reference * factor)


def fit_geometry(
    dmd_points: np.ndarray,
    sensor_points: np.ndarray,
    *,
    diamond: bool = False,
    centre: tuple[float, float] | None = None,
    distortion: str = "radial",
) -> tuple[dict, float]:
    """Least-squares fit of ``sensor = offset + A (m, n') + distortion`` to matched points.

    ``n'`` is the column with the diamond half-pixel shift applied; ``distortion`` one of
    :data:`DISTORTION_MODELS`, linearised about the affine positions and solved jointly
    with the affine part.

    Returns
    -------
    fields : dict
        :class:`~physics.Geometry` arguments: ``matrix``, ``offset`` (at the points' own
        time), ``distortion_k1``, ``centre``, ``distortion_poly``, ``distortion_scale_px``.
    rms : float
        RMS residual (sensor px) of the points.
    """
    check_choice("distortion", distortion, DISTORTION_MODELS)
    ok = np.all(np.isfinite(sensor_points), axis=1)
    if ok.sum() < 6:
        raise ParameterError("calibration captures", int(ok.sum()), "too few dots were found (need >= 6)")
    m, n = dmd_points[ok, 0], dmd_points[ok, 1] + (0.5 * (dmd_points[ok, 0] % 2) if diamond else 0.0)
    p = sensor_points[ok]
    c = np.asarray(centre if centre is not None else p.mean(axis=0), np.float64)
    affine = np.stack([np.ones_like(m), m, n], axis=1)
    coef, *_ = np.linalg.lstsq(affine, p, rcond=None)
    k1, poly, scale = 0.0, np.zeros((0, 2)), 1.0
    if distortion == "radial":
        # Linearised radial term about c: (p_affine - c) |p_affine - c|^2 times k1, solved jointly.
        for _ in range(3):
            q = affine @ coef - c
            radial = q * (q**2).sum(axis=1, keepdims=True)
            X = np.zeros((2 * len(m), 7))
            X[0::2, 0:3], X[1::2, 3:6] = affine, affine
            X[0::2, 6], X[1::2, 6] = radial[:, 0], radial[:, 1]
            sol, *_ = np.linalg.lstsq(X, p.reshape(-1), rcond=None)
            coef = np.stack([sol[0:3], sol[3:6]], axis=1)
            k1 = float(sol[6])
    elif distortion.startswith("poly"):
        order = int(distortion[4:])
        scale = float(np.max(np.linalg.norm(p - c, axis=1)))
        for _ in range(3):
            q = (affine @ coef - c) / scale
            X = np.concatenate([affine, distortion_design(q[:, 0], q[:, 1], order)], axis=1)
            sol, *_ = np.linalg.lstsq(X, p, rcond=None)
            coef, poly = sol[:3], sol[3:]
    fields = {"matrix": tuple(map(tuple, np.stack([coef[1], coef[2]], axis=1).tolist())),  # columns: d/dm, d/dn
              "offset": tuple(coef[0].tolist()), "distortion_k1": k1, "centre": tuple(c.tolist()),
              "distortion_poly": tuple(map(tuple, poly.tolist())), "distortion_scale_px": scale}
    fitted = _fitted_points(fields, diamond, dmd_points[ok])
    return fields, float(np.sqrt(np.mean(((fitted - p) ** 2).sum(axis=1))))


def _fitted_points(fields: dict, diamond: bool, dmd_points: np.ndarray) -> np.ndarray:
    """Sensor positions (N, 2) of ``dmd_points`` under :func:`fit_geometry`'s ``fields`` (no sweep)."""
    geometry = Geometry(shear_per_frame=(0.0, 0.0), diamond=diamond, **fields)
    return np.stack(geometry.dmd_to_sensor(dmd_points[:, 0], dmd_points[:, 1], 0.0), axis=1)


def choose_distortion(dmd_points: np.ndarray, sensor_points: np.ndarray, *, diamond: bool = False,
                      folds: int = 5, seed: int = 0) -> tuple[str, dict[str, float]]:
    """The distortion model (of :data:`DISTORTION_MODELS`) that best predicts held-out dots.

    Each model is fitted ``folds`` times, each time without one of ``folds`` seeded random
    parts of the dots, and scored by the RMS error (sensor px) on the part left out; a
    model needs at least twice as many dots per fit as its unknowns per axis. The
    simplest model within 2 % of the best score wins (the next order must earn its terms).

    Returns
    -------
    model : str
    scores : dict
        Held-out RMS error per model tried.
    """
    ok = np.all(np.isfinite(sensor_points), axis=1)
    dmd_points, sensor_points = dmd_points[ok], sensor_points[ok]
    part = np.random.default_rng(seed).permutation(len(dmd_points)) % folds
    centre = tuple(sensor_points.mean(axis=0)) if len(sensor_points) else None
    scores = {}
    for model in DISTORTION_MODELS:
        if (folds - 1) / folds * len(dmd_points) < 2 * distortion_unknowns(model):
            break
        errors = []
        for k in range(folds):
            fields, _ = fit_geometry(dmd_points[part != k], sensor_points[part != k], diamond=diamond, centre=centre,
                                     distortion=model)
            held = part == k
            errors.append(((_fitted_points(fields, diamond, dmd_points[held]) - sensor_points[held]) ** 2).sum(axis=1))
        scores[model] = float(np.sqrt(np.mean(np.concatenate(errors))))
    if not scores:
        return "none", scores
    best = min(scores.values())
    return next(model for model, score in scores.items() if score <= 1.02 * best), scores


def psf_field(points: np.ndarray, sigma: np.ndarray, sensor_shape: tuple[int, int], *, grid: int = 5,
              min_dots: int = 3) -> tuple[tuple[float, ...], ...]:
    """The blur across the field, as ``Geometry.psf_sigma_field_px``: the median of the dots'
    sigma (sensor px) in each of ``grid`` x ``grid`` equal regions of the sensor.

    Fewer regions where there are fewer than ``min_dots`` dots per region on average; a
    region with fewer than ``min_dots`` (beyond the lit area, say) takes the value of the
    nearest region that has them.
    """
    ok = np.all(np.isfinite(points), axis=1) & np.isfinite(sigma)
    points, sigma = points[ok], sigma[ok]
    if len(sigma) == 0:
        return ((0.0,),)
    grid = max(1, min(grid, int(np.sqrt(len(points) / min_dots))))
    rows, cols = sensor_shape
    gi = np.clip((points[:, 0] * grid / rows).astype(int), 0, grid - 1)
    gj = np.clip((points[:, 1] * grid / cols).astype(int), 0, grid - 1)
    field = np.full((grid, grid), np.nan)
    for i in range(grid):
        for j in range(grid):
            region = sigma[(gi == i) & (gj == j)]
            if len(region) >= min_dots:
                field[i, j] = np.median(region)
    filled = np.argwhere(np.isfinite(field))
    if len(filled) == 0:
        return ((float(np.median(sigma)),),)
    for i, j in np.argwhere(~np.isfinite(field)):
        nearest = filled[np.argmin(((filled - (i, j)) ** 2).sum(axis=1))]
        field[i, j] = field[tuple(nearest)]
    return tuple(map(tuple, field.tolist()))


def calibrate(
    capture: Capture,
    *,
    dmd_shape: tuple[int, int],
    T: int,
    sensor_shape: tuple[int, int],
    frame_period_s: float,
    t0_s: float,
    nominal: Geometry,
    fill_factor: float = 1.0,
    config_hash: str,
    dot_spacing: int = 16,
    dot_pattern: np.ndarray | None = None,
    distortion: str = "auto",
    footprint_samples: np.ndarray | None = None,
    flat_smoothing_px: float = 4.0,
    refinements: int = 2,
    channels: np.ndarray | None = None,
    pixel_response: np.ndarray | None = None,
    max_edge_fraction: float | None = MAX_EDGE_FRACTION,
    max_light_ratio: float | None = None,
    measure_psf: bool = True,
    flat_frames: int | None = None,
) -> Calibration:
    """Estimate the sensor <-> DMD geometry and the flat field from captures.

    Parameters
    ----------
    capture : callable
        ``capture(pattern (H, W), t_start_s, t_end_s) -> (rows, cols)`` linear image.
    dmd_shape, sensor_shape : (int, int)
    T : int
        Frames of the measurement that will use this calibration.
    frame_period_s, t0_s : float
        Frame period and the start time of frame 0 (s).
    nominal : Geometry
        The design values (paraxial magnification and shear), only used to find the dots.
    fill_factor : float
        Linear fill factor of a mirror (side fraction), from the DMD specification.
    config_hash : str
        Hash of the optical configuration, stored for the consistency check.
    dot_spacing : int
        DMD pixels between calibration dots (of :func:`dot_grid`).
    dot_pattern : (H, W) array, optional
        The dot pattern to show instead of the :func:`dot_grid` (a lab's own): its open
        pixels are the dots, isolated single mirrors.
    distortion : str
        The distortion model, one of :data:`DISTORTION_MODELS`, or ``"auto"``: the one that
        predicts held-out dots best (:func:`choose_distortion`).
    footprint_samples : (K, 2) array, optional
        One mirror's reflecting area, from the DMD specification (kept in the result).
    flat_smoothing_px : float
        Gaussian sigma (sensor pixels) of the smoothing of the flat field and of its model,
        within the lit area, before their ratio is taken; 0 keeps the ratio per pixel (with
        ``flat_frames = 1`` only). The
        ratio is the relay's relative illumination, smooth on this scale, so smoothing
        removes a capture's noise (a noisy per-pixel gain would be a fixed-pattern error of
        the operator) and compares the swept flat with a model that is exact in its local
        mean (:func:`physics.open_response`).
    refinements : int
        Times the dots are found again in windows centred on the previous fit (0: once,
        in windows centred on ``nominal``'s prediction).
    channels : (rows, cols) int array, optional
        Colour channel of each sensor pixel (a Bayer sensor's
        :meth:`~optics_sim.sensor.Sensor.channel_map`). The dot captures are divided by
        each channel's response (:func:`channel_response`) before their centroids are
        taken, and the flat field is smoothed within each channel, so the gain keeps the
        colour filters' response. None: one channel.
    pixel_response : (rows, cols) array, optional
        The sensor's own per-pixel response (PRNU, mean about 1), measured apart from the
        optics (a flat of the bare sensor under uniform light). The captures are divided
        by it before they are analysed and the gain is multiplied by it, so the flat
        field's smoothing removes the captures' noise and keeps each pixel's response.
        None: the smoothing averages the pixels' response away (a 1 % rms PRNU is then
        a 1 % per-pixel error of the operator).
    max_edge_fraction : float or None
        :class:`DotsTooClose` is raised when the 90th percentile of the dots' light in
        their windows' outer ring exceeds it (:data:`MAX_EDGE_FRACTION`); None: not checked.
    max_light_ratio : float or None
        The most the dots' light per mirror may differ from the open capture's
        (:func:`dot_light_ratio`, where the windows hold their spots): a lab's captures at
        wrongly recorded LED powers (:data:`MAX_LIGHT_RATIO`); None, as for simulated
        captures, whose powers are the render's own: not checked.
    measure_psf : bool
        Measure the optics' point spread across the field from the dot captures
        (:func:`~optics_sim.bench.psf_fit.choose_psf`, with T > 1): kept as
        ``geometry.psf_kernels`` where it predicts a held-out capture better than the
        Gaussians; False: the Gaussians only.
    flat_frames : int, optional
        Frame windows, from frame 0, that the open-DMD capture (the flat field) spans: T
        (None, the default) sweeps the open DMD across every pixel a shot lights, so each
        pixel's gain is measured where the shots' light reaches it; 1 leaves the pixels that
        only later frames reach, and the edges of the first frame's light, to the model
        (the operator's error on a 714 x 574 mask frame 2.11 % with 1, 1.33 % with T).

    Returns
    -------
    Calibration
    """
    check_choice("distortion", distortion, ("auto", *DISTORTION_MODELS))
    flat_frames = T if flat_frames is None else check_int("flat_frames", flat_frames, low=1, high=T)
    if flat_smoothing_px <= 0 and flat_frames > 1:
        raise ParameterError("flat_smoothing_px", flat_smoothing_px, f"> 0 for a flat field swept over {flat_frames} "
                             "frames (its model is exact in its local means, not pixel by pixel), or flat_frames = 1")
    if pixel_response is not None:
        pixel_response = check_array("pixel_response", pixel_response, ndim=2)
        if pixel_response.shape != tuple(sensor_shape) or not np.all(pixel_response > 0):
            raise ParameterError("pixel_response", f"shape {pixel_response.shape}",
                                 f"positive values of the sensor shape {tuple(sensor_shape)}")
    if dot_pattern is None:
        pattern, dots = dot_grid(dmd_shape, dot_spacing)
    else:
        pattern, dots = dot_pattern, dots_of(dot_pattern, dmd_shape)
    radius = dot_window_radius(dots, nominal.matrix)
    if distortion != "auto" and len(dots) < 2 * distortion_unknowns(distortion):
        raise ParameterError("distortion", distortion, f"a model that {len(dots)} dots determine: "
                             f"{distortion} has {distortion_unknowns(distortion)} unknowns per axis and needs at "
                             f"least {2 * distortion_unknowns(distortion)} dots (or 'auto')")

    frames = (0, T - 1) if T > 1 else (0,)
    images = {k: capture(pattern, t0_s + k * frame_period_s, t0_s + (k + 1) * frame_period_s) for k in frames}
    open_image = capture(np.ones(dmd_shape, np.float32), t0_s, t0_s + flat_frames * frame_period_s)
    if pixel_response is not None:
        images = {k: image / pixel_response for k, image in images.items()}
        open_image = open_image / pixel_response
    channels = np.zeros(sensor_shape, np.int8) if channels is None else np.asarray(channels)
    response = channel_response(open_image, channels)
    colour = len(np.unique(channels)) > 1
    if colour:
        # A Bayer mosaic would pull each dot's centroid towards its brighter pixels.
        images = {k: image / response[channels] for k, image in images.items()}

    def centroids_at(frame: int, guess: Geometry):
        predicted = np.stack(guess.dmd_to_sensor(dots[:, 0], dots[:, 1], frame + 0.5), axis=1)
        return spot_centroids(images[frame], predicted, radius)

    # The windows are centred on the predicted dots; a window off its dot cuts the spot on
    # one side and pulls the centroid towards the prediction. Centred again on the fit, the
    # design values (off by 0.3 % in magnification: 1.6 px at the 714 x 574 edge) no longer
    # bias the result.
    guess, model = nominal, distortion
    design_sweep = float(np.hypot(*nominal.shear_per_frame))  # sensor px per frame
    for _ in range(1 + refinements):
        first, variances, edges, light = centroids_at(0, guess)
        if distortion == "auto":
            model, _ = choose_distortion(dots, first, diamond=nominal.diamond)
        fields, rms = fit_geometry(dots, first, diamond=nominal.diamond, distortion=model)
        last = centroids_at(T - 1, guess)[0] if T > 1 else first
        both = np.all(np.isfinite(first) & np.isfinite(last), axis=1)
        if T > 1 and not both.any():
            raise ParameterError("calibration", f"no dot found in both frame 0 and frame {T - 1}",
                                 f"dots whose spots fit their windows ({2 * radius:.0f} sensor px wide), to measure "
                                 f"the sweep; in a frame the design's sweep smears a dot over {design_sweep:.3g} px")
        shear = (np.median((last[both] - first[both]) / max(T - 1, 1), axis=0) if T > 1
                 else np.asarray(nominal.shear_per_frame))
        # A dot's centroid during frame 0 sits half a frame of sweep past the frame's start.
        guess = Geometry(shear_per_frame=tuple(np.asarray(shear, float).tolist()), diamond=nominal.diamond,
                         **fields).translated(-0.5 * shear)
    if rms > LAYOUT_CHECK_PX and np.unique(dots[:, 0] % 2).size == 2:
        _, other = fit_geometry(dots, first, diamond=not nominal.diamond, distortion=model)
        if other < 0.5 * rms:
            declared, shown = ("diamond", "square") if nominal.diamond else ("square", "diamond")
            raise LayoutMismatch("dmd.layout", declared, f"the layout the dots show: on odd and even DMD rows "
                                 f"they fit a {shown} lattice to {other:.3f} px and the {declared} one to only "
                                 f"{rms:.3f} px")
    unlit = np.flatnonzero(light < MIN_SPOT_LIGHT * np.nanmedian(light))
    if unlit.size:
        shown = ", ".join(f"({m:.0f}, {n:.0f})" for m, n in dots[unlit[:4]]) + (" ..." if unlit.size > 4 else "")
        raise MissingSpots("calibration", f"no spot in frame 0 for {unlit.size} of the {len(dots)} dots shown "
                             f"(DMD pixels {shown})", "a spot for every dot: a camera mirrored or rotated against "
                             "the DMD (an asymmetric dots pattern, such as the default grid less its top-right "
                             "dot, shows it thus; a lab turns the frames by camera.orientation), dead mirrors, or "
                             "dots the design geometry misplaces")
    fitted, design = _scale_px(fields["matrix"]), _scale_px(nominal.matrix)
    if not within_factor(fitted, design, MAX_SCALE_FACTOR):
        raise ScaleMismatch("calibration", f"{fitted:.4g} sensor px per DMD px",
                            f"within a factor {MAX_SCALE_FACTOR:g} of the design's {design:.4g}: the dots were "
                            "not found where the design puts them (spots merged or off the sensor, or the "
                            "design's magnification wrong)", fitted=fitted, design=design)
    seen = int(np.isfinite(first).all(axis=1).sum())
    if T > 1 and seen - int(both.sum()) > max(1, 0.1 * seen):
        raise ParameterError("calibration", f"{seen - int(both.sum())} of the {seen} dots of frame 0 not found in "
                             f"frame {T - 1}", f"each dot in both frames: the design's sweep ({design_sweep:.4g} px "
                             "per frame) puts the last frame's "
                             "windows beside its dots (and a fit then matches them to their neighbours), or the "
                             "streak leaves the sensor")
    edge = float(np.nanpercentile(edges, 90))
    if max_edge_fraction is not None and edge > max_edge_fraction:
        # A spot cut by its window (or with a neighbour's light in it) has its centroid and
        # blur wrong; with 5 px blurs 21 px apart the residual was 0.8 px instead of 0.5.
        raise DotsTooClose("dot pattern", f"dots {min_gap(dots @ np.asarray(fields['matrix']).T):.0f} sensor px "
                           f"apart with {edge:.0%} of their windows' light at the windows' edges",
                           f"at most {max_edge_fraction:.0%}: dots further apart for this blur")

    # Blur: spot variance = footprint box + in-frame sweep box + pixel box + PSF, per dot.
    matrix = np.asarray(fields["matrix"])
    psf_variance = variances - box_variance(matrix, fill_factor, shear)
    psf_sigma = float(np.sqrt(max(np.min(np.nanmedian(psf_variance, axis=0)), 0.0)))
    dot_sigma = np.sqrt(np.clip(np.min(psf_variance, axis=1), 0.0, None))
    geometry = dataclasses.replace(guess, footprint=(fill_factor, fill_factor), psf_sigma_px=psf_sigma,
                                   psf_sigma_field_px=psf_field(first, dot_sigma, sensor_shape))

    unblurred = dataclasses.replace(geometry, psf_sigma_px=0.0, psf_sigma_field_px=(), psf_kernels=())
    open_sharp = open_response(unblurred, dmd_shape, sensor_shape, frames=flat_frames,
                               footprint_samples=footprint_samples)
    # A flat swept over the whole exposure ends where the shots' light ends, so its ratio to
    # the model belongs to the gain down to the light's edges; a shorter one's edges lie
    # inside the shots' light, and its ratio there is the model's edge, not the pixels'.
    lit_fraction = FLAT_LIT_FRACTION if flat_frames == T else PARTIAL_FLAT_LIT_FRACTION
    open_model = blur(geometry, open_sharp)

    if max_light_ratio is not None and edge <= MAX_EDGE_FRACTION:  # windows that hold their spots
        frame_0 = open_image
        if flat_frames > 1:
            # frame 0's share of the swept flat, by the model (near the sweep's ends fewer
            # frames than flat_frames light a pixel)
            share = open_response(unblurred, dmd_shape, sensor_shape, footprint_samples=footprint_samples)
            frame_0 = np.divide(open_image * blur(geometry, share), open_model, out=np.zeros(open_model.shape),
                                where=open_model > 1e-6 * open_model.max())
        ratio = dot_light_ratio(first, light, frame_0 / response[channels] if colour else frame_0,
                                fields["matrix"], radius)
        if not within_factor(ratio, 1.0, max_light_ratio):
            raise ParameterError("calibration", f"dots with {ratio:.3g} times the light per mirror of the open "
                                 f"capture", f"within a factor {max_light_ratio:g}: both show mirrors during frame 0 "
                                 "(the open capture for it and later frames), so the LED power recorded for one of "
                                 "them (its led_relative_power) is wrong, or a frame of another capture is among "
                                 "its files")

    def flat_field(model: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Gain, lit area and throughput from the open capture against ``model``, the open DMD
        blurred as the operator blurs it."""
        # Pixels the open DMD barely reaches keep their channel's response (their ratio is
        # noise; 1 on a monochrome sensor). The median over the lit area (of the most
        # responsive colour channel) is the overall throughput, which the measurement
        # shares; keep only the relative response, per pixel (with its colour).
        lit = model > lit_fraction * model.max()
        gain = response[channels].astype(np.float32)
        if flat_smoothing_px > 0:
            for channel in np.unique(channels):
                where = lit & (channels == channel)
                gain[where] = (_masked_gaussian(open_image, where, flat_smoothing_px)[where]
                               / _masked_gaussian(model, where, flat_smoothing_px)[where])
        else:
            gain[lit] = open_image[lit] / model[lit]
        throughput = float(np.median(gain[lit & (channels == np.argmax(response))]))
        gain[lit] /= throughput
        return gain, lit, throughput

    gain, lit, throughput = flat_field(open_model)
    psf_errors = None
    if T > 1 and measure_psf:
        # The dot captures in the flat field's units (divided by it and the throughput, a
        # colour's response put back where the captures were divided by it).
        scale = throughput * gain / (response[channels] if colour else 1.0)
        captures = [np.where(lit, images[k] / np.where(lit, scale, 1.0), 0.0) for k in frames]
        sharp = [sharp_image(pattern, k, geometry, sensor_shape, footprint_samples) for k in frames]
        kernels, psf_errors = choose_psf(sharp, captures, lit, geometry)
        if kernels:
            geometry = dataclasses.replace(geometry, psf_kernels=kernels)
            gain, lit, throughput = flat_field(blur(geometry, open_sharp))
    white_balance = None
    if colour:
        # White balance: a Bayer frame divided by its channels' responses is one image, and
        # the operator keeps only the flat field within each channel. Left in the operator's
        # gain, the weak red and blue rows cost the least-squares expansion 2.8 dB.
        white_balance = response[channels].astype(np.float32)
        gain /= white_balance
    if pixel_response is not None:
        gain *= pixel_response
    return Calibration(
        geometry=geometry,
        gain=gain.astype(np.float32),
        dmd_shape=tuple(dmd_shape),
        sensor_shape=tuple(sensor_shape),
        T=T,
        config_hash=config_hash,
        throughput=throughput,
        residual_px=rms,
        psf_errors=psf_errors,
        footprint_samples=footprint_samples,
        colour_response=white_balance,
    )


def channel_response(open_image: np.ndarray, channels: np.ndarray) -> np.ndarray:
    """Each colour channel's response to an open DMD relative to the most responsive one, (C,).

    The medians of each channel's pixels where they are lit (above half that channel's
    maximum): the same area for every channel, where neighbouring pixels see the same
    irradiance.
    """
    levels = np.zeros(int(channels.max()) + 1)
    for c in range(len(levels)):
        values = open_image[channels == c]
        if values.size and values.max() > 0:
            levels[c] = np.median(values[values > 0.5 * values.max()])
    if levels.max() <= 0:
        raise ParameterError("open capture", "no light", "an open DMD that lights the sensor")
    return np.maximum(levels / levels.max(), 1e-6)


def _masked_gaussian(image: np.ndarray, where: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian smoothing of ``image`` over the pixels ``where`` only (normalised by their weight)."""
    from scipy.ndimage import gaussian_filter

    weight = gaussian_filter(where.astype(np.float64), sigma_px)
    total = gaussian_filter(np.where(where, image, 0.0).astype(np.float64), sigma_px)
    return np.divide(total, weight, out=np.zeros_like(total), where=weight > 0)


def calibration_key(setup: BenchSetup) -> str:
    """Hash of what a calibration depends on: the optics, rendering and timing, not noise seeds or the scene.

    The sensor enters through its QE (the wavelength sampling) and its photo-response
    pattern (PRNU: its rms, its seed and the ROI's place on the array), which every
    capture carries; its temporal noise does not enter the noise-free calibration
    captures. The version of the calibration method enters too (:data:`METHOD_VERSION`).
    """
    sensor = setup.sensor
    key = {
        "method_version": METHOD_VERSION,
        "bench": to_dict(setup.bench),
        "render": to_dict(dataclasses.replace(setup.render, seed=0)),
        "exposure": to_dict(setup.exposure),
        "qe": [sensor.qe, list(sensor.qe_curve_nm), [list(r) for r in sensor.qe_curve], sensor.cfa,
               list(sensor.cfa_qe)],
        "prnu": [sensor.prnu_rms, sensor.seed, sensor.array_rows_px, sensor.array_cols_px],
        "camera": [setup.camera.shear_dmd_px_per_frame, setup.camera.dot_spacing],
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:16]


def dot_spacing_in(setup: BenchSetup, spacing: int | None = None) -> int:
    """The mirrors between calibration dots that a setup's DMD region has room for: ``spacing``
    (default ``camera.dot_spacing``), or less in a small region, which still gets a 4 x 4 grid."""
    rows, cols = setup.bench.dmd.shape
    return min(setup.camera.dot_spacing if spacing is None else spacing, max(4, min(rows, cols) // MIN_DOT_LINES))


def calibration_dots(setup: BenchSetup, spacing: int | None = None) -> np.ndarray:
    """The dot pattern of a setup's calibration: a :func:`dot_grid` every ``spacing`` mirrors
    (default ``camera.dot_spacing``; fewer in small regions, which still get a 4 x 4 grid), its
    rows as far apart on the DMD as its columns (more rows apart where rows are closer than
    the pitch)."""
    dmd = setup.bench.dmd
    rows, cols = dmd.shape
    spacing = dot_spacing_in(setup, spacing)
    row_spacing = min(max(spacing, round(spacing / dmd.row_spacing)), max(4, rows // MIN_DOT_LINES))
    if row_spacing % 2 == 0:
        # Odd, for dots on both row parities (dot_grid): one row less keeps a denser grid unless
        # its rows come closer than ODD_ROW_GAP_PITCHES or one row more leaves too few of them.
        lines = len(dot_lines(rows, row_spacing + 1, spacing // 2))
        closer = (row_spacing - 1) * dmd.row_spacing >= ODD_ROW_GAP_PITCHES or lines < MIN_DOT_LINES
        row_spacing += -1 if closer else 1
    return dot_grid((rows, cols), spacing, row_spacing=row_spacing)[0]


#: The closest rows of calibration dots (in pitches) that :func:`calibration_dots` gives up a
#: row for: in a 48 x 24 region 5 pitches apart left a residual of 0.155 px, 7 apart 0.083.
ODD_ROW_GAP_PITCHES = 7


#: Rays per mirror of a dot capture, in multiples of the engine's budget (rays-per-mirror
#: engines): the dots are few mirrors, so their renders cost little at any budget, and a
#: dot's centroid carries the render's Monte-Carlo noise (0.11 px per dot at 714 x 574 at
#: the plain budget, where the 5-7 px blurs spread a dot's rays over 200 pixels).
DOT_BUDGET_FACTOR = 16


def capture_budget(camera: BenchCamera, pattern: np.ndarray) -> float | None:
    """The render budget of a calibration capture of ``pattern``: None (the engine's) or, for
    a rays-per-mirror engine, a quarter of it for the open-DMD flat and
    :data:`DOT_BUDGET_FACTOR` times it for a dot pattern (at most 1 % of the mirrors lit).

    The flat lights every mirror, and its ratio to the model is smoothed
    (``flat_smoothing_px``), so a quarter of the budget keeps it below the noise of a
    per-pixel flat at the full budget (at 714 x 574 the flat was most of the time).
    """
    (budget_name, budget), = camera.engine.sampling.items()
    if budget_name != "rays_per_mirror":
        return None
    lit = float(np.mean(pattern > 0))
    if lit == 1.0:
        return max(1, budget // 4)
    return budget * DOT_BUDGET_FACTOR if lit <= 0.01 else None


#: Edge fraction of a glance (:func:`crowding`) above which a simulated calibration shows
#: its dots twice as far apart without calibrating first: :data:`MAX_EDGE_FRACTION` with
#: room for the glance's own error (measured, T = 31, default bench: 0.36 with dots 16
#: mirrors apart and 0.02 with 32 at 714 x 574; 0.11 and 0.01 at 600 x 480; 0.09 with 8
#: and 0.02 with 16 at 256 x 256).
GLANCE_EDGE_FRACTION = 2 * MAX_EDGE_FRACTION


def crowding(camera: BenchCamera, pattern: np.ndarray, nominal: Geometry) -> float:
    """How much of their windows' light a dot pattern's spots put at the windows' edges, at a glance.

    One render of ``pattern`` during frame 0 at the engine's plain budget (a sixteenth of
    a dot capture's), its dots' windows placed by the ``nominal`` geometry: the 90th
    percentile of :func:`spot_centroids`' edge fractions. At 714 x 574 with dots 16
    mirrors apart it took 0.6 s, where the calibration that :class:`DotsTooClose` ended
    took two dot captures of 4.2 s each and their analysis.
    """
    setup = camera.setup
    dots = dots_of(pattern, setup.bench.dmd.shape)
    period = setup.exposure.frame_period_s
    image = camera.exposure_image(pattern, 0.0, period, seed=6_999_999)
    predicted = np.stack(nominal.dmd_to_sensor(dots[:, 0], dots[:, 1], 0.5), axis=1)
    return float(np.nanpercentile(spot_centroids(image, predicted, dot_window_radius(dots, nominal.matrix))[2], 90))


def calibrate_camera(camera: BenchCamera, setup_hash: str, *, log=print) -> Calibration:
    """Simulated lab calibration through the same renderer and sensor pixels.

    The captures are noise-free (a lab averages many frames) but keep the sensor's
    photo-response non-uniformity: a lab's flat field is taken through the same pixels
    as its shots, so the calibrated gain holds their PRNU (1 % rms by default, which
    left out is a 1 % per-pixel error of the operator).

    Starts from ``camera.dot_spacing`` and, like a lab whose dots blur into each other,
    shows dots twice as far apart while their spots do not fit their windows and the
    region has room for them (a small region keeps its 4 x 4 dots, windows cut or not):
    at a glance (:func:`crowding`, before any capture of them) or after calibrating
    (:class:`DotsTooClose`). Each capture is rendered once, with the galvo's jitter drawn
    anew unless it repeats (``bench.galvo.jitter_repeats``).
    """
    setup = camera.setup
    rendered = {}
    prnu = camera.sensor.prnu_gain(setup.bench.roi_shape)
    camera = camera.other_sweep(1)

    def capture(pattern, t0, t1):
        key = (hashlib.sha256(pattern.tobytes()).hexdigest(), t0, t1)
        if key not in rendered:
            # In the LED's configured radiometry, not a shot's signal-level scale: one
            # calibration then serves every shot of this configuration, whatever its scene.
            rendered[key] = prnu * camera.exposure_image(pattern, t0, t1, seed=7_000_001 + len(rendered),
                                                         budget=capture_budget(camera, pattern))
        return rendered[key]

    rows, cols = setup.bench.dmd.shape
    nominal = nominal_geometry(setup)
    spacing, check = dot_spacing_in(setup), MAX_EDGE_FRACTION
    if spacing < setup.camera.dot_spacing:
        log(f"calibration: dots {spacing} mirrors apart, not camera.dot_spacing = {setup.camera.dot_spacing}: a "
            f"{rows} x {cols} region has room for a {MIN_DOT_LINES} x {MIN_DOT_LINES} grid at most that far apart")
    while True:
        pattern = calibration_dots(setup, spacing)
        wider = dot_spacing_in(setup, 2 * spacing)
        roomy = calibration_dots(setup, wider).sum() < pattern.sum()
        if roomy and (glance := crowding(camera, pattern, nominal)) > GLANCE_EDGE_FRACTION:
            log(f"calibration: a glance at dots {spacing} mirrors apart finds {glance:.0%} of their windows' "
                f"light at the windows' edges; dots {wider} mirrors apart instead")
            spacing = wider
            continue
        try:
            calibration = calibrate(
                capture,
                dmd_shape=(rows, cols),
                T=setup.exposure.n_frames,
                sensor_shape=setup.bench.roi_shape,
                frame_period_s=setup.exposure.frame_period_s,
                t0_s=0.0,
                nominal=nominal,
                fill_factor=math.sqrt(setup.bench.dmd.fill_factor),
                config_hash=setup_hash,
                dot_pattern=pattern,
                footprint_samples=footprint_samples(setup.bench.dmd),
                channels=camera.channels,
                pixel_response=prnu,
                max_edge_fraction=check,
            )
            return dataclasses.replace(calibration, dot_spacing=spacing)
        except DotsTooClose as err:
            if not roomy:
                log(f"calibration: {err}; no room for dots further apart in this region: kept")
                check = None
            else:
                log(f"calibration: {err}; dots {wider} mirrors apart instead of {spacing}")
                spacing = wider


def calibration_for(camera: BenchCamera, *, log=print) -> Calibration:
    """The calibration of a camera's setup: reused from ``camera.calibration_file`` when it was made
    for this configuration, else from the artefact cache (:func:`optics_sim.cache.artifact_cache`),
    else calibrated now (and written to the file when one is named)."""
    setup = camera.setup
    key = calibration_key(setup)
    path = Path(setup.camera.calibration_file) if setup.camera.calibration_file else None
    if path is not None and path.is_file():
        try:
            calibration = load_calibration(path, expected_hash=key)
            log(f"calibration reused from {path}")
            return calibration
        except ParameterError as err:
            log(f"calibration file not reused: {err}")
    calibration = artifact_cache(key, lambda: calibrate_camera(camera, key, log=log), name="calibration")
    if path is not None:
        save_calibration(path, calibration)
    return calibration
