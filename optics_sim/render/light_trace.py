"""Forward light tracing of the bench: rays from the lit micromirrors, splatted onto the sensor.

The Mitsuba render traces each film sample backwards and lets the DMD decide its
radiance, so for sparse COSUP patterns (1 mirror in T lit, a relay that blurs over
several pixels) most backward rays end on dark mirrors. This engine launches rays
only where there is light:

1. **Mirror** (importance sampling): ``N = rays_per_mirror * sum(pattern)`` rays per
   step are shared among the mirrors in proportion to their pattern value by
   systematic sampling (one random offset, ``u_k = (k + xi) / N`` through the
   cumulative pattern), so a mirror of value ``p`` gets ``floor`` or ``ceil`` of
   ``N p / sum(pattern)`` rays.
2. **Point, pupil, time, wavelength** per ray: the ``j``-th ray of a mirror takes the
   ``j``-th point of a 6-D Kronecker (R_d) lattice, shifted by a per-mirror random
   Cranley-Patterson rotation (unbiased, stratified within each mirror). The point is
   uniform on the mirror outline of :meth:`DMDConfig.mirror_outline_mm`; points nearer
   to a neighbour's centre get weight 0, which is the nearest-centre clipping of the
   diamond outlines in :func:`optics_sim.render.scene.mirror_raster`. The pupil
   sample is spread over the tracer's paraxial slope disc seen from the DMD point
   (``RelayTracer.trace_from_dmd(..., aim='paraxial')``), the time is uniform in the
   step window and drives the galvo (``angle_at``), the wavelength is drawn from the
   LED x QE photoelectron spectrum (:func:`optics_sim.radiometry.wavelength_sampler`).
3. **Splat**: the landing point ``(u, v)`` selects a pixel of the region of interest
   (the sensor-frame pixel grid of docs/architecture.md) and ``dr.scatter_reduce``
   adds the ray's power divided by the pixel area (parallel atomic adds: a rerun with
   the same seed agrees to float rounding, not bit for bit).

Radiometry: an on-mirror of value ``p`` is a Lambertian emitter of radiance
``L_p = p * led_radiance * dmd_reflectance`` (the emissive-DMD mode of the Mitsuba
render). With slopes ``a = (a_x, a_y)`` uniform over a disc of area ``A_s``,
``d omega = cos^3(theta) da`` and the emitted power is ``L cos(theta) dA d omega``, so a
ray carries ``L A_mirror A_s cos^4(theta) / n`` for ``n`` rays per mirror, with
``A_mirror = fill_factor * pitch^2`` the outline's area. The image is thus the same
quantity as the Mitsuba engine's render: sensor irradiance in W/mm^2 averaged over
the pixel and the step window, before diffraction.

One kernel serves every step: the per-step values (window, seed, weight) are
``dr.opaque`` scalars and the per-step ray tables plain input arrays, so the
generated code (and its hash) only depends on the bench.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from physics._validate import ParameterError, check_int

from ..optics.bench import BenchConfig
from ..radiometry import led_radiance_w_per_mm2_sr
from .config import RenderConfig, dmd_reflectance
from .engine import EngineBase

_DIMENSIONS = 6  # point (2), pupil (2), time, wavelength
_TWO_POW_M24 = 1.0 / (1 << 24)


def kronecker_generators(dimensions: int = _DIMENSIONS) -> list[int]:
    """32-bit fixed-point generators ``alpha_i = phi_d^-i mod 1`` of the R_d sequence (Roberts 2018).

    ``phi_d`` is the positive root of ``x^(d+1) = x + 1``; point ``j`` of the sequence is
    ``frac(shift + j * alpha)``, computed exactly in wrapping 32-bit integers.
    """
    phi = 2.0
    for _ in range(64):
        phi = (1.0 + phi) ** (1.0 / (dimensions + 1))
    return [int((phi ** -(i + 1) % 1.0) * 2**32) & 0xFFFFFFFF for i in range(dimensions)]


def _neighbour_offsets_mm(dmd) -> np.ndarray:
    """Centre offsets (x, y) of the mirrors that can claim part of a mirror's outline."""
    p = dmd.pitch_mm
    if dmd.layout == "diamond":
        return np.array([(p, 0.0), (-p, 0.0), (0.5 * p, p), (-0.5 * p, p), (0.5 * p, -p), (-0.5 * p, -p)])
    return np.array([(dn * p, dm * p) for dm in (-1, 0, 1) for dn in (-1, 0, 1) if (dm, dn) != (0, 0)])


