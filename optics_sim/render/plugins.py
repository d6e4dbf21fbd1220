"""Mitsuba plugins of the COSUP bench, registered in one place.

- ``cosup_relay_sensor``: a Python :class:`mitsuba.Sensor` whose ``sample_ray`` maps a
  film sample to a point of the sensor region of interest, draws a wavelength from the
  band's quantile table, turns the ray's shutter time into a galvo angle through the
  galvo drive (per ray, so the sweep within a step is rendered as motion blur) and asks
  the relay tracer for the ray leaving lens 1 towards the DMD. The backward render
  (Mitsuba's ``path`` integrator) starts its paths here.
- ``cosup_forward``: a Python :class:`mitsuba.AdjointIntegrator` that renders the same
  image forwards, in the manner of Mitsuba's particle tracer: paths are sampled on the
  lit mirrors only (importance by the pattern, :mod:`optics_sim.render.mirror_sampling`),
  connected to the scene's LED by the DMD surface's BSDF (the tilted on-state mirror:
  ``bsdf.sample`` gives the incident direction, ``emitter.eval`` the LED's radiance
  there, so the LED's size, incidence and spectrum-free radiance, the tilt and the
  mirror's reflectance all come from the scene), traced through the relay tracer to the
  sensor the ``cosup_relay_sensor`` describes, and splatted into an ``ImageBlock`` at
  the sensor pitch. ``spp`` is the budget of rays for a mirror of pattern value 1.

Mitsuba cannot hold arbitrary Python objects in a scene dictionary, so the tracer, the
drive and the DMD geometry are kept in a small registry (:func:`hold_relay`,
:func:`hold_dmd`) and the scene names them by key; the plugins take them when they are
built, and the engine then releases the keys (:func:`release`).

What changes between time steps (the time window, the pattern) lives in ``dr.opaque``
leaves or input arrays exposed through ``traverse``, so one compiled kernel serves every
step. The shutter given to Mitsuba is always ``[0, 1]``: the shutter times are literals
of the generated code and would recompile it per step.
"""

from __future__ import annotations

import itertools

import drjit as dr
import mitsuba as mi
import numpy as np

from .config import VARIANTS

SENSOR_PLUGIN = "cosup_relay_sensor"
FORWARD_PLUGIN = "cosup_forward"
START_Z_MM = 1.0
"""Height above the DMD plane at which the sensor's backward rays start (mm)."""

_REGISTERED: set[str] = set()
_HELD: dict[str, object] = {}
_KEYS = itertools.count()


def _hold(value, same) -> str:
    for key, held in _HELD.items():
        if same(held):
            return key
    key = f"held-{next(_KEYS)}"
    _HELD[key] = value
    return key


def _held(key, prop: str, kind: type):
    value = _HELD.get(key)
    if not isinstance(value, kind):
        raise ValueError(f"{prop}={key!r} names nothing held by hold_{'relay' if kind is tuple else 'dmd'}()")
    return value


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
    return _hold((tracer, angle_at),
                 lambda held: isinstance(held, tuple) and held[0] is tracer and held[1] == angle_at)


def hold_dmd(dmd) -> str:
    """Keep a DMD geometry (``DMDConfig``) for integrators built later; return its key."""
    from ..optics.dmd import DMDConfig

    if not isinstance(dmd, DMDConfig):
        raise TypeError(f"dmd {dmd!r} is not a DMDConfig")
    return _hold(dmd, lambda held: held == dmd)


def release(key: str) -> None:
    """Forget what is held under ``key`` (no error if nothing is held)."""
    _HELD.pop(key, None)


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
    mi.register_integrator(FORWARD_PLUGIN, _forward_integrator_class())
    _REGISTERED.add(variant)


