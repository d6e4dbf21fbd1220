"""The bench layout: DMD -> lens 1 -> lens 2 -> intermediate image -> lens 3 -> galvo -> lens 4 -> sensor.

Positions are measured along the *unfolded* optical axis ``s`` (mm), with the DMD
at ``s = 0``. Every spacing comes from the paraxial data of the lenses actually
used (:meth:`Lens.paraxial` at the design wavelength), not from nominal focal
lengths:

- lens 1 is turned round (its flat-ish flint side towards the DMD, the strongly
  curved crown side towards the collimated space) and placed one front focal
  distance from the DMD; lens 3 likewise from the intermediate image;
- lens 1's rear focal point coincides with lens 2's front focal point (relay 1 is
  afocal; not telecentric: its stop is lens 2's first surface, 49.5 mm past that
  focal point, so the chief rays leave the DMD at 0.0089 rad per mm of field), and
  lens 3's rear focal point with lens 4's front focal point, where the galvo mirror
  sits (the Fourier plane of relay 2);
- the intermediate image is lens 2's rear focal plane; the paraxial sensor plane
  is lens 4's rear focal plane. Where the sensor finally goes (best focus plus
  ``defocus_um``) is decided by the tracer, see
  :meth:`optics_sim.optics.tracer.RelayTracer.best_focus_shift_mm`.

Frames (docs/architecture.md): segment 1 (DMD to galvo) runs along +z of the DMD
frame; the galvo folds the axis to +x; the sensor's ``u`` axis is the DMD frame's
+z, ``v`` its +y, so that the sensor frame is the sensor's face seen looking along
the light. In these coordinates the relay maps DMD ``(x, y)`` to about
``M * (x, y)`` with ``M = +0.668``: the two relay inversions cancel and the
mirror's parity flip is absorbed in the sensor frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np

from physics._validate import ParameterError, check_choice, check_int, check_positive, check_range

from ..config import require_derived
from .dmd import DMDConfig
from .galvo import GalvoConfig
from .glass import get_glass
from .lenses import CATALOGUE, get_lens, sphere_sag

ROLES = ("lens1", "lens2", "lens3", "lens4")
"""The four lens positions, in the order light from the DMD meets them."""


@dataclass(frozen=True)
class BenchConfig:
    """The relay optics and the sensor placement.

    Parameters
    ----------
    lens1 : str
        Catalogue name (:data:`optics_sim.optics.lenses.CATALOGUE`) of the first lens
        (as the three below).
    lens2 : str
    lens3 : str
    lens4 : str
    ideal : bool
        Replace every lens by an aberration-free thin lens of the same EFL.
    design_wavelength_nm : float
        Wavelength (nm) at which the spacings are derived.
    band_nm : (float, float)
        Wavelength band (nm) over which best focus is chosen; it must lie inside
        every glass formula's range.
    focus : {'best', 'paraxial'}
        Sensor at the minimum-RMS-spot plane over field and band, or at lens 4's
        paraxial rear focal plane at the design wavelength.
    defocus_um : float
        Extra sensor shift along the axis (um), positive away from lens 4.
    sensor_pitch_um : float or None
        Sensor pixel pitch (um). None: the camera's, ``sensor.pitch_um``, set by the
        bench setup (:func:`optics_sim.bench.setup.effective_setup`).
    sensor_rows, sensor_cols : int or None
        Size of the whole sensor chip in pixels. None: ``sensor.array_rows_px`` and
        ``sensor.array_cols_px``, set by the bench setup.
    roi_rows, roi_cols : int or None
        Region of interest in pixels. None: the streak plus ``camera.margin_px``, set by
        the bench setup.
    roi_offset_mm : (float, float)
        ROI centre ``(du, dv)`` on the sensor (mm) from the optical axis.
    sensor_tilt_deg : (float, float)
        Sensor rotation about its ``u`` and its ``v`` axis (degrees).
    pupil_margin : float
        Relative enlargement of the sampled pupil beyond the paraxial stop image,
        so that aberrated rays through the stop edge are not missed.
    dmd : DMDConfig
        The DMD pattern region.
    galvo : GalvoConfig
        The galvo mirror.
    """

    lens1: str = "AC508-075-A"
    lens2: str = "AC127-050-A"
    lens3: str = "AC508-075-A"
    lens4: str = "AC508-075-A"
    ideal: bool = False
    design_wavelength_nm: float = 525.0
    band_nm: tuple[float, float] = (505.0, 545.0)
    focus: Literal["best", "paraxial"] = "best"
    defocus_um: float = 0.0
    sensor_pitch_um: float | None = None
    sensor_rows: int | None = None
    sensor_cols: int | None = None
    roi_rows: int | None = None
    roi_cols: int | None = None
    roi_offset_mm: tuple[float, float] = (0.0, 0.0)
    sensor_tilt_deg: tuple[float, float] = (0.0, 0.0)
    pupil_margin: float = 0.08
    dmd: DMDConfig = field(default_factory=DMDConfig)
    galvo: GalvoConfig = field(default_factory=GalvoConfig)

    def __post_init__(self):
        for role in ROLES:
            check_choice(f"bench.{role}", getattr(self, role), CATALOGUE)
        check_positive("bench.design_wavelength_nm", self.design_wavelength_nm)
        lo, hi = (float(v) for v in self.band_nm)
        if not lo <= self.design_wavelength_nm <= hi:
            raise ParameterError("bench.band_nm", self.band_nm,
                                 f"a band (low, high) in nm containing design_wavelength_nm="
                                 f"{self.design_wavelength_nm}")
        for role in ROLES:
            CATALOGUE[getattr(self, role)].check_wavelength([lo, hi], "bench.band_nm")
        check_choice("bench.focus", self.focus, ("best", "paraxial"))
        check_range("bench.defocus_um", self.defocus_um, -5000.0, 5000.0)
        if self.sensor_pitch_um is not None:
            check_positive("bench.sensor_pitch_um", self.sensor_pitch_um)
        for name in ("sensor_rows", "sensor_cols", "roi_rows", "roi_cols"):
            if getattr(self, name) is not None:
                check_int(f"bench.{name}", getattr(self, name), low=1)
        for name, limit in (("roi_offset_mm", 1e3), ("sensor_tilt_deg", 45.0)):
            value = getattr(self, name)
            if len(value) != 2:
                raise ParameterError(f"bench.{name}", value, "a pair of numbers")
            for v in value:
                check_range(f"bench.{name}", v, -limit, limit)
        if None not in (self.sensor_pitch_um, self.sensor_rows, self.sensor_cols, self.roi_rows, self.roi_cols):
            self._check_roi_on_chip()
        check_range("bench.pupil_margin", self.pupil_margin, 0.0, 1.0)

    def _check_roi_on_chip(self) -> None:
        if self.roi_rows > self.sensor_rows or self.roi_cols > self.sensor_cols:
            raise ParameterError("bench.roi_rows", (self.roi_rows, self.roi_cols),
                                 f"an ROI within the {self.sensor_rows} x {self.sensor_cols} chip")
        chip = (0.5 * self.sensor_cols * self.pitch_mm, 0.5 * self.sensor_rows * self.pitch_mm)
        roi = (0.5 * self.roi_cols * self.pitch_mm, 0.5 * self.roi_rows * self.pitch_mm)
        for k in range(2):
            if abs(self.roi_offset_mm[k]) + roi[k] > chip[k] * (1 + 1e-9):
                raise ParameterError("bench.roi_offset_mm", self.roi_offset_mm,
                                     "an offset that keeps the ROI on the sensor chip "
                                     f"(half size {chip[0]:.3f} x {chip[1]:.3f} mm)")

    @property
    def pixel_pitch_um(self) -> float:
        """Sensor pixel pitch (um): ``sensor_pitch_um``, which must be set (or derived)."""
        return require_derived("bench.sensor_pitch_um", self.sensor_pitch_um, "sensor.pitch_um")

    @property
    def pitch_mm(self) -> float:
        """Sensor pixel pitch (mm)."""
        return self.pixel_pitch_um * 1e-3

    @property
    def roi_shape(self) -> tuple[int, int]:
        """``(roi_rows, roi_cols)``, the rendered sensor region in pixels."""
        source = "the streak of the scene and camera.margin_px"
        return require_derived("bench.roi_rows", self.roi_rows, source), require_derived("bench.roi_cols",
                                                                                      self.roi_cols, source)

    def pixel_centres_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres ``(u, v)`` of the ROI's pixels on the sensor.

        Returns
        -------
        u, v : (roi_rows, roi_cols) ndarray
            Sensor-plane coordinates in mm (docs/architecture.md, sensor frame).
        """
        rows, cols = self.roi_shape
        i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        u = (j - (cols - 1) / 2) * self.pitch_mm + self.roi_offset_mm[0]
        v = ((rows - 1) / 2 - i) * self.pitch_mm + self.roi_offset_mm[1]
        return u, v


