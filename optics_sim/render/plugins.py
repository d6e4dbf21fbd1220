"""Mitsuba plugins of the COSUP bench, registered in one place.

The only plugin is ``cosup_relay_sensor``: a Python :class:`mitsuba.Sensor` whose
``sample_ray`` maps a film sample to a point of the sensor region of interest, draws
a wavelength from the band's quantile table, turns the ray's shutter time into a
galvo angle through the galvo drive (per ray, so the sweep within a step is rendered
as motion blur) and asks the relay tracer for the ray leaving lens 1 towards the DMD.

Mitsuba cannot hold arbitrary Python objects in a scene dictionary, so the tracer and
the drive are kept in a small registry (:func:`hold_relay`) and the scene names them
by key.

What changes between time steps (the time window) lives in ``dr.opaque`` leaves
exposed through ``traverse``, so one compiled kernel serves every step. The shutter
given to Mitsuba is always ``[0, 1]``: the shutter times are literals of the
generated code and would recompile it per step.
"""

from __future__ import annotations

import itertools

import drjit as dr
import mitsuba as mi

from .config import VARIANTS

SENSOR_PLUGIN = "cosup_relay_sensor"

_REGISTERED: set[str] = set()
_RELAYS: dict[str, tuple[object, object]] = {}
_KEYS = itertools.count()


def hold_relay(tracer, angle_at) -> str:
    """Keep a tracer and a galvo drive for sensors built later; return their key.

    Parameters
    ----------
    tracer : object
        Anything with the tracer contract's ``trace_from_sensor`` method
        (``optics_sim.optics.tracer.RelayTracer`` or a test stand-in).
    angle_at : callable
        Galvo drive, time (s, ``mi.Float``) -> angle (rad, ``mi.Float``), e.g.
        ``GalvoConfig.angle_at``; it runs inside the render kernel.

    Returns
    -------
    str
        Key to put in the sensor's ``relay_key`` property.
    """
    if not callable(getattr(tracer, "trace_from_sensor", None)):
        raise TypeError(f"tracer {tracer!r} has no trace_from_sensor method")
    if not callable(angle_at):
        raise TypeError(f"angle_at {angle_at!r} is not callable")
    for key, (held, drive) in _RELAYS.items():
        if held is tracer and drive == angle_at:
            return key
    key = f"relay-{next(_KEYS)}"
    _RELAYS[key] = (tracer, angle_at)
    return key


def release_relay(key: str) -> None:
    """Forget the tracer and drive held under ``key`` (no error if none is held)."""
    _RELAYS.pop(key, None)


def register_plugins() -> None:
    """Register the bench's Mitsuba plugins for the current variant (idempotent).

    Call after ``mitsuba.set_variant``; the classes are defined here because Mitsuba's
    base classes belong to the active variant.
    """
    variant = mi.variant()
    if variant not in VARIANTS:
        raise RuntimeError(
            f"Mitsuba variant {variant!r} is not supported by the COSUP plugins; "
            f"call mitsuba.set_variant with one of {VARIANTS}"
        )
    if variant in _REGISTERED:
        return
    mi.register_sensor(SENSOR_PLUGIN, _relay_sensor_class())
    _REGISTERED.add(variant)


def _interp_table(table: mi.Float, u: mi.Float) -> mi.Float:
    """Piecewise-linear lookup of a uniformly spaced table at ``u`` in [0, 1]."""
    last = dr.width(table) - 1
    x = dr.clip(u, 0.0, 1.0) * float(last)
    i = dr.minimum(mi.UInt32(x), max(last - 1, 0))
    frac = x - mi.Float(i)
    lo = dr.gather(mi.Float, table, i)
    hi = dr.gather(mi.Float, table, dr.minimum(i + 1, last))
    return dr.fma(hi - lo, frac, lo)


