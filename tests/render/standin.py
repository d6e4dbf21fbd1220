"""An ideal paraxial relay with the tracer contract, for tests that must not depend on the lens stack.

Sensor point ``(u, v)`` images DMD point ``((u - 2 f4 theta) / m, v / m)``; the relay is
telecentric on both sides with image-space numerical aperture ``na``, so a uniform
sample of the object-side direction cosines over the disk of radius ``m * na`` gives
the constant weight ``pi * na^2`` (irradiance = radiance x projected solid angle).
Forwards, the same cone of half-angle ``asin(m na)`` is a slope disc of radius
``tan(asin(m na))``, whose projected solid angle is again ``pi (m na)^2``.
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi


class ParaxialRelay:
    """Stand-in for ``RelayTracer`` (same ``trace_from_sensor`` signature).

    Parameters
    ----------
    magnification : float
        DMD -> sensor magnification in frame coordinates (``u = m x``).
    f4_mm : float
        Focal length of lens 4 (the galvo shear is ``2 f4`` mm per radian).
    na : float
        Image-space numerical aperture.
    z_exit_mm : float
        Plane in front of the DMD on which the returned rays start.
    """

    def __init__(self, magnification: float = 0.668, f4_mm: float = 74.82, na: float = 0.07,
                 z_exit_mm: float = 60.0):
        self.magnification = float(magnification)
        self.f4_mm = float(f4_mm)
        self.na = float(na)
        self.z_exit_mm = float(z_exit_mm)

    @property
    def irradiance_per_radiance(self) -> float:
        """Sensor irradiance of a uniform radiance 1 (projected solid angle, sr)."""
        return math.pi * self.na**2

    def trace_from_sensor(self, sensor_uv_mm, pupil_sample, wavelength_nm, galvo_angle_rad):
        m = self.magnification
        x = (sensor_uv_mm.x - 2.0 * self.f4_mm * galvo_angle_rad) / m
        y = sensor_uv_mm.y / m
        disk = mi.warp.square_to_uniform_disk_concentric(pupil_sample) * (abs(m) * self.na)
        direction = mi.Vector3f(disk.x, disk.y, -dr.safe_sqrt(1.0 - dr.squared_norm(disk)))
        travel = self.z_exit_mm / -direction.z
        origin = mi.Point3f(x, y, 0.0) - direction * travel
        weight = mi.Float(self.irradiance_per_radiance) + 0.0 * wavelength_nm
        return origin, direction, weight

    def source_slopes(self, dmd_xy_mm, pupil_sample, galvo_angle_rad):
        sin_max = abs(self.magnification) * self.na
        radius = sin_max / math.sqrt(1.0 - sin_max**2)
        disk = mi.warp.square_to_uniform_disk_concentric(pupil_sample) * radius
        return disk.x, disk.y, math.pi * radius**2

    def trace_from_dmd(self, dmd_xy_mm, pupil_sample, wavelength_nm, galvo_angle_rad, *, aim="paraxial"):
        m = self.magnification
        uv = mi.Point2f(m * dmd_xy_mm.x + 2.0 * self.f4_mm * galvo_angle_rad, m * dmd_xy_mm.y)
        return uv, mi.Point2f(0.0, 0.0), dr.full(mi.Bool, True, dr.width(uv.x))