@dataclass(frozen=True)
class PlacedSurface:
    """A refracting surface (or an ideal thin lens) at its place on the unfolded axis.

    Attributes
    ----------
    s_mm : float
        Vertex position on the unfolded axis (mm).
    curvature : float
        ``1 / R`` (1/mm) in the forward direction; 0 for a plane.
    semi_diameter_mm : float
        Clear-aperture radius (mm).
    glass_after : str or None
        Glass after the surface in the forward direction (None: air).
    ideal_efl_mm : float or None
        Focal length of an ideal thin lens at this plane (None for a real surface).
    element : str
        Which lens it belongs to (``"lens1"``, ...).
    """

    s_mm: float
    curvature: float
    semi_diameter_mm: float
    glass_after: str | None
    ideal_efl_mm: float | None
    element: str

    def power(self, n_before: float, n_after: float) -> float:
        """Paraxial power (1/mm)."""
        if self.ideal_efl_mm is not None:
            return 1.0 / self.ideal_efl_mm
        return (n_after - n_before) * self.curvature

    def sag(self, h_mm: float) -> float:
        """Surface height above its vertex plane at radius ``h_mm`` (mm)."""
        return sphere_sag(self.curvature, h_mm)


@dataclass(frozen=True)
class Layout:
    """Where everything sits on the unfolded axis, and the paraxial matrices between planes.

    Attributes
    ----------
    bench : BenchConfig
    ideal : bool
        Whether the lenses are ideal thin lenses.
    lenses : dict
        Role -> lens object as used (lenses 1 and 3 turned round).
    surfaces : tuple of PlacedSurface
        All surfaces in forward order.
    s_image_mm, s_galvo_mm, s_sensor_paraxial_mm : float
        Intermediate image, galvo pivot and paraxial sensor plane (mm).
    """

    bench: BenchConfig
    ideal: bool
    lenses: dict
    surfaces: tuple[PlacedSurface, ...]
    s_image_mm: float
    s_galvo_mm: float
    s_sensor_paraxial_mm: float

    def matrix(self, s_from: float, s_to: float, wavelength_nm: float) -> np.ndarray:
        """Paraxial ``(y, n u)`` matrix from plane ``s_from`` to plane ``s_to`` (forward, mm).

        Surfaces with ``s_from < s <= s_to`` refract; the galvo acts as a plane mirror
        (no power), its tilt is handled by the callers.
        """
        m = np.eye(2)
        s, n = s_from, self._index_at(s_from, wavelength_nm)
        for surf in self.surfaces:
            if not s_from < surf.s_mm <= s_to:
                continue
            m = np.array([[1.0, (surf.s_mm - s) / n], [0.0, 1.0]]) @ m
            n_after = get_glass(surf.glass_after).index(wavelength_nm) if surf.glass_after else 1.0
            m = np.array([[1.0, 0.0], [-surf.power(n, n_after), 1.0]]) @ m
            s, n = surf.s_mm, n_after
        return np.array([[1.0, (s_to - s) / n], [0.0, 1.0]]) @ m

    def _index_at(self, s_mm: float, wavelength_nm: float) -> float:
        glass = None
        for surf in self.surfaces:
            if surf.s_mm <= s_mm:
                glass = surf.glass_after
        return get_glass(glass).index(wavelength_nm) if glass else 1.0

    @cached_property
    def relay1_magnification(self) -> float:
        """Paraxial lateral magnification DMD -> intermediate image at the design wavelength."""
        return float(self.matrix(0.0, self.s_image_mm, self.bench.design_wavelength_nm)[0, 0])

    @cached_property
    def magnification(self) -> float:
        """Paraxial DMD -> sensor magnification in frame coordinates (``u = M x``)."""
        m = self.matrix(0.0, self.s_sensor_paraxial_mm, self.bench.design_wavelength_nm)
        return float(m[0, 0])

    @cached_property
    def f4_mm(self) -> float:
        """EFL of lens 4 at the design wavelength (mm)."""
        return self.lenses["lens4"].paraxial(self.bench.design_wavelength_nm).efl_mm

    @property
    def image_shift_mm_per_rad(self) -> float:
        """Paraxial image motion on the sensor per radian of galvo rotation, ``2 f4`` (mm/rad)."""
        return 2.0 * self.f4_mm

    @property
    def magnification_px(self) -> float:
        """Paraxial DMD -> sensor magnification in pixels: sensor pixels per DMD pixel pitch (signed).

        Its magnitude is the pixel ratio of the sensitivity studies (about 1.31 on the
        paper's bench: a 10.8 um DMD pitch imaged at 0.668 onto 5.5 um pixels).
        """
        return self.magnification * self.bench.dmd.pitch_um / self.bench.pixel_pitch_um


