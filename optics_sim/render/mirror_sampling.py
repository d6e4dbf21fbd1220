"""Rays that start on the lit micromirrors, shared by the forward engines.

The backward render traces each film sample and lets the DMD decide its radiance, so
for sparse COSUP patterns (1 mirror in T lit, a relay that blurs over several pixels)
most backward rays end on dark mirrors. The forward engines (the Mitsuba integrator
``cosup_forward`` of :mod:`optics_sim.render.plugins` and the light tracer of
:mod:`optics_sim.render.light_trace`) launch rays only where there is light:

1. **Mirror** (importance sampling, :func:`allocate_rays`): ``N = rays_per_mirror *
   sum(pattern)`` rays per step are shared among the mirrors in proportion to their
   pattern value by systematic sampling (one random offset, ``u_k = (k + xi) / N``
   through the cumulative pattern), so a mirror of value ``p`` gets ``floor`` or
   ``ceil`` of ``N p / sum(pattern)`` rays.
2. **Point, pupil, time, wavelength** per ray (:meth:`MirrorSampler.starts`): the
   ``j``-th ray of a mirror takes the ``j``-th point of a 6-D Kronecker (R_d) lattice,
   shifted by a per-mirror random Cranley-Patterson rotation (unbiased, stratified
   within each mirror). The point is uniform on the mirror's reflecting polygon: the
   outline of :meth:`DMDConfig.mirror_outline_mm` clipped where it is nearer to a
   neighbour's centre (:func:`~optics_sim.optics.grating.mirror_polygon_mm`, the nearest-centre
   clipping of :func:`optics_sim.render.scene.mirror_raster`), reached through a fan of
   triangles from the mirror's centre (the first uniform picks the triangle by area and
   is rescaled within it), so no ray is spent outside it (on the outline with the clipped
   part weighted 0, the default lattice's enlarged diamonds lost 15 % of their rays).
   The time is uniform in the step window and the wavelength is drawn from the LED x QE
   photoelectron spectrum.
3. **Relay** (:func:`relay_rays`): the pupil sample is spread over the tracer's
   paraxial slope disc seen from the DMD point (``RelayTracer.trace_from_dmd(...,
   aim='paraxial')``), the galvo angle follows the ray's time.
4. **Diffraction** (:mod:`optics_sim.render.psf_offsets`): the landing point moves by a
   sample of the Airy pattern of the working NA at the ray's wavelength, so the image is
   the geometric one convolved with it, tails included; or the ray lands at its chief
   ray's landing point moved by a sample of the wavefront PSF of its field and
   wavelength (uniforms hashed from the ray's index).
5. **Splat** (:func:`splat`): the landing point ``(u, v)`` adds its value to the pixel
   that contains it, summed in 64-bit fixed point in the tracing kernel, so a rerun with
   the same seed repeats bit for bit; the sum of the squared values is the image's
   Monte-Carlo variance (the engines' ``render(..., variance=True)``).

Radiometry: a point of an on-mirror that sends radiance ``L`` towards the relay, with
slopes ``a = (a_x, a_y)`` uniform over a disc of area ``A_s``, ``d omega = cos^3(theta)
da`` and emitted power ``L cos(theta) dA d omega``, makes a ray carry ``L A_mirror A_s
cos^4(theta) / n`` for ``n`` rays per mirror, with ``A_mirror`` the reflecting polygon's
area, ``fill_factor`` times the cell's (pitch x row pitch). Divided by the pixel area, the splatted image is the sensor
irradiance in W/mm^2 averaged over the pixel and the step window, before diffraction:
the quantity of the backward render (with the same diffraction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from physics._validate import ParameterError

from ..optics.dmd import DMDConfig
from ..optics.grating import mirror_polygon_mm

_DIMENSIONS = 6  # point (2), pupil (2), time, wavelength
_DIFFRACTION_SALTS = (0x5BD1E995, 0x27D4EB2F, 0x165667B1, 0x9E3779B9, 0x85EBCA77)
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


@dataclass(frozen=True)
class RayTable:
    """One step's rays, mirror by mirror (host arrays).

    Attributes
    ----------
    ray_mirror : (N,) uint32 ndarray
        Index into ``lit`` of each ray's mirror.
    lit : (L,) uint32 ndarray
        Flat DMD index ``m * cols + n`` of the mirrors that get rays.
    first : (L,) uint32 ndarray
        Index of each lit mirror's first ray.
    area_per_ray_mm2 : float
        ``A_mirror * sum(pattern) / N``: the mirror area each ray stands for.
    seed32 : int
        Seed of the per-mirror lattice shifts.
    """

    ray_mirror: np.ndarray
    lit: np.ndarray
    first: np.ndarray
    area_per_ray_mm2: float
    seed32: int


@dataclass(frozen=True)
class RayStarts:
    """Per-ray start samples (Dr.Jit arrays of one width)."""

    xy_mm: object
    """Start point on the DMD (Array2f, mm)."""
    pupil: object
    """Pupil sample in [0, 1)^2 (Array2f)."""
    t_s: object
    """Time in the galvo time base (Float, s)."""
    wavelength_nm: object
    """Wavelength (Float, nm)."""
    diffraction: object
    """Five uniforms in [0, 1) hashed from the ray's index, for the diffraction samplers of
    :mod:`optics_sim.render.psf_offsets` (a list of Float; the Airy offsets use two)."""


def interp_table(table, u):
    """Piecewise-linear lookup of a uniformly spaced table (Dr.Jit Float) at ``u`` in [0, 1]."""
    import drjit as dr
    from drjit.llvm.ad import Float, UInt32

    last = dr.width(table) - 1
    x = dr.clip(u, 0.0, 1.0) * float(last)
    i = dr.minimum(UInt32(x), max(last - 1, 0))
    frac = x - Float(i)
    lo = dr.gather(Float, table, i)
    hi = dr.gather(Float, table, dr.minimum(i + 1, last))
    return dr.fma(hi - lo, frac, lo)


class MirrorSampler:
    """Ray starts on the lit mirrors of one DMD (see the module docstring).

    Parameters
    ----------
    dmd : DMDConfig
        Pattern region: rows, columns, pitch, layout, fill factor.
    """

    def __init__(self, dmd: DMDConfig):
        self.dmd = dmd
        polygon = mirror_polygon_mm(dmd)
        corners = list(zip(polygon, np.roll(polygon, -1, axis=0), strict=True))
        areas = np.array([0.5 * (a[0] * b[1] - a[1] * b[0]) for a, b in corners])
        self._fan = [(a, b) for (a, b), area in zip(corners, areas, strict=True) if area > 0]
        self.mirror_area_mm2 = float(areas[areas > 0].sum())
        self._fan_cdf = np.concatenate([[0.0], np.cumsum(areas[areas > 0])]) / self.mirror_area_mm2
        x, y = dmd.pixel_centres_mm()
        self._centres = (x.ravel().astype(np.float32), y.ravel().astype(np.float32))
        self._generators = kronecker_generators()

    def allocate(self, pattern: np.ndarray, rays_per_mirror: float, seed: int) -> RayTable | None:
        """Share ``rays_per_mirror * sum(pattern)`` rays among the mirrors (None for a dark pattern).

        Parameters
        ----------
        pattern : (M, N) ndarray
            DMD pattern in [0, 1] (already checked against the DMD).
        rays_per_mirror : float
            Rays for a mirror of value 1 (> 0).
        seed : int
            Seed of this step (>= 0).
        """
        if not (isinstance(rays_per_mirror, int | float) and rays_per_mirror > 0):
            raise ParameterError("rays_per_mirror", rays_per_mirror, "a number > 0")
        flat = np.asarray(pattern, dtype=np.float64).ravel()
        lit = np.flatnonzero(flat > 0)
        total = float(flat[lit].sum())
        n_rays = int(math.ceil(rays_per_mirror * total)) if lit.size else 0
        if n_rays == 0:
            return None
        rng = np.random.default_rng(seed)
        counts = allocate_rays(flat[lit], n_rays, float(rng.random()))
        keep = counts > 0
        lit, counts = lit[keep], counts[keep]
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        return RayTable(ray_mirror=np.repeat(np.arange(lit.size, dtype=np.uint32), counts),
                        lit=lit.astype(np.uint32), first=first.astype(np.uint32),
                        area_per_ray_mm2=self.mirror_area_mm2 * total / n_rays,
                        seed32=int(rng.integers(0, 2**32)))

    def starts(self, table: RayTable, t_start_s, t_span_s, wavelength_at) -> RayStarts:
        """The rays' start samples, in the Dr.Jit kernel being recorded.

        Parameters
        ----------
        table : RayTable
            From :meth:`allocate`.
        t_start_s, t_span_s : float or Float
            Step window (s); made opaque here when given as Python numbers.
        wavelength_at : callable
            Uniform sample in [0, 1) (Float) -> wavelength (nm, Float).
        """
        import drjit as dr
        import mitsuba as mi
        from drjit.llvm.ad import PCG32, Array2f, Float, UInt32, UInt64

        k = dr.arange(UInt32, table.ray_mirror.size)
        mirror = UInt32(table.ray_mirror)
        flat = dr.gather(UInt32, UInt32(table.lit), mirror)
        j = k - dr.gather(UInt32, UInt32(table.first), mirror)
        # Per-mirror random shift of the lattice: a PCG32 stream seeded by the mirror alone.
        rng = PCG32(dr.width(k))
        rng.seed(UInt64(dr.opaque(UInt32, table.seed32)), UInt64(flat))
        u = [Float((j * alpha + rng.next_uint32()) >> 8) * _TWO_POW_M24 for alpha in self._generators]
        dx, dy = dr.zeros(Float, dr.width(k)), dr.zeros(Float, dr.width(k))
        for (a, b), lo, hi in zip(self._fan, self._fan_cdf[:-1], self._fan_cdf[1:], strict=True):
            # the triangle (centre, a, b) by its share of the area; within it, the rescaled
            # first uniform as the square of the distance from the centre (uniform in area)
            chosen = u[0] >= float(lo) if hi >= self._fan_cdf[-1] else (u[0] >= float(lo)) & (u[0] < float(hi))
            radial = dr.sqrt(dr.maximum((u[0] - float(lo)) * float(1.0 / (hi - lo)), 0.0))
            dx = dr.select(chosen, radial * dr.fma(u[1], float(b[0] - a[0]), float(a[0])), dx)
            dy = dr.select(chosen, radial * dr.fma(u[1], float(b[1] - a[1]), float(a[1])), dy)
        xy = Array2f(dr.gather(Float, Float(self._centres[0]), flat) + dx,
                     dr.gather(Float, Float(self._centres[1]), flat) + dy)
        t_s = dr.fma(u[4], _opaque(t_span_s), _opaque(t_start_s))
        # Diffraction needs per-ray randomness independent of the 6-D lattice: the ray index
        # hashed with the step's seed (PCG32 streams seeded by consecutive indices are
        # correlated with each other and, through j, with the lattice).
        seed = dr.opaque(UInt32, table.seed32)
        # Kernels evaluate only the uniforms their model uses (the Airy offsets: the first two).
        diffraction = [mi.sample_tea_float32(k, seed ^ salt, 8) for salt in _DIFFRACTION_SALTS]
        return RayStarts(xy_mm=xy, pupil=Array2f(u[2], u[3]), t_s=t_s,
                         wavelength_nm=Float(wavelength_at(u[5])), diffraction=diffraction)


def _opaque(value):
    import drjit as dr
    from drjit.llvm.ad import Float

    return dr.opaque(Float, float(value)) if isinstance(value, int | float) else value


class RelayHits(NamedTuple):
    """Where :func:`relay_rays` lands its rays, and what they carry."""

    uv: object
    """Landing point on the sensor (Array2f, mm)."""
    direction: object
    """Unit start direction at the DMD, towards lens 1 (Array3f)."""
    throughput: object
    """``A_s cos^4(theta)``: the projected solid angle each ray stands for (Float, sr)."""
    valid: object
    """False where an aperture clipped the ray or the point is a neighbour's (Bool)."""
    slope_area: float
    """``A_s``, the area of the slope disc: no ray's throughput exceeds it (sr)."""


