"""Optical glasses: refractive index as a function of wavelength.

Two dispersion formulas are needed for the COSUP relay's achromats: Schott's
three-term Sellmeier formula (N-BK7, SF2, N-SF11) and Hikari's polynomial
(E-BAF11, published only in that form). Coefficients are the catalogue values
listed in ``shared/docs/bench-facts.md``; the formulas take the wavelength in
micrometres internally, callers pass nanometres.

The same formula code serves numpy arrays (analyses, validation) and Dr.Jit
arrays (the tracer, one index per ray), since it uses only arithmetic and a
square root chosen by the argument's type.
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
    """

    name: str
    formula: Literal["sellmeier", "hikari"]
    coefficients: tuple[float, ...]
    valid_nm: tuple[float, float]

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
              (300.0, 2500.0)),
        Glass("SF2", "sellmeier",
              (1.40301821, 0.231767504, 0.939056586, 0.0105795466, 0.0493226978, 112.405955),
              (370.0, 2500.0)),
        Glass("N-SF11", "sellmeier",
              (1.73759695, 0.313747346, 1.89878101, 0.013188707, 0.0623068142, 155.23629),
              (370.0, 2500.0)),
        Glass("E-BAF11", "hikari",
              (2.71954649, -0.0100472501, 0.0200301385, 4.65868302e-4, -7.51633336e-6,
               1.77544989e-6),
              (400.0, 700.0)),
    )
}
"""The glasses of the two catalogue achromats, by catalogue name."""


def get_glass(name: str) -> Glass:
    """Return the glass called ``name`` (one of :data:`GLASSES`)."""
    return GLASSES[check_choice("glass", name, GLASSES)]