def _place(lens, role: str, s0: float, ideal: bool) -> list[PlacedSurface]:
    if ideal:
        return [PlacedSurface(s0, 0.0, lens.semi_diameter_mm, None, lens.efl_mm, role)]
    out, s = [], s0
    for surf in lens.surfaces:
        out.append(PlacedSurface(s, surf.curvature, surf.semi_diameter_mm, surf.glass_after,
                                 None, role))
        s += surf.thickness_mm
    return out


def _check_clearance(surfaces: list[PlacedSurface], s_galvo: float, galvo: GalvoConfig,
                     s_sensor: float) -> None:
    """Raise if consecutive elements overlap (sags at the clear-aperture edge included)."""
    for a, b in zip(surfaces[:-1], surfaces[1:], strict=True):
        if a.element == b.element:
            continue
        h = min(a.semi_diameter_mm, b.semi_diameter_mm)
        gap = b.s_mm + b.sag(h) - a.s_mm - a.sag(h)
        if gap <= 0:
            raise ParameterError(f"bench.{b.element}", b.element,
                                 f"elements that do not overlap: {a.element} and {b.element} "
                                 f"cross ({gap:.3f} mm clearance)")
    # The tilted mirror reaches half its diameter times sin(fold) along the axis.
    reach = 0.5 * galvo.mirror_diameter_mm * math.sin(math.radians(galvo.fold_deg))
    before = max(s.s_mm + max(0.0, s.sag(s.semi_diameter_mm)) for s in surfaces
                 if s.s_mm < s_galvo)
    after = min(s.s_mm + min(0.0, s.sag(s.semi_diameter_mm)) for s in surfaces
                if s.s_mm > s_galvo)
    if s_galvo - reach <= before or s_galvo + reach >= after:
        raise ParameterError("galvo.mirror_diameter_mm", galvo.mirror_diameter_mm,
                             "a mirror small enough not to overlap lenses 3 and 4 "
                             f"(it reaches {reach:.1f} mm along the axis)")
    last = surfaces[-1]
    if s_sensor <= last.s_mm + max(0.0, last.sag(last.semi_diameter_mm)):
        raise ParameterError("bench.defocus_um", None, "a sensor plane behind lens 4")


