"""Sequential Dr.Jit ray tracer through the COSUP relay, sensor -> DMD (and DMD -> sensor).

Every surface is intersected analytically (sphere or plane), rays refract by the
vector form of Snell's law with the index of each glass evaluated at each ray's
own wavelength, and every clear aperture (lens surfaces, the round galvo
mirror) clips rays. The galvo angle is a per-ray value, so one traced batch may
carry rays at different instants of the sweep. All Python numbers (the
prescription, the layout) become kernel literals; values that change between
time steps (angle, wavelength, seeds) must come in as Dr.Jit arrays, ideally
``dr.opaque``, so that one compiled kernel serves every step.

Pupil sampling: a sensor point sees the aperture stop (the clear aperture with
the smallest paraxial acceptance, lens 2 for the catalogue bench) as a disc of
ray slopes whose centre and radius follow from the paraxial matrices, the
sensor point and the galvo angle. ``pupil_sample`` in [0, 1)^2 is mapped
uniformly onto that disc enlarged by ``bench.pupil_margin``; rays outside the
real stop are clipped by the aperture tests. With slopes ``(a_x, a_y)`` sampled
uniformly over an area ``A``, ``d omega = cos^3(theta) da_x da_y``, so the weight
``A cos^3(theta_axis) cos(theta_normal)`` makes the sample mean of ``weight * L``
the irradiance on the sensor (radiance is conserved through the lossless relay).

Coordinates: segment 1 (DMD to galvo) in the DMD frame; segment 2 (galvo to
sensor) in a frame with origin at the galvo pivot, ``z2`` along lens 4's axis,
``x2`` the sensor's ``u`` direction and ``y2`` its ``v`` direction
(see ``optics/bench.py``).
"""

from __future__ import annotations

import math
from functools import lru_cache

# Importing this module imports the optics_sim package first, which points
# DRJIT_LIBLLVM_PATH at a working libLLVM before drjit loads.
import drjit as dr
import numpy as np
from drjit.llvm.ad import Array2f, Array2f64, Array3f, Array3f64, Bool, Float, Float64

from physics._validate import ParameterError, check_choice, check_int

from .bench import BenchConfig, Layout, PlacedSurface, build_layout
from .glass import get_glass

_TYPES = {32: (Float, Array2f, Array3f), 64: (Float64, Array2f64, Array3f64)}
_EXIT_GAP_MM = 1.0
"""Rays leave the tracer on a plane this far in front of lens 1's first vertex."""


def _bits(x) -> int:
    return 64 if dr.type_v(x) == dr.VarType.Float64 else 32


def _disc(sample, Array2):
    """Map ``sample`` in [0, 1)^2 uniformly onto the unit disc (Shirley-Chiu concentric map)."""
    x, y = sample.x * 2.0 - 1.0, sample.y * 2.0 - 1.0
    first = dr.abs(x) > dr.abs(y)
    r = dr.select(first, x, y)
    safe = dr.select((x == 0) & (y == 0), 1.0, dr.select(first, x, y))
    phi = dr.select(first, (math.pi / 4) * (y / safe), math.pi / 2 - (math.pi / 4) * (x / safe))
    phi = dr.select((x == 0) & (y == 0), 0.0, phi)
    return Array2(r * dr.cos(phi), r * dr.sin(phi))


