"""Lens prescriptions: spherical/planar surfaces with clear apertures, and ideal thin lenses.

A :class:`Lens` is a sequence of :class:`Surface` objects in the order light meets
them when the lens is used *forwards* (the catalogue orientation: the strongly
curved crown side first, towards the collimated beam). :meth:`Lens.flipped`
returns the same lens turned around. Positions along the axis are relative to
the first vertex; the bench places lenses (``optics/bench.py``).

Paraxial figures (EFL, BFL, front focal distance, principal planes) come from
the ``(y, n u)`` ray-transfer matrix of the surfaces at one wavelength, so the
bench spacings follow the real lens, not its nominal focal length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from physics._validate import ParameterError, check_choice, check_positive

from .glass import Glass, get_glass


def sphere_sag(curvature: float, h_mm: float) -> float:
    """Height (mm) of a sphere of ``curvature`` (1/mm) above its vertex plane at radius ``h_mm``."""
    c = curvature
    return c * h_mm * h_mm / (1.0 + math.sqrt(max(0.0, 1.0 - c * c * h_mm * h_mm)))


@dataclass(frozen=True)
class Surface:
    """One refracting surface.

    Parameters
    ----------
    radius_mm : float
        Radius of curvature in mm, positive when the centre of curvature lies
        after the vertex (along the direction of travel); ``math.inf`` for a plane.
    thickness_mm : float
        Axial distance to the next surface of the lens (mm); 0 for the last one.
    semi_diameter_mm : float
        Clear-aperture radius (mm); rays landing farther from the axis are clipped.
    glass_after : str or None
        Glass name after the surface, None for air.
    """

    radius_mm: float
    thickness_mm: float
    semi_diameter_mm: float
    glass_after: str | None = None

    def __post_init__(self):
        if self.radius_mm == 0 or math.isnan(self.radius_mm):
            raise ParameterError("radius_mm", self.radius_mm, "a non-zero radius or inf (plane)")
        check_positive("thickness_mm", self.thickness_mm, allow_zero=True)
        check_positive("semi_diameter_mm", self.semi_diameter_mm)
        if not math.isinf(self.radius_mm) and abs(self.radius_mm) < self.semi_diameter_mm:
            raise ParameterError(
                "radius_mm", self.radius_mm,
                f"|R| must be at least the semi-diameter {self.semi_diameter_mm} mm, "
                "otherwise the sphere cannot reach the edge of the clear aperture")
        if self.glass_after is not None:
            get_glass(self.glass_after)

    @property
    def curvature(self) -> float:
        """Curvature ``1 / R`` in 1/mm (0 for a plane)."""
        return 0.0 if math.isinf(self.radius_mm) else 1.0 / self.radius_mm

    def sag(self, h_mm: float) -> float:
        """Surface height ``z`` (mm) above the vertex plane at radial distance ``h_mm``."""
        return sphere_sag(self.curvature, h_mm)


@dataclass(frozen=True)
class Lens:
    """A real lens: refracting surfaces in forward order, air on both sides.

    Parameters
    ----------
    name : str
        Catalogue name (``"AC508-075-A"``).
    surfaces : tuple of Surface
        In the order light meets them; the last has ``glass_after=None``.

    Attributes
    ----------
    ideal : bool
        False for a real prescription (see :class:`IdealLens` for True).
    """

    name: str
    surfaces: tuple[Surface, ...]
    ideal = False

    def __post_init__(self):
        if not self.surfaces or self.surfaces[-1].glass_after is not None:
            raise ParameterError(f"{self.name}.surfaces", self.surfaces,
                                 "a non-empty sequence ending in air")
        for i, (a, b) in enumerate(zip(self.surfaces[:-1], self.surfaces[1:], strict=True)):
            h = min(a.semi_diameter_mm, b.semi_diameter_mm)
            edge = a.thickness_mm - a.sag(h) + b.sag(h)
            if a.thickness_mm <= 0 or edge <= 0:
                raise ParameterError(
                    f"{self.name}.surfaces[{i}].thickness_mm", a.thickness_mm,
                    f"surface {i + 1} cannot be reached: the surfaces cross inside the "
                    f"clear aperture (edge thickness {edge:.3f} mm must be > 0)")

    @property
    def length_mm(self) -> float:
        """Axial length from the first to the last vertex (mm)."""
        return float(sum(s.thickness_mm for s in self.surfaces[:-1]))

    @property
    def semi_diameter_mm(self) -> float:
        """Largest clear-aperture radius of the lens (mm)."""
        return max(s.semi_diameter_mm for s in self.surfaces)

    def glasses(self) -> tuple[Glass, ...]:
        """The distinct glasses of the lens."""
        return tuple(get_glass(n) for n in dict.fromkeys(
            s.glass_after for s in self.surfaces if s.glass_after))

    def check_wavelength(self, wavelength_nm, name: str = "wavelength_nm") -> None:
        """Raise ParameterError if a wavelength is outside any of the lens's glass formulas."""
        for glass in self.glasses():
            glass.check_wavelength(wavelength_nm, name)

    def flipped(self) -> Lens:
        """The same lens used the other way round (last surface first)."""
        s = self.surfaces
        out = []
        for i in range(len(s) - 1, -1, -1):
            out.append(Surface(
                radius_mm=-s[i].radius_mm,
                thickness_mm=s[i - 1].thickness_mm if i > 0 else 0.0,
                semi_diameter_mm=s[i].semi_diameter_mm,
                glass_after=s[i - 1].glass_after if i > 0 else None))
        return Lens(self.name, tuple(out))

    def matrix(self, wavelength_nm: float) -> np.ndarray:
        """Paraxial ``(y, n u)`` transfer matrix from the first to the last vertex.

        Parameters
        ----------
        wavelength_nm : float
            Wavelength in nm.

        Returns
        -------
        (2, 2) ndarray
            ``[[A, B], [C, D]]``; ``-1 / C`` is the EFL (mm).
        """
        n_before = 1.0
        m = np.eye(2)
        for surf in self.surfaces:
            n_after = get_glass(surf.glass_after).index(wavelength_nm) if surf.glass_after else 1.0
            power = (n_after - n_before) * surf.curvature
            m = np.array([[1.0, 0.0], [-power, 1.0]]) @ m
            if surf.thickness_mm > 0:
                m = np.array([[1.0, surf.thickness_mm / n_after], [0.0, 1.0]]) @ m
            n_before = n_after
        return m

    def paraxial(self, wavelength_nm: float) -> Paraxial:
        """Paraxial figures at one wavelength (see :class:`Paraxial`)."""
        self.check_wavelength(wavelength_nm)
        return Paraxial.from_matrix(self.matrix(float(wavelength_nm)), self.length_mm)