def build_layout(bench: BenchConfig, *, ideal: bool | None = None) -> Layout:
    """Place the lenses from their paraxial data.

    Parameters
    ----------
    bench : BenchConfig
    ideal : bool, optional
        Override ``bench.ideal``.

    Returns
    -------
    Layout
    """
    ideal = bench.ideal if ideal is None else bool(ideal)
    wl = bench.design_wavelength_nm
    lenses = {role: get_lens(getattr(bench, role), ideal=ideal, design_wavelength_nm=wl)
              for role in ROLES}
    lenses["lens1"] = lenses["lens1"].flipped()
    lenses["lens3"] = lenses["lens3"].flipped()
    par = {role: lens.paraxial(wl) for role, lens in lenses.items()}
    s = {"lens1": par["lens1"].ffd_mm}
    s["lens2"] = s["lens1"] + par["lens1"].length_mm + par["lens1"].bfl_mm + par["lens2"].ffd_mm
    s_image = s["lens2"] + par["lens2"].length_mm + par["lens2"].bfl_mm
    s["lens3"] = s_image + par["lens3"].ffd_mm
    s_galvo = s["lens3"] + par["lens3"].length_mm + par["lens3"].bfl_mm
    s["lens4"] = s_galvo + par["lens4"].ffd_mm
    s_sensor = s["lens4"] + par["lens4"].length_mm + par["lens4"].bfl_mm
    surfaces = [p for role in ROLES for p in _place(lenses[role], role, s[role], ideal)]
    _check_clearance(surfaces, s_galvo, bench.galvo, s_sensor + bench.defocus_um * 1e-3)
    layout = Layout(bench, ideal, lenses, tuple(surfaces), s_image, s_galvo, s_sensor)
    _check_roi_sees_image(bench, layout)
    return layout


def _check_roi_sees_image(bench: BenchConfig, layout: Layout) -> None:
    """Raise if the ROI lies outside the (swept) paraxial image of the DMD pattern.

    Checked once the ROI, the pattern region and the sweep are known (a bench setup
    derives them); a partial standalone bench skips it.
    """
    if None in (bench.roi_rows, bench.roi_cols, bench.sensor_pitch_um, bench.dmd.rows, bench.dmd.cols,
                bench.galvo.span_rad):
        return
    m = abs(layout.magnification)
    hx, hy = bench.dmd.half_extent_mm
    sweep = layout.image_shift_mm_per_rad * 0.5 * bench.galvo.span_rad
    image = ((m * hx + sweep), m * hy)
    roi = (0.5 * bench.roi_cols * bench.pitch_mm, 0.5 * bench.roi_rows * bench.pitch_mm)
    for k in range(2):
        if abs(bench.roi_offset_mm[k]) >= image[k] + roi[k]:
            raise ParameterError("bench.roi_offset_mm", bench.roi_offset_mm,
                                 "an ROI that overlaps the image of the DMD pattern "
                                 f"(half size {image[0]:.3f} x {image[1]:.3f} mm incl. sweep)")
