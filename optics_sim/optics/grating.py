"""The DMD as a 2-D reflective grating (scalar Fraunhofer): its orders, their efficiencies, the relay's share.

The mirror array is periodic on the lattice of :class:`~optics_sim.optics.dmd.DMDConfig`
(square, or rows shifted by half a pitch). A plane wave from the LED leaves it in
discrete orders ``(h, k)``, whose direction cosines are the incident ones plus
``lambda G_hk`` (``G_hk`` the reciprocal lattice vector), and whose efficiency is the
squared Fourier coefficient of one cell's reflectance: the mirror's area (the
mirror polygon, clipped as the renderer's footprint is) with the phase of its tilt (thin element,
``k (gamma_i + gamma_b) tan(tilt) (r . e_tilt)``, ``gamma_b`` the direction cosine of the
tilted mirror's specular beam), zero in the gaps. The orders sample the blaze envelope of
one tilted mirror; the efficiencies of all orders sum to the mirrors' coverage of the
cell (Parseval). The relay accepts the orders whose slopes fall in its
object-side acceptance disc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .dmd import DMDConfig, clip_to_cell, polygon_area


@dataclass(frozen=True)
class GratingOrders:
    """The propagating orders of one incidence.

    Attributes
    ----------
    h, k : (N,) int ndarray
        Order indices along the reciprocal vectors ``b1``, ``b2``.
    direction : (N, 3) ndarray
        Unit directions of the orders (DMD frame, +z away from the DMD).
    efficiency : (N,) ndarray
        Power of each order over the incident power on the cell.
    fill_factor : float
        The sum over every order, propagating or not: the mirrors' coverage of the cell
        (:func:`coverage`).
    """

    h: np.ndarray
    k: np.ndarray
    direction: np.ndarray
    efficiency: np.ndarray
    fill_factor: float


def reciprocal_vectors(dmd: DMDConfig) -> np.ndarray:
    """``b1, b2`` (rows, cycles/mm) with ``a_i . b_j = delta_ij``."""
    return np.linalg.inv(dmd.native().lattice_vectors_mm()).T


def mirror_polygon_mm(dmd: DMDConfig) -> np.ndarray:
    """One mirror's reflecting area as a polygon (K, 2) around its centre, mm, counter-clockwise.

    :meth:`DMDConfig.mirror_outline_mm`, clipped where it would reach past the cell to a
    neighbour's centre (:meth:`DMDConfig.neighbour_offsets_mm`; the diamond outlines do);
    of the native array for paired pixels.
    """
    dmd = dmd.native()
    return clip_to_cell(dmd.mirror_outline_mm(), dmd.neighbour_offsets_mm())


def mirror_transform(q: np.ndarray, dmd: DMDConfig) -> np.ndarray:
    """``integral over one mirror of exp(i q . r) dr`` (mm^2) for spatial frequencies ``q`` (N, 2), rad/mm.

    Exact for the polygon :func:`mirror_polygon_mm`: by the divergence theorem, a sum over
    its edges of ``(q x e) exp(i q . a) (exp(i q . e) - 1) / (i q . e)`` over ``i |q|^2``.
    """
    q = np.atleast_2d(np.asarray(q, float))
    a = mirror_polygon_mm(dmd)
    e = np.roll(a, -1, axis=0) - a
    qe = q @ e.T
    edge = np.where(np.abs(qe) > 1e-9, (np.exp(1j * qe) - 1) / (1j * np.where(np.abs(qe) > 1e-9, qe, 1.0)), 1.0)
    cross = q[:, :1] * e[None, :, 1] - q[:, 1:] * e[None, :, 0]
    q2 = (q**2).sum(axis=1)
    total = (cross * np.exp(1j * (q @ a.T)) * edge).sum(axis=1) / (1j * np.where(q2 > 0, q2, 1.0))
    return np.where(q2 > 1e-12, total, polygon_area(a))


def coverage(dmd: DMDConfig) -> float:
    """The reflecting share of a lattice cell: the mirror polygon's area over the cell's."""
    return polygon_area(mirror_polygon_mm(dmd)) / _cell_area_mm2(dmd)


def _cell_area_mm2(dmd: DMDConfig) -> float:
    """Area of one cell of the mirror lattice (mm^2), of the native array for paired pixels."""
    return abs(float(np.linalg.det(dmd.native().lattice_vectors_mm())))


def tilt_normal(dmd: DMDConfig, azimuth_rad: float) -> np.ndarray:
    """Unit normal of an on-state mirror tilted by ``dmd.tilt_deg`` towards ``azimuth_rad``."""
    t = math.radians(dmd.tilt_deg)
    return np.array([math.sin(t) * math.cos(azimuth_rad), math.sin(t) * math.sin(azimuth_rad), math.cos(t)])


def _orders(dmd: DMDConfig, max_order: int):
    """Order indices ``h, k`` in ``-max_order..max_order`` and their reciprocal vectors ``G`` (N, 2), cycles/mm."""
    hh, kk = (a.ravel() for a in np.meshgrid(np.arange(-max_order, max_order + 1),
                                              np.arange(-max_order, max_order + 1), indexing="ij"))
    b = reciprocal_vectors(dmd)
    return hh, kk, hh[:, None] * b[0] + kk[:, None] * b[1]


def _efficiency(dmd: DMDConfig, wl_mm: float, incident: np.ndarray, G: np.ndarray, azimuth_rad: float) -> np.ndarray:
    """Power of order ``G[i]`` over the power on the cell, for a plane wave along ``incident[i]`` (unit, (N, 3))."""
    normal = tilt_normal(dmd, azimuth_rad)
    blaze_z = incident[:, 2] - 2 * (incident @ normal) * normal[2]
    # The mirror's height along its tilt, seen as a phase ramp, shifts the envelope to the blaze.
    phase_slope = 2 * np.pi / wl_mm * (blaze_z - incident[:, 2]) * math.tan(math.radians(dmd.tilt_deg))
    tilt_dir = np.array([math.cos(azimuth_rad), math.sin(azimuth_rad)])
    q = phase_slope[:, None] * tilt_dir[None] - 2 * np.pi * G
    return np.abs(mirror_transform(q, dmd) / _cell_area_mm2(dmd)) ** 2


def grating_orders(dmd: DMDConfig, wavelength_nm: float, incident: np.ndarray, azimuth_rad: float, *,
                   max_order: int = 12) -> GratingOrders:
    """The propagating orders of a plane wave travelling along ``incident`` (unit, towards -z).

    Parameters
    ----------
    dmd : DMDConfig
        Pitch, lattice, fill factor, tilt.
    wavelength_nm : float
    incident : (3,) array
        Direction of travel of the incident wave (its z component negative).
    azimuth_rad : float
        Azimuth of the mirror tilt in the DMD plane.
    max_order : int
        Orders ``-max_order..max_order`` along each reciprocal vector are tried.
    """
    wl_mm = wavelength_nm * 1e-6
    incident = np.asarray(incident, float) / np.linalg.norm(incident)
    hh, kk, G = _orders(dmd, max_order)
    tangential = incident[:2] + wl_mm * G
    sin2 = (tangential**2).sum(axis=1)
    keep = sin2 < 1
    efficiency = _efficiency(dmd, wl_mm, np.broadcast_to(incident, (int(keep.sum()), 3)), G[keep], azimuth_rad)
    direction = np.concatenate([tangential[keep], np.sqrt(1 - sin2[keep])[:, None]], axis=1)
    return GratingOrders(hh[keep], kk[keep], direction, efficiency, coverage(dmd))


def pupil_fraction(dmd: DMDConfig, wavelength_nm: float, incidents: np.ndarray, azimuth_rad: float,
                   acceptance_slope: float) -> dict:
    """The share of the mirrors' light that the relay accepts, averaged over incident directions.

    Parameters
    ----------
    incidents : (M, 3) array
        Directions of travel of the incident light (e.g. from points of the LED to the DMD
        centre), equally weighted.
    acceptance_slope : float
        Radius of the relay's object-side acceptance disc in slope (``tan`` of its half angle),
        centred on the DMD normal.

    Returns
    -------
    dict
        ``into_pupil``: accepted power over the mirrors' reflected power (their coverage),
        averaged; ``into_pupil_per_cell``: accepted power over the power on the cell;
        ``orders_in_pupil``: mean number of accepted orders; ``geometric``: the share of the
        incidences whose ray-optics reflection (off a tilted mirror) the relay accepts, the
        same average without diffraction; ``zero_order_deg``: angle of
        the zeroth order (the flat-array specular beam) from the normal, for the mean incidence.
    """
    accepted, counts, geometric = [], [], []
    normal = tilt_normal(dmd, azimuth_rad)
    for incident in np.atleast_2d(incidents):
        orders = grating_orders(dmd, wavelength_nm, incident, azimuth_rad)
        slopes = orders.direction[:, :2] / orders.direction[:, 2:]
        inside = np.hypot(slopes[:, 0], slopes[:, 1]) <= acceptance_slope
        accepted.append(float(orders.efficiency[inside].sum()))
        counts.append(int(inside.sum()))
        specular = incident - 2 * (incident @ normal) * normal
        geometric.append(float(np.hypot(*(specular[:2] / specular[2])) <= acceptance_slope))
    mean_incident = np.mean(np.atleast_2d(incidents), axis=0)
    mean_incident /= np.linalg.norm(mean_incident)
    return {
        "into_pupil": float(np.mean(accepted)) / coverage(dmd),
        "into_pupil_per_cell": float(np.mean(accepted)),
        "orders_in_pupil": float(np.mean(counts)),
        "geometric": float(np.mean(geometric)),
        "zero_order_deg": math.degrees(math.acos(-mean_incident[2])),
    }


def dmd_report(dmd: DMDConfig, wavelength_nm: float, incidents: np.ndarray, azimuth_rad: float,
               acceptance_slope: float) -> dict:
    """``dmd.json``: the DMD's lattice, its coverage and its grating share.

    ``incidents``, ``azimuth_rad`` and ``acceptance_slope`` as :func:`pupil_fraction`:
    ``grating_efficiency_into_pupil`` for a plane wave along their mean (the LED's axis),
    ``led_into_pupil_grating`` and ``led_into_pupil_geometric`` averaged over them.
    """
    a1, a2 = dmd.native().lattice_vectors_mm()
    incidents = np.atleast_2d(incidents)
    axis = incidents.mean(axis=0)
    design = pupil_fraction(dmd, wavelength_nm, axis / np.linalg.norm(axis), azimuth_rad, acceptance_slope)
    share = pupil_fraction(dmd, wavelength_nm, incidents, azimuth_rad, acceptance_slope)
    return {
        "layout": dmd.layout,
        "mirror_side_um": float(np.linalg.norm(np.diff(dmd.native().mirror_outline_mm()[:2], axis=0))) * 1e3,
        "column_spacing_um": float(np.hypot(*a1)) * 1e3,
        "row_spacing_um": abs(float(a2[1])) * 1e3,
        "row_shift_um": float(a2[0]) * 1e3,
        "fill_factor": dmd.fill_factor,
        "coverage": coverage(dmd),
        "tilt_deg": dmd.tilt_deg,
        "wavelength_nm": wavelength_nm,
        "acceptance_half_angle_deg": math.degrees(math.atan(acceptance_slope)),
        # A plane wave along the LED's axis (the design beam), then the LED's whole cone.
        "grating_efficiency_into_pupil": design["into_pupil"],
        "grating_into_pupil_per_cell": design["into_pupil_per_cell"],
        "orders_in_pupil": design["orders_in_pupil"],
        "incidence_deg": design["zero_order_deg"],
        "led_into_pupil_grating": share["into_pupil"],
        "led_into_pupil_geometric": share["geometric"],
        "led_directions": len(incidents),
    }


def extended_source_share(dmd: DMDConfig, wavelength_nm: float, source_hit, azimuth_rad: float,
                          acceptance_slope: float, *, pupil_samples: int = 48, max_order: int = 12) -> dict:
    """What the relay accepts of an extended uniform source, with diffraction and by ray optics.

    Integrated over the relay's acceptance rather than over the source: every direction
    ``d`` in the acceptance receives, from each order ``G``, the light of the incident
    direction whose order ``G`` leaves along ``d`` (direction cosines ``d - lambda G``:
    a translation, so radiance is carried with the order's efficiency), and ray optics
    carries the radiance of the one direction a tilted mirror reflects into ``d``, times
    the mirrors' coverage. Where the source fills every incident direction that an order
    with any efficiency needs, the two agree (the efficiencies sum to the coverage) to
    the thin element's accuracy, 5 % (it counts the light on the cell's plane, and the
    tilted mirrors' faces are weighted for it here).

    Parameters
    ----------
    source_hit : callable
        ``(N, 3)`` directions of travel of incident light -> ``(N,)`` bool, true where the
        light comes from the source (uniform radiance there, none elsewhere).
    acceptance_slope : float
        As :func:`pupil_fraction`.
    pupil_samples : int
        Grid points across the acceptance disc's diameter (in direction cosines).

    Returns
    -------
    dict
        ``diffraction`` and ``ray_optics``: the accepted radiance, averaged over the
        acceptance, over the source's (a cell fully covered would give 1 by ray optics);
        ``ratio``: their quotient, the factor that diffraction puts on a ray-optics render.
    """
    wl_mm = wavelength_nm * 1e-6
    radius = acceptance_slope / math.hypot(1.0, acceptance_slope)
    g = ((np.arange(pupil_samples) + 0.5) / pupil_samples * 2 - 1) * radius
    tx, ty = (a.ravel() for a in np.meshgrid(g, g))
    inside = tx**2 + ty**2 <= radius**2
    out_t = np.stack([tx[inside], ty[inside]], axis=1)
    out = np.concatenate([out_t, np.sqrt(1 - (out_t**2).sum(axis=1))[:, None]], axis=1)
    normal = tilt_normal(dmd, azimuth_rad)
    ray_incident = out - 2 * (out @ normal)[:, None] * normal
    ray_optics = coverage(dmd) * float(np.mean(source_hit(ray_incident)))

    _, _, G = _orders(dmd, max_order)
    in_t = (out_t[:, None, :] - wl_mm * G[None]).reshape(-1, 2)
    sin2 = (in_t**2).sum(axis=1)
    propagating = sin2 < 1
    incident = np.concatenate([in_t, -np.sqrt(np.clip(1 - sin2, 0.0, None))[:, None]], axis=1)
    lit = propagating & source_hit(incident)
    orders = np.tile(G, (len(out_t), 1))[lit]
    incident = incident[lit]
    # The thin element counts the light on the cell's plane; a tilted mirror takes in what
    # falls on its own face (which ray optics, and the render, carry on).
    facing = (incident @ -normal) / (math.cos(math.radians(dmd.tilt_deg)) * -incident[:, 2])
    diffraction = float(np.sum(_efficiency(dmd, wl_mm, incident, orders, azimuth_rad) * facing)) / len(out_t)
    return {"diffraction": diffraction, "ray_optics": ray_optics,
            "ratio": diffraction / ray_optics if ray_optics > 0 else float("nan")}