def allocate_rays(pattern: np.ndarray, n_rays: int, offset: float) -> np.ndarray:
    """Rays per mirror by systematic sampling of the pattern's cumulative sum.

    Parameters
    ----------
    pattern : (K,) ndarray
        Non-negative values of the mirrors, not all zero.
    n_rays : int
        Total number of rays.
    offset : float
        Random offset ``xi`` in [0, 1) shared by all rays.

    Returns
    -------
    (K,) int64 ndarray
        Ray counts summing to ``n_rays``; their expectation over ``xi`` is
        ``n_rays * pattern / pattern.sum()``.
    """
    cdf = np.concatenate([[0.0], np.cumsum(pattern, dtype=np.float64)])
    edges = np.ceil(cdf / cdf[-1] * n_rays - offset).astype(np.int64)
    edges[-1] = n_rays
    return np.diff(np.clip(edges, 0, n_rays))


class LightTraceEngine(EngineBase):
    """The ``'light_trace'`` engine: forward light tracing of the bench (see the module docstring).

    Arguments as :class:`~optics_sim.render.engine.EngineBase`; ``cfg.rays_per_mirror`` is
    the ray budget, and ``tracer`` must offer ``trace_from_dmd`` and ``_aimed_slopes`` /
    ``_aim_dmd`` (:class:`~optics_sim.optics.tracer.RelayTracer`).
    """

    def __init__(self, bench: BenchConfig, cfg: RenderConfig, *, tracer=None, angle_at: Callable | None = None,
                 qe=None):
        super().__init__(bench, cfg, tracer=tracer, angle_at=angle_at, qe=qe)
        import drjit as dr
        import mitsuba as mi

        from .plugins import _interp_table

        self.rays_per_mirror = cfg.budget("rays_per_mirror")
        self.radiance_w_per_mm2_sr = float(led_radiance_w_per_mm2_sr(cfg.led) * dmd_reflectance(cfg, bench.dmd))
        self._wavelengths = mi.Float(self.wavelength_quantiles_nm.astype(np.float32))
        self._interp = _interp_table
        outline = bench.dmd.mirror_outline_mm()
        self._corner, self._edge1, self._edge2 = outline[0], outline[1] - outline[0], outline[3] - outline[0]
        self.mirror_area_mm2 = float(abs(self._edge1[0] * self._edge2[1] - self._edge1[1] * self._edge2[0]))
        self._neighbours = _neighbour_offsets_mm(bench.dmd)
        x, y = bench.dmd.pixel_centres_mm()
        self._centres = (x.ravel().astype(np.float32), y.ravel().astype(np.float32))
        self._generators = kronecker_generators()
        self._dr, self._mi = dr, mi

    @property
    def sampling(self) -> dict:
        """``{"rays_per_mirror": rays per step for a mirror of value 1}``."""
        return {"rays_per_mirror": int(self.rays_per_mirror)}

    def render(self, pattern: np.ndarray, t_start_s: float, t_end_s: float, *, seed: int = 0,
               rays_per_mirror: float | None = None) -> np.ndarray:
        """Render one time step by forward light tracing.

        Parameters
        ----------
        pattern : (M, N) ndarray
            DMD pattern in [0, 1].
        t_start_s, t_end_s : float
            Step window in seconds (galvo time base), ``t_end_s >= t_start_s``.
        seed : int
            Seed of this step (>= 0).
        rays_per_mirror : float, optional
            Rays per mirror of value 1 (a mirror of value ``p`` gets about ``p`` times
            as many); default ``cfg.rays_per_mirror``.

        Returns
        -------
        (rows, cols) float32 ndarray
            Sensor irradiance in W/mm^2 averaged over the pixel and the window.
        """
        pattern = self.bench.dmd.check_pattern(pattern)
        self._check_window(t_start_s, t_end_s)
        seed = check_int("seed", seed, low=0)
        budget = self.rays_per_mirror if rays_per_mirror is None else rays_per_mirror
        if not (isinstance(budget, int | float) and budget > 0):
            raise ParameterError("rays_per_mirror", budget, "a number > 0")
        rows, cols = self.shape
        flat = np.asarray(pattern, dtype=np.float64).ravel()
        lit = np.flatnonzero(flat > 0)
        total = float(flat[lit].sum())
        n_rays = int(math.ceil(budget * total)) if lit.size else 0
        if n_rays == 0:
            return np.zeros((rows, cols), np.float32)
        rng = np.random.default_rng(seed)
        counts = allocate_rays(flat[lit], n_rays, float(rng.random()))
        keep = counts > 0
        lit, counts = lit[keep], counts[keep]
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        # Power per ray / pixel area, without the per-ray cos^4 and slope-disc area.
        scale = self.radiance_w_per_mm2_sr * self.mirror_area_mm2 * total / n_rays / self.bench.pitch_mm**2
        image = self._trace(np.repeat(np.arange(lit.size, dtype=np.uint32), counts), lit.astype(np.uint32),
                            first.astype(np.uint32), t_start_s, t_end_s - t_start_s, scale,
                            int(rng.integers(0, 2**32)))
        return np.asarray(image, dtype=np.float32).reshape(rows, cols)

    def _trace(self, ray_mirror, lit, first, t_start_s, t_span_s, scale, seed32):
        """Trace and splat one step's rays; returns the flat image (Dr.Jit Float)."""
        dr = self._dr
        from drjit.llvm.ad import PCG32, Array2f, Bool, Float, UInt32, UInt64

        rows, cols = self.shape
        pitch, (du, dv) = float(self.bench.pitch_mm), (float(o) for o in self.bench.roi_offset_mm)
        k = dr.arange(UInt32, ray_mirror.size)
        mirror = UInt32(ray_mirror)
        flat = dr.gather(UInt32, UInt32(lit), mirror)
        j = k - dr.gather(UInt32, UInt32(first), mirror)
        # Per-mirror random shift of the lattice: a PCG32 stream seeded by the mirror alone.
        rng = PCG32(dr.width(k))
        rng.seed(UInt64(dr.opaque(UInt32, seed32)), UInt64(flat))
        u = [Float((j * alpha + rng.next_uint32()) >> 8) * _TWO_POW_M24 for alpha in self._generators]
        c0, e1, e2 = self._corner, self._edge1, self._edge2
        dx = float(c0[0]) + u[0] * float(e1[0]) + u[1] * float(e2[0])
        dy = float(c0[1]) + u[0] * float(e1[1]) + u[1] * float(e2[1])
        inside = dr.full(Bool, True, dr.width(k))
        for cx, cy in self._neighbours:
            inside &= dx * float(cx) + dy * float(cy) <= 0.5 * float(cx * cx + cy * cy)
        xy = Array2f(dr.gather(Float, Float(self._centres[0]), flat) + dx,
                     dr.gather(Float, Float(self._centres[1]), flat) + dy)
        pupil = Array2f(u[2], u[3])
        t_s = dr.fma(u[4], dr.opaque(Float, float(t_span_s)), dr.opaque(Float, float(t_start_s)))
        angle = Float(self.angle_at(t_s))
        wavelength = Float(self._interp(self._wavelengths, u[5]))
        uv, _, valid = self.tracer.trace_from_dmd(xy, pupil, wavelength, angle, aim="paraxial")
        # Same call as inside trace_from_dmd, so the kernel computes the slopes once.
        ax, ay, disc_area = self.tracer._aimed_slopes(xy, angle, pupil, self.tracer._aim_dmd, Array2f)
        cos2 = 1.0 / (1.0 + ax * ax + ay * ay)
        weight = dr.opaque(Float, float(scale)) * float(disc_area) * cos2 * cos2
        col = dr.floor((uv.x - du) * (1.0 / pitch) + 0.5 * cols)
        row = dr.floor(0.5 * rows - (uv.y - dv) * (1.0 / pitch))
        hit = valid & inside & (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
        index = UInt32(dr.select(hit, row, 0.0)) * cols + UInt32(dr.select(hit, col, 0.0))
        image = dr.zeros(Float, rows * cols)
        dr.scatter_reduce(dr.ReduceOp.Add, image, weight, index, hit)
        dr.eval(image)
        return image
