"""Optical glasses: refractive index and internal transmittance as functions of wavelength.

Two dispersion formulas are needed for the COSUP relay's achromats: Schott's
three-term Sellmeier formula (N-BK7, SF2, N-SF11) and Hikari's polynomial
(E-BAF11, published only in that form). Coefficients are the catalogue values
listed in ``shared/docs/bench-facts.md``; the formulas take the wavelength in
micrometres internally, callers pass nanometres.

The same formula code serves numpy arrays (analyses, validation) and Dr.Jit
arrays (the tracer, one index per ray), since it uses only arithmetic and a
square root chosen by the argument's type.

The internal transmittance (the glass's own absorption, surface reflections apart) is
the catalogues' table: Schott's for 25 mm of glass, Hikari's for 10 mm, as their
Zemax AGF catalogues list it (``IT`` lines), 400-700 nm. Over another thickness ``d``
it is ``tau(d) = tau_ref ** (d / d_ref)`` (Beer-Lambert).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from physics._validate import ParameterError, check_choice


def _sqrt(x):
    if type(x).__module__.startswith("drjit"):
        import drjit as dr

        return dr.sqrt(x)
    return np.sqrt(x)


@dataclass(frozen=True)
class Glass:
    """A glass with its dispersion formula.

    Parameters
    ----------
    name : str
        Catalogue name, e.g. ``"N-BK7"``.
    formula : {'sellmeier', 'hikari'}
        ``'sellmeier'``: ``n^2 - 1 = sum_i B_i l^2 / (l^2 - C_i)`` with
        ``coefficients = (B1, B2, B3, C1, C2, C3)`` (C in um^2).
        ``'hikari'``: ``n^2 = A0 + A1 l^2 + A2 l^-2 + A3 l^-4 + A4 l^-6 + A5 l^-8``
        with ``coefficients = (A0, ..., A5)``.
    coefficients : tuple of float
        Formula coefficients, wavelength ``l`` in micrometres.
    valid_nm : (float, float)
        Wavelength range in nm over which the catalogue states the formula.
    transmittance : tuple of (float, float)
        The catalogue's internal transmittance: ``(wavelength_nm, tau)`` pairs in
        increasing wavelength, ``tau`` over ``transmittance_thickness_mm`` of glass.
    transmittance_thickness_mm : float
        Thickness of the catalogue's sample (mm).
    """

    name: str
    formula: Literal["sellmeier", "hikari"]
    coefficients: tuple[float, ...]
    valid_nm: tuple[float, float]
    transmittance: tuple[tuple[float, float], ...]
    transmittance_thickness_mm: float

    def __post_init__(self):
        check_choice("formula", self.formula, ("sellmeier", "hikari"))
        if len(self.coefficients) != 6:
            raise ParameterError("coefficients", self.coefficients, "expected 6 numbers")

    def check_wavelength(self, wavelength_nm, name: str = "wavelength_nm") -> None:
        """Raise ParameterError if any wavelength (nm) is outside the formula's range."""
        wl = np.asarray(wavelength_nm, dtype=float)
        low, high = self.valid_nm
        if not np.all((wl >= low) & (wl <= high)):
            raise ParameterError(
                name, wavelength_nm,
                f"{self.name} ({self.formula} formula) is valid for {low:g}-{high:g} nm")

    def internal_transmittance(self, wavelength_nm, thickness_mm):
        """Share of the light that ``thickness_mm`` of the glass passes (absorption only).

        Parameters
        ----------
        wavelength_nm : float or array
            Vacuum wavelength (nm), within the catalogue's table.
        thickness_mm : float or array
            Path length in the glass (mm), >= 0.

        Returns
        -------
        float or ndarray
            ``tau(wavelength) ** (thickness / transmittance_thickness_mm)``, ``tau``
            interpolated linearly between the catalogue's wavelengths.
        """
        wl, d = np.asarray(wavelength_nm, dtype=float), np.asarray(thickness_mm, dtype=float)
        table = np.asarray(self.transmittance, dtype=float)
        low, high = table[0, 0], table[-1, 0]
        if not np.all((wl >= low) & (wl <= high)):
            raise ParameterError("wavelength_nm", wavelength_nm,
                                 f"{self.name}'s internal transmittance is tabulated for {low:g}-{high:g} nm")
        if not np.all(d >= 0):
            raise ParameterError("thickness_mm", thickness_mm, "a path length >= 0 mm")
        return np.interp(wl, table[:, 0], table[:, 1]) ** (d / self.transmittance_thickness_mm)

    def index(self, wavelength_nm):
        """Refractive index at ``wavelength_nm``.

        Parameters
        ----------
        wavelength_nm : float, numpy array or Dr.Jit array
            Vacuum wavelength in nm. numpy/float input is range-checked; Dr.Jit
            input (one value per ray) is not, since that would force an evaluation:
            the tracer checks its band once instead.

        Returns
        -------
        Same type as the input: the index (dimensionless).
        """
        if not type(wavelength_nm).__module__.startswith("drjit"):
            self.check_wavelength(wavelength_nm)
            wavelength_nm = np.asarray(wavelength_nm, dtype=float)
        l2 = (wavelength_nm * 1e-3) * (wavelength_nm * 1e-3)
        c = self.coefficients
        if self.formula == "sellmeier":
            n2 = 1.0 + c[0] * l2 / (l2 - c[3]) + c[1] * l2 / (l2 - c[4]) + c[2] * l2 / (l2 - c[5])
        else:
            inv = 1.0 / l2
            n2 = c[0] + c[1] * l2 + inv * (c[2] + inv * (c[3] + inv * (c[4] + inv * c[5])))
        return _sqrt(n2)


