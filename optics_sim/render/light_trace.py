"""The ``'light_trace'`` engine: forward rays from the lit micromirrors, without the Mitsuba scene.

Rays start on the lit mirrors and go through the relay tracer to the sensor exactly as
in the Mitsuba forward integrator (:mod:`optics_sim.render.mirror_sampling`), but the
DMD is an emitter with the pattern multiplied in: an on-mirror of value ``p`` is a
Lambertian emitter of radiance ``L_p = p * led_radiance * throughput`` (the
emissive-DMD mode of the backward render), so the LED, its incidence, the tilted
mirrors and their BSDF are absent. It is the reference that isolates the relay from
the illumination.

One kernel serves every step: the per-step values (window, seed, weight) are
``dr.opaque`` scalars and the per-step ray tables plain input arrays, so the
generated code (and its hash) only depends on the bench.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from physics._validate import check_int

from ..optics.bench import BenchConfig
from .config import RenderConfig
from .engine import EngineBase
from .mirror_sampling import MirrorSampler, interp_table, relay_rays, splat
from .psf_offsets import diffraction_offsets


class LightTraceEngine(EngineBase):
    """The ``'light_trace'`` engine: forward light tracing of the bench (see the module docstring).

    Arguments as :class:`~optics_sim.render.engine.EngineBase`; ``cfg.rays_per_mirror`` is
    the ray budget, and ``tracer`` must offer the forward part of the tracer contract
    (``trace_from_dmd``, ``source_slopes``; docs/architecture.md).
    """

    def __init__(self, bench: BenchConfig, cfg: RenderConfig, *, tracer=None, angle_at: Callable | None = None,
                 qe=None):
        super().__init__(bench, cfg, tracer=tracer, angle_at=angle_at, qe=qe)
        import mitsuba as mi

        self.rays_per_mirror = cfg.budget("rays_per_mirror")
        self.radiance_w_per_mm2_sr = self.throughput.lit_radiance_w_per_mm2_sr(cfg.led)
        wavelengths = mi.Float(self.wavelength_quantiles_nm.astype(np.float32))
        self._wavelength_at = lambda u: interp_table(wavelengths, u)
        self.mirrors = MirrorSampler(bench.dmd)
        self.diffraction = diffraction_offsets(cfg.diffraction_model, self.tracer)

    @property
    def sampling(self) -> dict:
        """``{"rays_per_mirror": rays per step for a mirror of value 1}``."""
        return {"rays_per_mirror": int(self.rays_per_mirror)}

    def render(self, pattern: np.ndarray, t_start_s: float, t_end_s: float, *, seed: int = 0,
               budget: float | None = None, variance: bool = False):
        """Render one time step by forward light tracing.

        Parameters
        ----------
        pattern : (M, N) ndarray
            DMD pattern in [0, 1].
        t_start_s, t_end_s : float
            Step window in seconds (galvo time base), ``t_end_s >= t_start_s``.
        seed : int
            Seed of this step (>= 0).
        budget : float, optional
            Rays per mirror of value 1 (a mirror of value ``p`` gets about ``p`` times
            as many); default ``cfg.rays_per_mirror``.
        variance : bool
            Also return the image's Monte-Carlo variance.

        Returns
        -------
        (rows, cols) float32 ndarray
            Sensor irradiance in W/mm^2 averaged over the pixel and the window; with
            ``variance``, a pair ``(image, variance)``, the variance (rows, cols) float64
            in (W/mm^2)^2 (:func:`~optics_sim.render.mirror_sampling.splat`).
        """
        import drjit as dr
        from drjit.llvm.ad import Float

        pattern = self.bench.dmd.check_pattern(pattern)
        self._prepare(t_start_s, t_end_s)
        seed = check_int("seed", seed, low=0, high=2**32 - 1)  # the samplers' seeds are 32-bit
        table = self.mirrors.allocate(pattern, self.rays_per_mirror if budget is None else budget, seed)
        if table is None:
            image = np.zeros(self.shape, np.float32)
            return (image, np.zeros(self.shape)) if variance else image
        starts = self.mirrors.starts(table, t_start_s, t_end_s - t_start_s, self._wavelength_at)
        rays = relay_rays(self.tracer, self.angle_at, starts, self.diffraction)
        scale = self.radiance_w_per_mm2_sr * table.area_per_ray_mm2 / self.bench.pitch_mm**2
        out = splat(rays.uv, dr.opaque(Float, scale) * rays.throughput, rays.valid, self.shape,
                    float(self.bench.pitch_mm), self.bench.roi_offset_mm, full_scale=scale * rays.slope_area,
                    second_moment=variance)
        return tuple(part.reshape(self.shape) for part in out) if variance else out.reshape(self.shape)