def relay_rays(tracer, angle_at, starts: RayStarts, diffraction=None):
    """Trace the rays of ``starts`` through the relay to the sensor.

    Parameters
    ----------
    tracer : RelayTracer
        Offers ``trace_from_dmd`` and ``source_slopes`` (the forward part of the tracer
        contract, docs/architecture.md).
    angle_at : callable
        Galvo drive, time (s) -> angle (rad), on Dr.Jit arrays.
    starts : RayStarts
    diffraction : AiryOffsets or WavefrontOffsets, optional
        Where each ray lands with diffraction (:mod:`optics_sim.render.psf_offsets`);
        None: the geometric landing point.

    Returns
    -------
    RelayHits
    """
    import drjit as dr
    from drjit.llvm.ad import Array3f, Float

    angle = Float(angle_at(starts.t_s))
    uv, _, valid = tracer.trace_from_dmd(starts.xy_mm, starts.pupil, starts.wavelength_nm, angle, aim="paraxial")
    if diffraction is not None:
        uv = diffraction.land(tracer, starts, angle, uv)
    # Same call as inside trace_from_dmd, so the kernel computes the slopes once.
    ax, ay, disc_area = tracer.source_slopes(starts.xy_mm, starts.pupil, angle)
    cos2 = 1.0 / (1.0 + ax * ax + ay * ay)
    direction = dr.normalize(Array3f(ax, ay, 1.0))
    return RelayHits(uv, direction, float(disc_area) * cos2 * cos2, valid, float(disc_area))