GLASSES: dict[str, Glass] = {
    g.name: g
    for g in (
        Glass("N-BK7", "sellmeier",
              (1.03961212, 0.231792344, 1.01046945, 0.00600069867, 0.0200179144, 103.560653),
              (300.0, 2500.0),
              ((400, 0.992), (405, 0.993), (420, 0.993), (436, 0.992), (460, 0.993), (500, 0.994),
               (546, 0.996), (580, 0.995), (620, 0.994), (660, 0.994), (700, 0.996)), 25.0),
        Glass("SF2", "sellmeier",
              (1.40301821, 0.231767504, 0.939056586, 0.0105795466, 0.0493226978, 112.405955),
              (370.0, 2500.0),
              ((400, 0.954), (405, 0.962), (420, 0.975), (436, 0.982), (460, 0.988), (500, 0.993),
               (546, 0.995), (580, 0.995), (620, 0.995), (660, 0.994), (700, 0.996)), 25.0),
        Glass("N-SF11", "sellmeier",
              (1.73759695, 0.313747346, 1.89878101, 0.013188707, 0.0623068142, 155.23629),
              (370.0, 2500.0),
              ((400, 0.60), (405, 0.67), (420, 0.81), (436, 0.87), (460, 0.92), (500, 0.953),
               (546, 0.978), (580, 0.984), (620, 0.981), (660, 0.981), (700, 0.985)), 25.0),
        Glass("E-BAF11", "hikari",
              (2.71954649, -0.0100472501, 0.0200301385, 4.65868302e-4, -7.51633336e-6,
               1.77544989e-6),
              (400.0, 700.0),
              # 440 nm as the catalogue lists it, below its neighbours
              ((400, 0.970), (420, 0.988), (440, 0.944), (460, 0.997), (480, 0.999), (500, 0.999),
               (550, 0.999), (600, 0.999), (650, 0.997), (700, 0.998)), 10.0),
    )
}
"""The glasses of the two catalogue achromats, by catalogue name."""


def get_glass(name: str) -> Glass:
    """Return the glass called ``name`` (one of :data:`GLASSES`)."""
    return GLASSES[check_choice("glass", name, GLASSES)]
