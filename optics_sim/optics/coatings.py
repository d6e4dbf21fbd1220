"""The relay's surfaces as coated and its glass: each surface's reflectance, and the transmission the relay keeps.

An air-glass surface of the Thorlabs doublets carries their "-A" broadband AR coating
(:data:`AR_REFLECTANCE`); a cemented interface is uncoated, Fresnel at normal incidence
from the two glasses' indices at the wavelength. The glass absorbs over its thickness
(:meth:`~optics_sim.optics.glass.Glass.internal_transmittance`), taken as its mean over
the axial beam's footprint: a disc of the paraxial marginal ray's height, the ray from
the DMD's centre that the smallest clear aperture (the stop) lets through. On the
catalogue bench the 2-inch doublets' beams are 5-9 mm in radius, under 0.4 of their
clear aperture, so their N-SF11 flints, 3.0 mm thick at the centre, pass 3.1-3.3 mm of
glass on average (5.8 mm over the whole clear aperture). One factor at the design
wavelength serves the whole band: across 505-545 nm it varies by +-0.5 % (0.976-0.985).
"""

from __future__ import annotations

import math

import numpy as np

from .bench import build_layout
from .glass import get_glass

AR_REFLECTANCE = 0.005
"""Reflectance of a "-A" coated air-glass surface (Thorlabs: average below 0.5 % over 400-700 nm)."""


def surface_reflectance(surfaces, k: int, wavelength_nm: float) -> float:
    """Reflectance of surface ``k`` of a segment's ``surfaces``: the coating's, or Fresnel for a cemented one."""
    surf = surfaces[k]
    before = surfaces[k - 1].glass_after if k > 0 and surfaces[k - 1].element == surf.element else None
    if before is None or surf.glass_after is None:
        return AR_REFLECTANCE
    n1, n2 = (float(np.asarray(get_glass(g).index(wavelength_nm))) for g in (before, surf.glass_after))
    return ((n1 - n2) / (n1 + n2)) ** 2


def marginal_heights_mm(layout, wavelength_nm: float) -> np.ndarray:
    """Height (mm) at each of ``layout.surfaces`` of the paraxial marginal ray from the DMD's centre.

    The ray's slope is the largest that every clear aperture passes (the paraxial
    aperture stop's)."""
    unit = np.array([layout.matrix(0.0, surf.s_mm, wavelength_nm)[0, 1] for surf in layout.surfaces])
    limits = np.array([surf.semi_diameter_mm for surf in layout.surfaces]) / np.maximum(np.abs(unit), 1e-12)
    return np.abs(unit) * limits.min()


def mean_thickness_mm(front, back, radius_mm: float, samples: int = 64) -> float:
    """Mean distance (mm) between two consecutive surfaces over a centred disc of ``radius_mm`` (area-weighted)."""
    h = (np.arange(samples) + 0.5) / samples * radius_mm
    gap = (back.s_mm + np.array([back.sag(x) for x in h])) - (front.s_mm + np.array([front.sag(x) for x in h]))
    return float(np.sum(np.abs(gap) * h) / np.sum(h))


def relay_transmission(bench, wavelength_nm: float) -> dict:
    """The share of the light that the relay passes, surface by surface and through its glass, and its galvo mirror.

    Parameters
    ----------
    bench : BenchConfig
        Its four doublets (ideal lenses, ``bench.ideal``, have no surfaces and pass
        everything) and its galvo.
    wavelength_nm : float

    Returns
    -------
    dict
        ``coatings``: the product of ``1 - R`` over every lens surface; ``surfaces``: how
        many; ``glass``: the product of the glasses' internal transmittance over their
        mean thickness; ``lenses``: ``coatings x glass``; ``galvo``: the mirror's
        reflectance (``bench.galvo.reflectance``); ``total``: ``lenses x galvo``.
    """
    layout = None if bench.ideal else build_layout(bench)
    surfaces = layout.surfaces if layout else ()
    coatings = math.prod(1.0 - surface_reflectance(surfaces, k, wavelength_nm) for k in range(len(surfaces)))
    heights = marginal_heights_mm(layout, wavelength_nm) if layout else ()
    glass = math.prod(
        float(get_glass(a.glass_after).internal_transmittance(
            wavelength_nm, mean_thickness_mm(a, b, 0.5 * (heights[k] + heights[k + 1]))))
        for k, (a, b) in enumerate(zip(surfaces[:-1], surfaces[1:], strict=True))
        if a.glass_after is not None and a.element == b.element)
    galvo = bench.galvo.reflectance
    return {"coatings": coatings, "surfaces": len(surfaces), "glass": glass, "lenses": coatings * glass,
            "galvo": galvo, "total": coatings * glass * galvo}