def _relay_sensor_class():
    class RelaySensor(mi.Sensor):
        """Sensor region of interest behind the COSUP relay.

        Properties (scene dictionary)
        -----------------------------
        relay_key : str
            Key from :func:`hold_relay`.
        pitch_mm : float
            Sensor pixel pitch.
        offset_u_mm, offset_v_mm : float
            Position of the region-of-interest centre in the sensor frame.
        wavelength_nm : float
            Initial wavelength (a one-entry quantile table); the renderer replaces the
            table with the band's quantiles through ``traverse``.
        film : hdrfilm
            ``cols x rows`` pixels, box filter.

        Traversed parameters
        --------------------
        t_start_s, t_span_s : Float (opaque)
            Time window of the step; the shutter sample ``time`` in [0, 1] maps to
            ``t = t_start_s + time * t_span_s`` (stored on the ray), and the galvo
            angle is ``angle_at(t)``.
        wavelength_quantiles_nm : Float
            Inverse cumulative distribution of the wavelength at uniformly spaced
            probabilities.
        """

        def __init__(self, props):
            mi.Sensor.__init__(self, props)
            # Without this flag the integrator passes sample3 = (0.5, 0.5): one pupil point.
            self.m_needs_sample_3 = True
            key = props.get("relay_key")
            if key not in _RELAYS:
                raise ValueError(f"relay_key={key!r} names no relay held by hold_relay()")
            self.tracer, self.angle_at = _RELAYS[key]
            self.pitch_mm = float(props.get("pitch_mm"))
            if not self.pitch_mm > 0:
                raise ValueError(f"pitch_mm={self.pitch_mm} must be > 0")
            self.offset_mm = (float(props.get("offset_u_mm", 0.0)), float(props.get("offset_v_mm", 0.0)))
            size = self.film().size()
            self.cols, self.rows = int(size[0]), int(size[1])
            wavelength = float(props.get("wavelength_nm", 525.0))
            self.t_start_s = dr.opaque(mi.Float, 0.0)
            self.t_span_s = dr.opaque(mi.Float, 1.0)
            self.wavelength_quantiles_nm = dr.full(mi.Float, wavelength, 2)

        def traverse(self, callback):
            flags = mi.ParamFlags.NonDifferentiable
            callback.put("t_start_s", self.t_start_s, flags)
            callback.put("t_span_s", self.t_span_s, flags)
            callback.put("wavelength_quantiles_nm", self.wavelength_quantiles_nm, flags)

        def parameters_changed(self, keys):
            if dr.width(self.wavelength_quantiles_nm) < 2:
                raise ValueError("wavelength_quantiles_nm needs >= 2 entries")

        def sample_ray(self, time, sample1, sample2, sample3, active=True):
            pitch = self.pitch_mm
            u = (sample2.x * self.cols - 0.5 * self.cols) * pitch + self.offset_mm[0]
            v = (0.5 * self.rows - sample2.y * self.rows) * pitch + self.offset_mm[1]
            # Mono variants draw no wavelength sample; hash the film and pupil samples
            # into an independent one instead of reusing (and correlating) a dimension.
            u_lambda = mi.sample_tea_float32(
                dr.reinterpret_array(mi.UInt32, sample2.x) ^ dr.reinterpret_array(mi.UInt32, time),
                dr.reinterpret_array(mi.UInt32, sample3.y) + dr.reinterpret_array(mi.UInt32, sample2.y),
                4,
            )
            wavelength = _interp_table(self.wavelength_quantiles_nm, u_lambda)
            t_s = dr.fma(time, self.t_span_s, self.t_start_s)
            angle = self.angle_at(t_s)
            origin, direction, weight = self.tracer.trace_from_sensor(
                mi.Point2f(u, v), mi.Point2f(sample3), mi.Float(wavelength), mi.Float(angle)
            )
            ray = mi.Ray3f(mi.Point3f(origin), mi.Vector3f(direction))
            ray.time = t_s
            weight = dr.select(active & dr.isfinite(weight), weight, 0.0)
            return ray, mi.Spectrum(weight)

        def sample_ray_differential(self, time, sample1, sample2, sample3, active=True):
            ray, weight = self.sample_ray(time, sample1, sample2, sample3, active)
            return mi.RayDifferential3f(ray), weight

        def to_string(self):
            return (f"RelaySensor[{self.cols} x {self.rows} px, pitch {self.pitch_mm} mm, "
                    f"offset {self.offset_mm} mm, tracer {type(self.tracer).__name__}]")

    return RelaySensor