def _rotation(tilt_deg) -> np.ndarray:
    """Sensor orientation: rotation about u (x2) then about v (y2); columns are (e_u, e_v, e_n)."""
    a, b = (math.radians(t) for t in tilt_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    return ry @ rx


def _sine_of_slope(slope: float) -> float:
    return slope / math.sqrt(1.0 + slope * slope)


class RelayTracer:
    """Trace rays through the bench of ``bench``; see docs/architecture.md for the contract.

    Parameters
    ----------
    bench : BenchConfig
        The relay, sensor and galvo configuration.
    ideal : bool
        Use ideal thin lenses (also switched on by ``bench.ideal``).

    Attributes
    ----------
    layout : Layout
        Element positions on the unfolded axis.
    s_sensor_mm : float
        Where the sensor sits on the unfolded axis (mm): the paraxial plane plus
        the best-focus shift (``bench.focus == 'best'``) plus ``bench.defocus_um``.
    z_exit_mm : float
        The DMD-frame plane on which returned rays start (mm).
    stop_s_mm : float
        Position of the aperture stop used for pupil aiming (mm, unfolded axis).
    working_na : float
        Image-side NA on axis: sine of the paraxial marginal-ray angle at the sensor.
    working_na_sweep : float
        The same along the sweep (the sensor's first coordinate, the galvo's fold plane):
        smaller where the galvo mirror is the stop, whose outline the beam sees shortened by
        cos(fold_deg) in that plane; ``working_na`` otherwise.
    """

    def __init__(self, bench: BenchConfig, *, ideal: bool = False):
        if not isinstance(bench, BenchConfig):
            raise ParameterError("bench", bench, "a BenchConfig")
        self.bench = bench
        self.ideal = bool(ideal or bench.ideal)
        self.layout: Layout = build_layout(bench, ideal=self.ideal)
        lay = self.layout
        self._seg1 = [s for s in lay.surfaces if s.s_mm < lay.s_galvo_mm]
        self._seg2 = [s for s in lay.surfaces if s.s_mm > lay.s_galvo_mm]
        self.z_exit_mm = self._seg1[0].s_mm - _EXIT_GAP_MM
        fold = math.radians(bench.galvo.fold_deg)
        self._fold = fold
        self._ex2 = (math.cos(2 * fold), 0.0, math.sin(2 * fold))
        self._ez2 = (math.sin(2 * fold), 0.0, -math.cos(2 * fold))
        self._rot = _rotation(bench.sensor_tilt_deg).tolist()
        self._aim_dmd = self._aim(from_sensor=False)
        self.s_sensor_mm = lay.s_sensor_paraxial_mm
        if bench.focus == "best":
            self.s_sensor_mm += self.best_focus_shift_mm()
        self.s_sensor_mm += bench.defocus_um * 1e-3
        self._aim_sensor = self._aim(from_sensor=True)
        self.stop_s_mm = self._aim_sensor[4]
        self.working_na = _sine_of_slope(self._aim_sensor[3] / abs(self._aim_sensor[1]))
        sweep = self._aim(from_sensor=True, galvo_axis=math.cos(fold))
        self.working_na_sweep = min(self.working_na, _sine_of_slope(sweep[3] / abs(sweep[1])))

    # ----------------------------------------------------------------- paraxial aiming
    def _apertures(self, galvo_axis: float = 1.0):
        """``(position, semi-diameter)`` (mm) of every aperture; the galvo's times ``galvo_axis``
        (its outline's axis in the fold plane is cos(fold) of its radius)."""
        lay = self.layout
        out = [(s.s_mm, s.semi_diameter_mm) for s in lay.surfaces]
        return out + [(lay.s_galvo_mm, 0.5 * self.bench.galvo.mirror_diameter_mm * galvo_axis)]

    def _aim(self, *, from_sensor: bool, galvo_axis: float = 1.0):
        """Paraxial stop-aiming coefficients ``(P, Q, R, radius, s_stop)``.

        The stop height is ``P h + Q a + R theta e_x`` for a ray of height ``h`` and
        slope ``a`` at the sensor (``from_sensor``) or the DMD; the chosen aperture
        is the one whose acceptance disc, of slope radius ``radius / |Q|``, is smallest.
        """
        lay, wl = self.layout, self.bench.design_wavelength_nm
        s_g = lay.s_galvo_mm
        best = None
        for s_k, r_k in self._apertures(galvo_axis):
            if from_sensor:
                inv = np.linalg.inv(lay.matrix(s_k, self.s_sensor_mm, wl))
                p, q = inv[0]
                r = -2.0 * np.linalg.inv(lay.matrix(s_k, s_g, wl))[0, 1] if s_k < s_g else 0.0
            else:
                m = lay.matrix(0.0, s_k, wl)
                p, q = m[0]
                r = 2.0 * lay.matrix(s_g, s_k, wl)[0, 1] if s_k > s_g else 0.0
            if abs(q) < 1e-12:
                continue
            if best is None or r_k / abs(q) < best[3] / abs(best[1]):
                best = (float(p), float(q), float(r), float(r_k), float(s_k))
        return best

    def _aimed_slopes(self, h, angle, pupil_sample, aim, Array2):
        p, q, r, radius, _ = aim
        rho = (1.0 + self.bench.pupil_margin) * radius / abs(q)
        disc = _disc(pupil_sample, Array2)
        ax = -(p * h.x + r * angle) / q + rho * disc.x
        ay = -(p * h.y) / q + rho * disc.y
        return ax, ay, math.pi * rho * rho

    # ------------------------------------------------------------------ ray steps
    def _indices(self, wavelength):
        names = {s.glass_after for s in self.layout.surfaces if s.glass_after}
        return {n: get_glass(n).index(wavelength) for n in names}

    @staticmethod
    def _surface(o, d, valid, surf: PlacedSurface, z_v: float, n1, n2, Array3, reflect: bool = False):
        """Intersect and refract (or, with ``reflect``, reflect) at one surface whose vertex is at ``z_v``.

        Returns the hit point, the new direction, the validity and the distance
        travelled (mm) from ``o``.
        """
        pz = o.z - z_v
        c = surf.curvature
        if c == 0.0:
            t = -pz / d.z
        else:
            b = c * (o.x * d.x + o.y * d.y + pz * d.z) - d.z
            cc = c * (o.x * o.x + o.y * o.y + pz * pz) - 2.0 * pz
            disc = b * b - c * cc
            valid = valid & (disc >= 0)
            sq = dr.sqrt(dr.maximum(disc, 0.0))
            t = -cc / dr.select(b >= 0, b + sq, b - sq)
        q = Array3(o.x + t * d.x, o.y + t * d.y, pz + t * d.z)
        valid = valid & dr.isfinite(t) & (q.x * q.x + q.y * q.y
                                          <= surf.semi_diameter_mm * surf.semi_diameter_mm)
        point = Array3(q.x, q.y, q.z + z_v)
        if surf.ideal_efl_mm is not None:
            sign = dr.select(d.z > 0, -1.0, 1.0)
            sx = d.x / d.z + sign * q.x / surf.ideal_efl_mm
            sy = d.y / d.z + sign * q.y / surf.ideal_efl_mm
            new = dr.normalize(Array3(sx, sy, 1.0)) * dr.select(d.z > 0, 1.0, -1.0)
            return point, new, valid, t
        normal = Array3(-c * q.x, -c * q.y, 1.0 - c * q.z)
        cos_i = dr.dot(d, normal)
        if reflect:
            return point, dr.normalize(d - 2.0 * cos_i / dr.squared_norm(normal) * normal), valid, t
        normal = dr.select(cos_i < 0, -normal, normal)
        cos_i = dr.abs(cos_i)
        eta = n1 / n2
        k = 1.0 - eta * eta * (1.0 - cos_i * cos_i)
        valid = valid & (k >= 0)
        new = eta * d + (dr.sqrt(dr.maximum(k, 0.0)) - eta * cos_i) * normal
        # Renormalised because float32 round-off in the normal would otherwise accumulate.
        return point, dr.normalize(new), valid, t

    def _segment(self, o, d, valid, opl, surfaces, s0: float, index, forward: bool, Array3, *, path=None):
        """Trace through ``surfaces`` (forward order) whose frame places ``s`` at ``z = s - s0``.

        ``opl`` (mm) accumulates the optical path length ``n * distance``. ``path``: the
        ``(surface number, reflect)`` steps to take instead of each surface once (a
        ghost's, :meth:`trace_ghost`); ``forward`` is the direction of its first step.
        """
        if path is None:
            order = range(len(surfaces)) if forward else range(len(surfaces) - 1, -1, -1)
            path = [(i, False) for i in order]
        for i, reflect in path:
            surf = surfaces[i]
            before = surfaces[i - 1].glass_after if i > 0 and surfaces[i - 1].element == surf.element \
                else None
            n_before = index[before] if before else 1.0
            n_after = index[surf.glass_after] if surf.glass_after else 1.0
            n1, n2 = (n_before, n_after) if forward else (n_after, n_before)
            o, d, valid, t = self._surface(o, d, valid, surf, surf.s_mm - s0, n1, n2, Array3, reflect)
            opl = opl + n1 * t
            forward = forward != reflect
        return o, d, valid, opl

    def _mirror(self, o, d, valid, angle, Array3):
        """Reflect at the galvo (DMD frame); the pivot is on the axis at ``s_galvo``."""
        phi = self._fold + angle
        n = Array3(dr.sin(phi), 0.0, -dr.cos(phi))
        g = Array3(0.0, 0.0, self.layout.s_galvo_mm)
        t = dr.dot(g - o, n) / dr.dot(d, n)
        q = o + t * d
        r = 0.5 * self.bench.galvo.mirror_diameter_mm
        valid = valid & dr.isfinite(t) & (dr.squared_norm(q - g) <= r * r)
        return q, d - 2.0 * dr.dot(d, n) * n, valid, t

    def _to_world(self, p, Array3, *, point: bool):
        ex, ez = self._ex2, self._ez2
        out = Array3(p.x * ex[0] + p.z * ez[0], p.y, p.x * ex[2] + p.z * ez[2])
        return out + Array3(0.0, 0.0, self.layout.s_galvo_mm) if point else out

    def _to_local(self, p, Array3, *, point: bool):
        if point:
            p = p - Array3(0.0, 0.0, self.layout.s_galvo_mm)
        ex, ez = self._ex2, self._ez2
        return Array3(p.x * ex[0] + p.z * ex[2], p.y, p.x * ez[0] + p.z * ez[2])

    # --------------------------------------------------------------------- public API
    def sensor_point(self, sensor_uv_mm):
        """Sensor-plane point ``(u, v)`` in the segment-2 frame (mm), tilt included."""
        Array3 = _TYPES[_bits(sensor_uv_mm.x)][2]
        rot, z = self._rot, self.s_sensor_mm - self.layout.s_galvo_mm
        u, v = sensor_uv_mm.x, sensor_uv_mm.y
        return Array3(rot[0][0] * u + rot[0][1] * v, rot[1][0] * u + rot[1][1] * v,
                      rot[2][0] * u + rot[2][1] * v + z)

    def trace_from_sensor(self, sensor_uv_mm, pupil_sample, wavelength_nm, galvo_angle_rad):
        """Trace rays backwards from sensor points to the plane in front of lens 1.

        Parameters
        ----------
        sensor_uv_mm : Array2f
            Sensor-plane positions ``(u, v)`` in mm (sensor frame).
        pupil_sample : Array2f
            Uniform samples in [0, 1)^2, mapped onto the stop's footprint.
        wavelength_nm : Float
            Vacuum wavelength per ray (nm), inside ``bench.band_nm``'s glass ranges.
        galvo_angle_rad : Float
            Galvo drive angle per ray (rad).

        Returns
        -------
        origin : Array3f
            Ray origins in the DMD frame on the plane ``z = z_exit_mm`` (mm).
        direction : Array3f
            Unit directions (towards -z); ``(0, 0, -1)`` for vignetted rays.
        weight : Float
            Irradiance weight (sr, see the module docstring); 0 where vignetted.
        """
        Float_, Array2, Array3 = _TYPES[_bits(sensor_uv_mm.x)]
        wl, angle = Float_(wavelength_nm), Float_(galvo_angle_rad)
        p = self.sensor_point(sensor_uv_mm)
        ax, ay, area = self._aimed_slopes(Array2(p.x, p.y), angle, pupil_sample,
                                          self._aim_sensor, Array2)
        d = -dr.normalize(Array3(ax, ay, 1.0))
        en = [row[2] for row in self._rot]
        cos_n = dr.abs(d.x * en[0] + d.y * en[1] + d.z * en[2])
        weight = area * dr.abs(d.z) ** 3 * cos_n
        index = self._indices(wl)
        valid = Bool(True)
        o, d, valid, _ = self._segment(p, d, valid, 0.0, self._seg2, self.layout.s_galvo_mm,
                                       index, False, Array3)
        o, d = self._to_world(o, Array3, point=True), self._to_world(d, Array3, point=False)
        o, d, valid, _ = self._mirror(o, d, valid, angle, Array3)
        o, d, valid, _ = self._segment(o, d, valid, 0.0, self._seg1, 0.0, index, False, Array3)
        t = (self.z_exit_mm - o.z) / d.z
        valid = valid & (d.z < 0) & dr.isfinite(t)
        o = o + t * d
        origin = dr.select(valid, o, Array3(0.0, 0.0, self.z_exit_mm))
        direction = dr.select(valid, d, Array3(0.0, 0.0, -1.0))
        return origin, direction, dr.select(valid, weight, 0.0)

    def trace_from_dmd(self, dmd_xy_mm, pupil_sample, wavelength_nm, galvo_angle_rad, *,
                       to_intermediate: bool = False, aim: str = "paraxial",
                       sensor_s_mm: float | None = None):
        """Trace rays forwards from DMD points to the sensor (or the intermediate image).

        Parameters
        ----------
        dmd_xy_mm : Array2f or Array2f64
            Start points ``(x, y)`` on the DMD (mm); the precision of this argument
            sets the precision of the trace.
        pupil_sample : Array2
            Uniform samples in [0, 1)^2 mapped onto the stop footprint seen from the DMD.
        wavelength_nm, galvo_angle_rad : Float
            Per-ray wavelength (nm) and galvo angle (rad).
        to_intermediate : bool
            Stop at the paraxial intermediate image plane (DMD frame) instead.
        aim : {'paraxial', 'stop'}
            ``'paraxial'``: ``pupil_sample`` is spread uniformly over the paraxial
            slope disc (uniform in projected solid angle, enlarged by the margin);
            ``'stop'``: uniformly over the real stop disc, by real-ray aiming (the
            lens-design convention of spot diagrams).
        sensor_s_mm : float, optional
            Land on a sensor plane at this unfolded-axis position instead of
            ``s_sensor_mm`` (same tilt).

        Returns
        -------
        xy : Array2
            Landing point: sensor ``(u, v)`` (mm), or intermediate-image ``(x, y)``.
        slope : Array2
            ``(du/dn, dv/dn)`` of the ray at the landing plane (for focus shifts).
        valid : Bool
            False where a clear aperture clipped the ray.
        """
        check_choice("aim", aim, ("paraxial", "stop"))
        Float_, Array2, Array3 = _TYPES[_bits(dmd_xy_mm.x)]
        lay = self.layout
        if to_intermediate:
            wl = Float_(wavelength_nm)
            index = self._indices(wl)
            d = self._start_directions(dmd_xy_mm, pupil_sample, Float_(galvo_angle_rad), index,
                                       aim, Array2, Array3)
            seg = [s for s in self._seg1 if s.s_mm < lay.s_image_mm]
            o, d, valid, _ = self._segment(Array3(dmd_xy_mm.x, dmd_xy_mm.y, 0.0), d, Bool(True),
                                           0.0, seg, 0.0, index, True, Array3)
            t = (lay.s_image_mm - o.z) / d.z
            return Array2(o.x + t * d.x, o.y + t * d.y), Array2(d.x / d.z, d.y / d.z), valid
        o, d, valid, _ = self.trace_to_lens4_exit(dmd_xy_mm, pupil_sample, wavelength_nm,
                                                  galvo_angle_rad, aim=aim)
        return self._land(o, d, valid, self.s_sensor_mm if sensor_s_mm is None else sensor_s_mm,
                          Array2, Array3)

    def source_slopes(self, dmd_xy_mm, pupil_sample, galvo_angle_rad):
        """Start slopes of the rays :meth:`trace_from_dmd` traces with ``aim='paraxial'``.

        Parameters are those of :meth:`trace_from_dmd`.

        Returns
        -------
        ax, ay : Float
            Slopes ``(dx/dz, dy/dz)`` of the rays leaving the DMD, uniform over a disc.
        area : float
            Area of that slope disc: a ray stands for the projected solid angle
            ``area * cos^4(theta) / n`` of ``n`` (radiance to power per unit DMD area).
        """
        Float_, Array2, _ = _TYPES[_bits(dmd_xy_mm.x)]
        return self._aimed_slopes(dmd_xy_mm, Float_(galvo_angle_rad), pupil_sample, self._aim_dmd, Array2)

    def _land(self, o, d, valid, sensor_s_mm: float, Array2, Array3):
        """Intersect segment-2 rays with the (tilted) sensor plane centred at ``sensor_s_mm``."""
        rot = self._rot
        en = Array3(*(row[2] for row in rot))
        c = Array3(0.0, 0.0, sensor_s_mm - self.layout.s_galvo_mm)
        t = dr.dot(c - o, en) / dr.dot(d, en)
        valid = valid & dr.isfinite(t) & (d.z > 0)
        rel = o + t * d - c
        eu, ev = Array3(*(row[0] for row in rot)), Array3(*(row[1] for row in rot))
        dn = dr.dot(d, en)
        return (Array2(dr.dot(rel, eu), dr.dot(rel, ev)),
                Array2(dr.dot(d, eu) / dn, dr.dot(d, ev) / dn), valid)

    def _aim_real_stop(self, dmd_xy_mm, pupil_sample, angle, index, Array2, Array3,
                       iterations: int = 6):
        """Directions from DMD points that hit the stop at uniformly spread points."""
        p, q, _, radius, s_stop = self._aim_dmd
        disc = _disc(pupil_sample, Array2)
        target = Array2(disc.x * radius, disc.y * radius)
        ax = (target.x - p * dmd_xy_mm.x) / q
        ay = (target.y - p * dmd_xy_mm.y) / q
        upto = [s for s in self._seg1 if s.s_mm <= s_stop]
        o = Array3(dmd_xy_mm.x, dmd_xy_mm.y, 0.0)
        for _ in range(iterations):
            hit, _, _, _ = self._segment(o, dr.normalize(Array3(ax, ay, 1.0)), Bool(True), 0.0,
                                         upto, 0.0, index, True, Array3)
            ax = ax + (target.x - hit.x) / q
            ay = ay + (target.y - hit.y) / q
        return dr.normalize(Array3(ax, ay, 1.0))

    def directions_from_dmd(self, dmd_xy_mm, pupil_sample, wavelength_nm, galvo_angle_rad, *,
                            aim: str = "stop"):
        """Start directions (unit, DMD frame) of the rays :meth:`trace_from_dmd` traces.

        Parameters are those of :meth:`trace_from_dmd`; returns an Array3 of the
        precision of ``dmd_xy_mm``.
        """
        check_choice("aim", aim, ("paraxial", "stop"))
        Float_, Array2, Array3 = _TYPES[_bits(dmd_xy_mm.x)]
        index = self._indices(Float_(wavelength_nm))
        return self._start_directions(dmd_xy_mm, pupil_sample, Float_(galvo_angle_rad), index,
                                      aim, Array2, Array3)

    def _start_directions(self, dmd_xy_mm, pupil_sample, angle, index, aim, Array2, Array3):
        if aim == "stop":
            return self._aim_real_stop(dmd_xy_mm, pupil_sample, angle, index, Array2, Array3)
        ax, ay, _ = self._aimed_slopes(dmd_xy_mm, angle, pupil_sample, self._aim_dmd, Array2)
        return dr.normalize(Array3(ax, ay, 1.0))

    def trace_to_lens4_exit(self, dmd_xy_mm, pupil_sample, wavelength_nm, galvo_angle_rad, *,
                            aim: str = "stop"):
        """Trace forwards from the DMD to lens 4's last surface, with the optical path.

        Parameters are those of :meth:`trace_from_dmd`.

        Returns
        -------
        point, direction : Array3
            Ray on lens 4's last surface, in the segment-2 frame (mm, unit vector).
        valid : Bool
            False where a clear aperture clipped the ray.
        opl_mm : Float
            Optical path length from the DMD point (mm).
        """
        check_choice("aim", aim, ("paraxial", "stop"))
        return self._forward(dmd_xy_mm, pupil_sample, wavelength_nm, galvo_angle_rad, aim, (None, None))

    def _forward(self, dmd_xy_mm, pupil_sample, wavelength_nm, galvo_angle_rad, aim, paths):
        """DMD -> lens 4's last surface, segment ``k`` along ``paths[k - 1]`` (None: straight through)."""
        Float_, Array2, Array3 = _TYPES[_bits(dmd_xy_mm.x)]
        wl, angle = Float_(wavelength_nm), Float_(galvo_angle_rad)
        index = self._indices(wl)
        d = self._start_directions(dmd_xy_mm, pupil_sample, angle, index, aim, Array2, Array3)
        o = Array3(dmd_xy_mm.x, dmd_xy_mm.y, 0.0)
        o, d, valid, opl = self._segment(o, d, Bool(True), Float_(0.0), self._seg1, 0.0, index,
                                         True, Array3, path=paths[0])
        o, d, valid, t = self._mirror(o, d, valid, angle, Array3)
        opl = opl + t
        o, d = self._to_local(o, Array3, point=True), self._to_local(d, Array3, point=False)
        return self._segment(o, d, valid, opl, self._seg2, self.layout.s_galvo_mm, index, True,
                             Array3, path=paths[1])

    def segment_surfaces(self, segment: int) -> list[PlacedSurface]:
        """The surfaces of relay segment 1 (DMD to galvo) or 2 (galvo to sensor), in forward order."""
        return list(self._seg1 if check_int("segment", segment, low=1, high=2) == 1 else self._seg2)

    def trace_ghost(self, dmd_xy_mm, pupil_sample, wavelength_nm, galvo_angle_rad, *, segment: int,
                    first: int, second: int):
        """Trace the ghost that reflects at surface ``first`` of ``segment``, then back at ``second``.

        Parameters are those of :meth:`trace_from_dmd` (paraxial aim); ``first`` and
        ``second`` number :meth:`segment_surfaces` (``second < first``). The ray then goes
        on forwards through every later surface, the other segment and onto the sensor.

        Returns
        -------
        uv : (N, 2) ndarray
            Landing points on the sensor (mm).
        valid : (N,) bool ndarray
            False where an aperture clipped the ghost or it missed the sensor plane.
        """
        n = len(self.segment_surfaces(segment))
        first = check_int("first", first, low=1, high=n - 1)
        second = check_int("second", second, low=0, high=first - 1)
        path = ([(k, False) for k in range(first)] + [(first, True)]
                + [(k, False) for k in range(first - 1, second, -1)] + [(second, True)]
                + [(k, False) for k in range(second + 1, n)])
        _, Array2, Array3 = _TYPES[_bits(dmd_xy_mm.x)]
        o, d, valid, _ = self._forward(dmd_xy_mm, pupil_sample, wavelength_nm, galvo_angle_rad, "paraxial",
                                       (path, None) if segment == 1 else (None, path))
        uv, _, valid = self._land(o, d, valid, self.s_sensor_mm, Array2, Array3)
        return np.stack([np.asarray(uv.x), np.asarray(uv.y)], axis=1), np.asarray(valid)

    # ------------------------------------------------------------------------ focus
    def best_focus_shift_mm(self, *, n_pupil: int = 24, n_wavelengths: int = 5) -> float:
        """Axial sensor shift (mm) from the paraxial plane that minimises the RMS spot.

        Rays from four field points (0, 0.5, 0.75 and 1 times the half-diagonal of
        the DMD pattern region) at ``n_wavelengths`` wavelengths spread evenly over
        ``bench.band_nm``, ``n_pupil^2`` pupil samples each spread uniformly over the
        real stop, galvo at rest, land on
        the paraxial plane; the spot of each field (all wavelengths together, about
        its own centroid) grows linearly with the shift along each ray's slope, so
        the shift minimising the summed squared spot radii has a closed form.
        """
        xy, pupil, wl, field = _focus_rays(self.bench, n_pupil, n_wavelengths)
        uv, slope, valid = self.trace_from_dmd(xy, pupil, wl, Float64(0.0), aim="stop",
                                               sensor_s_mm=self.layout.s_sensor_paraxial_mm)
        u, v = np.asarray(uv.x), np.asarray(uv.y)
        su, sv = np.asarray(slope.x), np.asarray(slope.y)
        ok = np.asarray(valid)
        num = den = 0.0
        for f in np.unique(field):
            sel = ok & (field == f)
            for pos, sl in ((u[sel], su[sel]), (v[sel], sv[sel])):
                dp, ds = pos - pos.mean(), sl - sl.mean()
                num += float(np.sum(dp * ds))
                den += float(np.sum(ds * ds))
        return -num / den if den > 0 else 0.0


def _focus_rays(bench: BenchConfig, n_pupil: int, n_wavelengths: int):
    hx, hy = bench.dmd.half_extent_mm
    fractions = np.array([0.0, 0.5, 0.75, 1.0])
    g = (np.arange(n_pupil) + 0.5) / n_pupil
    px, py = (a.ravel() for a in np.meshgrid(g, g))
    wls = np.linspace(*bench.band_nm, n_wavelengths)
    f_i, w_i, p_i = np.meshgrid(np.arange(len(fractions)), np.arange(n_wavelengths),
                                np.arange(px.size), indexing="ij")
    f_i, w_i, p_i = f_i.ravel(), w_i.ravel(), p_i.ravel()
    xy = Array2f64(fractions[f_i] * hx, fractions[f_i] * hy)
    return xy, Array2f64(px[p_i], py[p_i]), Float64(wls[w_i]), f_i


@lru_cache(maxsize=8)
def cached_tracer(bench: BenchConfig, ideal: bool = False) -> RelayTracer:
    """A shared :class:`RelayTracer` per (bench, ideal): the layout and focus are computed once."""
    return RelayTracer(bench, ideal=ideal)