@dataclass(frozen=True)
class Paraxial:
    """First-order figures of a lens in air (all in mm).

    Attributes
    ----------
    efl_mm : float
        Effective focal length.
    bfl_mm : float
        Back focal length: last vertex to the rear focal point.
    ffd_mm : float
        Front focal distance: front focal point to the first vertex (positive when
        the focal point lies before the lens).
    length_mm : float
        First to last vertex.
    """

    efl_mm: float
    bfl_mm: float
    ffd_mm: float
    length_mm: float

    @classmethod
    def from_matrix(cls, m: np.ndarray, length_mm: float) -> Paraxial:
        (a, _), (c, d) = m
        return cls(efl_mm=float(-1.0 / c), bfl_mm=float(-a / c), ffd_mm=float(-d / c),
                   length_mm=float(length_mm))


@dataclass(frozen=True)
class IdealLens:
    """An aberration-free, dispersion-free thin lens.

    It maps a ray's height ``h`` and slope ``t`` (tangent of its angle) to
    ``t - h / f`` at one plane, which images every plane onto its conjugate
    perfectly, at every wavelength.

    Parameters
    ----------
    name : str
        Name (the ideal stand-in for a catalogue lens keeps that lens's name).
    efl_mm : float
        Focal length (mm).
    semi_diameter_mm : float
        Clear-aperture radius (mm).
    """

    name: str
    efl_mm: float
    semi_diameter_mm: float
    ideal = True
    length_mm = 0.0

    def __post_init__(self):
        check_positive("efl_mm", self.efl_mm)
        check_positive("semi_diameter_mm", self.semi_diameter_mm)

    def flipped(self) -> IdealLens:
        """A thin lens is symmetric: itself."""
        return self

    def check_wavelength(self, wavelength_nm, name: str = "wavelength_nm") -> None:
        """Ideal lenses accept every wavelength."""

    def glasses(self) -> tuple[Glass, ...]:
        """No glass."""
        return ()

    def paraxial(self, wavelength_nm: float) -> Paraxial:
        """EFL = BFL = front focal distance = ``efl_mm`` at every wavelength."""
        return Paraxial(self.efl_mm, self.efl_mm, self.efl_mm, 0.0)


def _achromat(name, r1, r2, r3, tc1, tc2, crown, flint, diameter_mm, clear_fraction=0.9):
    sd = 0.5 * diameter_mm * clear_fraction
    return Lens(name, (
        Surface(r1, tc1, sd, crown),
        Surface(r2, tc2, sd, flint),
        Surface(r3, 0.0, sd, None),
    ))


CLEAR_APERTURE_FRACTION = 0.9
"""Clear aperture as a fraction of the mount diameter (Thorlabs: > 90 % of the diameter)."""

CATALOGUE: dict[str, Lens] = {
    lens.name: lens
    for lens in (
        _achromat("AC508-075-A", 50.80, -41.69, -247.70, 20.0, 3.0, "E-BAF11", "N-SF11", 50.8,
                  CLEAR_APERTURE_FRACTION),
        _achromat("AC127-050-A", 27.36, -22.54, -91.83, 3.5, 1.5, "N-BK7", "SF2", 12.7,
                  CLEAR_APERTURE_FRACTION),
    )
}
"""Thorlabs achromatic doublets (Thorlabs' Zemax prescriptions), forward orientation."""


def get_lens(name: str, *, ideal: bool = False, design_wavelength_nm: float = 525.0):
    """Return the catalogue lens ``name``, or its ideal thin-lens stand-in.

    Parameters
    ----------
    name : str
        A key of :data:`CATALOGUE`.
    ideal : bool
        Return an :class:`IdealLens` with the real lens's EFL at
        ``design_wavelength_nm`` and its clear aperture.
    design_wavelength_nm : float
        Wavelength (nm) at which the ideal lens's focal length is taken.
    """
    lens = CATALOGUE[check_choice("lens", name, CATALOGUE)]
    if not ideal:
        return lens
    return IdealLens(name, lens.paraxial(design_wavelength_nm).efl_mm, lens.semi_diameter_mm)
