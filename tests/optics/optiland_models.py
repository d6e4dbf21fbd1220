"""Optiland models built from the same prescriptions, for the validation tests."""

from __future__ import annotations

import math

import numpy as np
from optiland import optic
from optiland.analysis import SpotDiagram
from optiland.materials import Material
from optiland.physical_apertures import RadialAperture

from optics_sim.optics.bench import Layout

# Optiland's refractiveindex.info catalogue names the makers explicitly.
MAKERS = {"N-BK7": "schott", "SF2": "schott", "N-SF11": "schott", "E-BAF11": "hikari"}


def _material(glass):
    return Material(glass, MAKERS[glass]) if glass else "air"


def lens_optic(lens, wavelength_nm: float, back_mm: float = 100.0):
    """A single catalogue lens at infinite conjugate, image plane ``back_mm`` after it."""
    o = optic.Optic()
    o.surfaces.add(index=0, radius=np.inf, thickness=np.inf)
    for i, s in enumerate(lens.surfaces):
        o.surfaces.add(index=i + 1, radius=s.radius_mm,
                       thickness=s.thickness_mm if i < len(lens.surfaces) - 1 else back_mm,
                       material=_material(s.glass_after), is_stop=(i == 0))
    o.surfaces.add(index=len(lens.surfaces) + 1)
    o.set_aperture(aperture_type="EPD", value=10.0)
    o.fields.set_type(field_type="angle")
    o.fields.add(y=0.0)
    o.wavelengths.add(value=wavelength_nm * 1e-3, is_primary=True)
    return o


def relay_optic(layout: Layout, s_sensor_mm: float, wavelength_nm: float, stop_s_mm: float,
                field_heights_mm):
    """The relay unfolded at the galvo (a plane mirror at rest changes nothing else).

    Every lens surface gets its clear aperture; the stop's is widened by 1 ppm so
    that rays aimed exactly at its edge (iterative aiming, ``float_by_stop_size``)
    are not clipped by round-off.
    """
    o = optic.Optic()
    surfs = layout.surfaces
    o.surfaces.add(index=0, radius=np.inf, thickness=surfs[0].s_mm)
    for i, s in enumerate(surfs):
        nxt = surfs[i + 1].s_mm if i + 1 < len(surfs) else s_sensor_mm
        radius = np.inf if s.curvature == 0 else 1.0 / s.curvature
        o.surfaces.add(index=i + 1, radius=radius, thickness=nxt - s.s_mm,
                       material=_material(s.glass_after),
                       is_stop=math.isclose(s.s_mm, stop_s_mm),
                       aperture=RadialAperture(r_max=s.semi_diameter_mm * (
                           1.0 + 1e-6 * math.isclose(s.s_mm, stop_s_mm))))
    o.surfaces.add(index=len(surfs) + 1)
    stop = next(s for s in surfs if math.isclose(s.s_mm, stop_s_mm))
    o.set_aperture(aperture_type="float_by_stop_size", value=stop.semi_diameter_mm)
    o.fields.set_type(field_type="object_height")
    for h in field_heights_mm:
        o.fields.add(y=float(h))
    o.wavelengths.add(value=wavelength_nm * 1e-3, is_primary=True)
    o.set_ray_aiming("iterative", max_iter=20, tol=1e-9)
    return o


def rms_spots_um(o, num_points: int = 64) -> list[float]:
    """Centroid-referenced RMS spot radius per field (um), uniform square pupil grid.

    Optiland's default hexapolar rings put a full ring on the stop edge, which
    over-weights marginal rays by a few per cent; the uniform grid samples the
    stop like :func:`optics_sim.optics.analysis.spot` does.
    """
    sd = SpotDiagram(o, num_rings=num_points, distribution="uniform", reference="centroid")
    return [float(r[0]) * 1e3 for r in sd.rms_spot_radius()]
