"""The Mitsuba render engines: the bench's Mitsuba scene, rendered forwards or backwards.

- ``'mitsuba_forward'``: the ``cosup_forward`` integrator (:mod:`optics_sim.render.plugins`)
  starts paths on the lit mirrors, connects them to the LED through the mirrors' BSDF
  and splats them through the relay onto the film;
- ``'mitsuba'``: Mitsuba's ``path`` integrator traces backwards from the film (the
  ``cosup_relay_sensor``) to the DMD textures and the LED.

One :class:`MitsubaEngine` loads the scene once (:func:`optics_sim.render.scene.build_scene`);
each time step then only changes the pattern (the forward integrator's ``pattern``
parameter, or the DMD texture) and the sensor's opaque time window through
``mi.traverse``, so the render kernel compiles at the first step and is reused for
every later one.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from physics._validate import ParameterError, check_int

from ..optics.bench import BenchConfig
from .config import RenderConfig
from .engine import EngineBase


class MitsubaEngine(EngineBase):
    """The bench's Mitsuba scene, loaded once and re-rendered per time step (arguments as :class:`EngineBase`).

    ``cfg.engine`` picks the direction: ``'mitsuba_forward'`` (budget ``cfg.rays_per_mirror``)
    or ``'mitsuba'`` (budget ``cfg.spp``).
    """

    def __init__(self, bench: BenchConfig, cfg: RenderConfig, *, tracer=None, angle_at: Callable | None = None,
                 qe=None):
        super().__init__(bench, cfg, tracer=tracer, angle_at=angle_at, qe=qe)
        import drjit as dr
        import mitsuba as mi

        from .plugins import hold_relay, register_plugins, release
        from .scene import DMD_ID, SENSOR_ID, build_scene, mirror_raster

        self.forward = cfg.engine == "mitsuba_forward"
        self._budget_name = "rays_per_mirror" if self.forward else "spp"
        self.budget = cfg.budget(self._budget_name)
        register_plugins()
        self._dr, self._mi = dr, mi
        quantiles = self.wavelength_quantiles_nm
        self.raster = None if self.forward else mirror_raster(bench.dmd, cfg.texels_per_pitch)
        relay_key = hold_relay(self.tracer, self.angle_at)
        scene = build_scene(cfg, bench, self.raster, relay_key, self.throughput,
                            wavelength_nm=float(quantiles[quantiles.size // 2]))
        try:
            self.scene = mi.load_dict(scene)
        finally:
            # the plugins took what they name when they were built: held on, every bench of a
            # study kept its tracer for the life of the process
            release(relay_key)
            if "dmd_key" in scene["integrator"]:
                release(scene["integrator"]["dmd_key"])
        self.params = mi.traverse(self.scene)
        if self.forward:
            self._pattern_key = "integrator.pattern"
        else:
            self._pattern_key = (f"{DMD_ID}.emitter.radiance.data" if cfg.emissive_dmd
                                 else f"{DMD_ID}.bsdf.bsdf_1.weight.data")
        self._t_start_key = f"{SENSOR_ID}.t_start_s"
        self._t_span_key = f"{SENSOR_ID}.t_span_s"
        missing = [k for k in (self._pattern_key, self._t_start_key, self._t_span_key) if k not in self.params]
        if missing:
            raise RuntimeError(f"scene parameters {missing} not found; Mitsuba named them differently")
        self.params[f"{SENSOR_ID}.wavelength_quantiles_nm"] = mi.Float(quantiles.astype(np.float32))
        self.params.update()
        if cfg.emissive_dmd:
            self._texture_scale = self.raster.coverage * np.float32(self.throughput.lit_radiance_w_per_mm2_sr(cfg.led))
        else:
            self._texture_scale = None

    @property
    def sampling(self) -> dict:
        """``{"rays_per_mirror": n}`` (forward) or ``{"spp": n}`` (backward): the budget per step."""
        return {self._budget_name: int(self.budget)}

    def set_pattern(self, pattern: np.ndarray) -> None:
        """Show an ``(M, N)`` pattern in [0, 1] on the DMD."""
        pattern = self.bench.dmd.check_pattern(pattern)
        if self.forward:
            self.params[self._pattern_key] = self._mi.Float(np.asarray(pattern, np.float32).ravel())
            return
        texture = self.raster.pattern_texture(pattern)
        if self._texture_scale is not None:
            texture = texture * self._texture_scale
        self.params[self._pattern_key] = self._mi.TensorXf(texture[..., None])

    def render(self, pattern: np.ndarray, t_start_s: float, t_end_s: float, *, seed: int = 0,
               budget: float | None = None, variance: bool = False):
        """Render one time step.

        Parameters
        ----------
        pattern : (M, N) ndarray
            DMD pattern in [0, 1] (scene frame x coded aperture).
        t_start_s, t_end_s : float
            Step window in seconds (galvo time base).
        seed : int
            Sampler seed of this step (>= 0).
        budget : int, optional
            Override the budget: rays per mirror of value 1 (forward) or samples per
            pixel (backward).
        variance : bool
            Also return the image's Monte-Carlo variance.

        Returns
        -------
        (rows, cols) float32 ndarray
            Irradiance in W/mm^2 averaged over the window; with ``variance``, a pair
            ``(image, variance)``, the variance (rows, cols) in (W/mm^2)^2 from the
            forward integrator's rays, None from the backward render (its film does not
            keep it).
        """
        dr, mi = self._dr, self._mi
        self._prepare(t_start_s, t_end_s)
        seed = check_int("seed", seed, low=0, high=2**32 - 1)  # the samplers' seeds are 32-bit
        budget = self.budget if budget is None else budget
        if not (isinstance(budget, int | float) and budget > 0):
            raise ParameterError(self._budget_name, budget, "a number > 0")
        self.set_pattern(pattern)
        self.params[self._t_start_key] = dr.opaque(mi.Float, float(t_start_s))
        self.params[self._t_span_key] = dr.opaque(mi.Float, float(t_end_s - t_start_s))
        self.params.update()
        image = np.array(mi.render(self.scene, seed=seed, spp=int(math.ceil(budget))), dtype=np.float32)
        if not variance:
            return image[..., 0]
        return image[..., 0], (image[..., 1].astype(np.float64) if self.forward else None)