def _relay_sensor_class():
    from .config import DIFFRACTION_PSFS
    from .mirror_sampling import interp_table
    from .psf_offsets import diffraction_offsets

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
        diffraction : str
            ``'none'``, ``'airy'`` (move every film sample, backward, or landing point,
            forward, by a sample of the Airy PSF of the tracer's working NA) or
            ``'wavefront'`` (the forward integrator only: land at the chief ray moved by a
            sample of the wavefront PSF; :mod:`optics_sim.render.psf_offsets`).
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
            self.tracer, self.angle_at = _held(props.get("relay_key"), "relay_key", tuple)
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
            kind = props.get("diffraction", "none")
            if kind not in ("none", *DIFFRACTION_PSFS):
                raise ValueError(f"diffraction={kind!r}: expected 'none' or one of {DIFFRACTION_PSFS}")
            self.diffraction = diffraction_offsets(None if kind == "none" else kind, self.tracer)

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
            wavelength = interp_table(self.wavelength_quantiles_nm, u_lambda)
            if self.diffraction is not None:
                # The Airy PSF is symmetric: moving the film point backward by a sample of
                # it blurs the image as moving the landing points forward does (a
                # wavefront PSF is not: RenderConfig keeps it to the forward engines).
                bits = [dr.reinterpret_array(mi.UInt32, a) for a in (sample2.x, sample2.y, sample3.x, time)]
                du, dv = self.diffraction(mi.Point2f(mi.sample_tea_float32(bits[1] ^ bits[3], bits[2] + bits[0], 4),
                                              mi.sample_tea_float32(bits[0] + bits[2], bits[3] ^ bits[1], 6)),
                                   wavelength)
                u, v = u + du, v + dv
            t_s = dr.fma(time, self.t_span_s, self.t_start_s)
            angle = self.angle_at(t_s)
            origin, direction, weight = self.tracer.trace_from_sensor(
                mi.Point2f(u, v), mi.Point2f(sample3), mi.Float(wavelength), mi.Float(angle)
            )
            # Start just above the DMD: between lens 1 and the DMD there is only air, and the
            # LED rectangle (a stand-in for the illumination's radiance field) must not
            # shadow the imaging cone, which it reaches at large fields (7 % at 2 mm of a
            # 714 x 574 pattern when the rays started at lens 1).
            origin = mi.Point3f(origin) + mi.Vector3f(direction) * ((START_Z_MM - origin.z) / direction.z)
            ray = mi.Ray3f(origin, mi.Vector3f(direction))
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


def _forward_integrator_class():
    from ..optics.dmd import DMDConfig
    from .mirror_sampling import MirrorSampler, interp_table, relay_rays, splat

    class ForwardIntegrator(mi.AdjointIntegrator):
        """Forward (particle) rendering of the COSUP bench; see the module docstring.

        Properties (scene dictionary)
        -----------------------------
        dmd_key : str
            Key from :func:`hold_dmd`: the pattern region's geometry (mirror centres,
            outlines, layout). The scene's DMD shape must lie in the plane z = 0, facing
            +z, with the on-state mirror as its BSDF.
        radiance_bound : float
            The most radiance the DMD sends towards the relay (W/mm^2/sr; the LED's
            through the mirrors' reflectance): the full scale of the splat's sums
            (:func:`~optics_sim.render.mirror_sampling.splat`).

        Traversed parameters
        --------------------
        pattern : Float
            The ``M x N`` displayed pattern in [0, 1], row-major (``M * N`` entries).

        ``render(scene, sensor, seed, spp)`` needs a ``cosup_relay_sensor`` (its tracer,
        galvo drive, time window, wavelength table and pixel grid) and returns
        ``(rows, cols, 2)``: the sensor irradiance in W/mm^2, averaged over each pixel and
        the step window, and its Monte-Carlo variance in (W/mm^2)^2 (the rays' sum of
        squares); ``spp`` is the rays for a mirror of value 1.
        """

        def __init__(self, props):
            mi.AdjointIntegrator.__init__(self, props)
            self.dmd = _held(props.get("dmd_key"), "dmd_key", DMDConfig)
            self.mirrors = MirrorSampler(self.dmd)
            self.radiance_bound = float(props.get("radiance_bound", 0.0))
            if not self.radiance_bound > 0:
                raise ValueError(f"{FORWARD_PLUGIN} needs radiance_bound > 0 (W/mm^2/sr), got {self.radiance_bound}")
            self.pattern = dr.zeros(mi.Float, self.dmd.rows * self.dmd.cols)

        def traverse(self, callback):
            callback.put("pattern", self.pattern, mi.ParamFlags.NonDifferentiable)

        def parameters_changed(self, keys):
            if dr.width(self.pattern) != self.dmd.rows * self.dmd.cols:
                raise ValueError(f"pattern has {dr.width(self.pattern)} entries; the DMD needs "
                                 f"{self.dmd.rows} x {self.dmd.cols}")

        def render(self, scene, sensor=0, seed=0, spp=0, develop=True, evaluate=True):
            if isinstance(sensor, int):
                sensor = scene.sensors()[sensor]
            if not hasattr(sensor, "tracer"):
                raise ValueError(f"{FORWARD_PLUGIN} renders through a {SENSOR_PLUGIN} sensor, not {sensor}")
            shape = (sensor.rows, sensor.cols)
            pattern = np.asarray(self.pattern, dtype=np.float64).reshape(self.dmd.rows, self.dmd.cols)
            table = self.mirrors.allocate(pattern, spp, int(seed))
            if table is None:
                return mi.TensorXf(dr.zeros(mi.Float, shape[0] * shape[1] * 2), (*shape, 2))
            starts = self.mirrors.starts(table, sensor.t_start_s, sensor.t_span_s,
                                         lambda u: interp_table(sensor.wavelength_quantiles_nm, u))
            rays = relay_rays(sensor.tracer, sensor.angle_at, starts, sensor.diffraction)
            radiance = self._illumination(scene, starts.xy_mm, rays.direction, rays.valid, table.seed32)
            scale = table.area_per_ray_mm2 / sensor.pitch_mm**2
            image, square = splat(rays.uv, dr.opaque(mi.Float, scale) * rays.throughput * radiance, rays.valid, shape,
                                  sensor.pitch_mm, sensor.offset_mm,
                                  full_scale=scale * rays.slope_area * self.radiance_bound, second_moment=True)
            return mi.TensorXf(mi.Float(np.stack([image, square.astype(np.float32)], axis=-1).ravel()), (*shape, 2))

        @staticmethod
        def _illumination(scene, xy_mm, direction, active, seed32):
            """Radiance the DMD sends along ``direction`` from ``xy_mm``: its BSDF times the LED behind it."""
            n = dr.width(direction)
            si = scene.ray_intersect(mi.Ray3f(mi.Point3f(xy_mm.x, xy_mm.y, 1.0), mi.Vector3f(0.0, 0.0, -1.0)),
                                     active)
            active = active & si.is_valid()
            si.wi = si.to_local(mi.Vector3f(direction))
            sampler = mi.PCG32(n, dr.opaque(mi.UInt64, seed32))
            bs, bsdf_weight = si.bsdf().sample(mi.BSDFContext(mi.TransportMode.Radiance), si,
                                               sampler.next_float32(),
                                               mi.Point2f(sampler.next_float32(), sampler.next_float32()), active)
            active = active & (bs.pdf > 0)
            incident = si.to_world(bs.wo)
            # The DMD is a plane: a micrometre along the ray clears it (spawn_ray's offset is tens of um here).
            led = scene.ray_intersect(mi.Ray3f(si.p + incident * 1e-3, incident), active)
            active = active & led.is_valid()
            emitted = led.emitter(scene, active).eval(led, active)
            return dr.select(active, mi.Float(bsdf_weight[0] * emitted[0]), 0.0)

        def to_string(self):
            return f"ForwardIntegrator[DMD {self.dmd.rows} x {self.dmd.cols}, {self.dmd.layout}]"

    return ForwardIntegrator