FIXED_POINT_BITS = 40
"""Fraction bits of the splat's sums: a ray's value in units of the full scale, times
``2**40`` and rounded, is added as a 64-bit integer (a pixel holds ``2**23`` rays at
the full scale)."""

_HEADROOM = 2.0
"""A ray may carry at most this many times the full scale (rounding and a loose bound)."""


def splat(uv, value, active, shape: tuple[int, int], pitch_mm: float, offset_mm: tuple[float, float], *,
          full_scale: float, second_moment: bool = False):
    """Add ``value`` at sensor points ``uv`` (mm) into a ``rows x cols`` image.

    Pixel ``(row, col)`` covers ``u`` in ``offset_u + (col - cols/2 + [0, 1]) * pitch`` and
    ``v`` in ``offset_v + (rows/2 - row - [1, 0]) * pitch`` (the sensor-frame grid of
    docs/architecture.md): the pixel that contains the point (a box filter). The sums run
    in fixed point, in the kernel that traces the rays: each ray adds its value in units
    of ``full_scale`` times ``2**FIXED_POINT_BITS``, rounded, to a 64-bit integer. Integer
    sums do not depend on the order of the parallel adds, so a rerun with the same seed
    gives the same image bit for bit, which float32 atomic adds do not (they differed by
    3e-8 of 0.5 between runs, and an INR fit carried that to 3 % of its held-out error),
    and no ray's landing point is kept in memory (105 M rays for an open 714 x 574 DMD).
    Each ray is rounded to ``2**-40`` of the full scale.

    With ``second_moment``, also each pixel's sum of ``value**2``: the Monte-Carlo
    variance of the pixel's sum for independent rays (the rays' stratification lowers it
    little: the noise falls as ``1 / sqrt(rays)``, docs/benchmarks.md).

    Parameters
    ----------
    full_scale : float
        The most a ray can carry, in the units of ``value`` (> 0): the engines' bound,
        e.g. the slope disc's area for a throughput. A ray above twice this, or not a
        number, is an error (RuntimeError), not a clipped sum.

    Returns
    -------
    (rows * cols,) float32 ndarray
        The image, row-major; with ``second_moment`` a pair ``(image, sum of squares)``,
        the second float64.
    """
    import drjit as dr
    from drjit.llvm.ad import Float64, UInt32, UInt64

    if not (isinstance(full_scale, int | float) and math.isfinite(full_scale) and full_scale > 0):
        raise ParameterError("full_scale", full_scale, "a finite number > 0")
    rows, cols = shape
    du, dv = (float(o) for o in offset_mm)
    x = (uv.x - du) * (1.0 / pitch_mm) + 0.5 * cols
    y = 0.5 * rows - (uv.y - dv) * (1.0 / pitch_mm)
    hit = active & (x >= 0) & (x < cols) & (y >= 0) & (y < rows)
    # the full scale changes from step to step: opaque, so that one kernel serves every step
    relative = Float64(value) * dr.opaque(Float64, 1.0 / full_scale)
    in_range = (relative >= 0.0) & (relative <= _HEADROOM)
    index = UInt32(y) * cols + UInt32(x)
    one = float(1 << FIXED_POINT_BITS)
    total = dr.zeros(UInt64, rows * cols)
    dr.scatter_add(total, UInt64(dr.fma(relative, one, 0.5)), index, hit & in_range)
    targets = [total]
    if second_moment:
        squares = dr.zeros(UInt64, rows * cols)
        dr.scatter_add(squares, UInt64(dr.fma(relative * relative, one, 0.5)), index, hit & in_range)
        targets.append(squares)
    outside = dr.zeros(UInt32, 1)
    dr.scatter_add(outside, UInt32(1), UInt32(0), hit & ~in_range)
    dr.eval(*targets, outside)
    if (bad := int(outside[0])) > 0:
        raise RuntimeError(f"{bad} rays carried more than {_HEADROOM} x the splat's full scale {full_scale:.6g} "
                           "or not a number: the engine's bound on a ray's value is wrong")
    sums = [np.asarray(t).astype(np.float64) * (full_scale / one) for t in targets]
    image = sums[0].astype(np.float32)
    return image if not second_moment else (image, sums[1] * full_scale)
