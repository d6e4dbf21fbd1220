"""Where a traced ray lands once diffraction is added: the two models of ``render.diffraction_psf``.

- ``'airy'`` (:class:`AiryOffsets`): the geometric landing point moves by a sample of
  the aberration-free Airy pattern of the working NA at the ray's wavelength. The image
  is the geometric one (which holds the aberrations) convolved with diffraction, the
  usual approximation; against the wavefront PSF its encircled energy is off by 3.6 to
  5.8 % in the mean over radii of 1 to 4 pixels, 13 % at worst (docs/optics.md).
- ``'wavefront'`` (:class:`WavefrontOffsets`): the ray lands at its chief ray's landing
  point (traced at the ray's own field, wavelength and galvo angle) moved by a sample of
  the wavefront PSF (:func:`optics_sim.optics.diffraction.wavefront_psf_grid`), which
  holds aberrations and diffraction together. The relay is coaxial, so the PSFs are
  traced at field heights along +x and turned to each ray's azimuth; between heights
  and wavelengths they are interpolated stochastically (each ray takes one of the two
  neighbouring nodes with the node's linear weight, so the image holds the linear
  interpolation of the PSFs). The ray's own trace keeps its vignetting (the PSFs are
  normalised). The PSF's shape is that at the galvo's rest angle; the chief ray follows
  the sweep.

Both draw their uniforms from ``RayStarts.diffraction`` (hashed from the ray's index).
"""

from __future__ import annotations

import math

import numpy as np

from .mirror_sampling import interp_table


class AiryOffsets:
    """Displacements of landing points by samples of the incoherent Airy PSF (Dr.Jit).

    Parameters
    ----------
    na : float
        Image-side working NA of the relay.
    na_u : float, optional
        The NA along the first sensor coordinate (the sweep), where the pupil is an
        ellipse (a galvo mirror that is the stop, :attr:`~optics_sim.optics.tracer.RelayTracer.working_na_sweep`):
        the Airy pattern of an elliptical pupil is the round one stretched by
        ``na / na_u`` along it. None: ``na``.

    Notes
    -----
    Calling it with two uniforms ``(u_r, u_phi)`` and the rays' wavelengths (nm) returns
    the offsets ``(du, dv)`` in mm: the radius from the inverse encircled energy
    (:func:`optics_sim.optics.diffraction.airy_radius_mm`), the angle ``2 pi u_phi``.
    """

    def __init__(self, na: float, na_u: float | None = None):
        from drjit.llvm.ad import Float

        from ..optics.diffraction import airy_radius_table

        self.na = float(na)
        self.stretch_u = 1.0 if na_u is None else self.na / float(na_u)
        values, self.u_max = airy_radius_table()
        self._table = Float(values.astype(np.float32))

    def __call__(self, u, wavelength_nm):
        import drjit as dr

        inner = interp_table(self._table, u.x * (1.0 / self.u_max))
        x = dr.select(u.x <= self.u_max, inner, 2.0 / (math.pi * dr.maximum(1.0 - u.x, 1e-7)))
        r = x * wavelength_nm * (1e-6 / (2.0 * math.pi * self.na))
        s, c = dr.sincos(2.0 * math.pi * u.y)
        return (r * c if self.stretch_u == 1.0 else r * c * self.stretch_u), r * s

    def land(self, tracer, starts, angle, uv):
        """The geometric landing points ``uv`` (Array2f, mm) moved by an Airy sample each."""
        from drjit.llvm.ad import Array2f

        du, dv = self(Array2f(starts.diffraction[0], starts.diffraction[1]), starts.wavelength_nm)
        return type(uv)(uv.x + du, uv.y + dv)


class WavefrontOffsets:
    """Landing points from the chief ray and a sample of the wavefront PSF at the ray's field height (Dr.Jit).

    Parameters
    ----------
    grid : WavefrontPSFGrid
        From :func:`optics_sim.optics.diffraction.wavefront_psf_grid`.
    """

    def __init__(self, grid):
        from drjit.llvm.ad import Float

        self.grid = grid
        n_wl, n_h, n, _ = grid.psf.shape
        cdf = np.cumsum(grid.psf.reshape(n_wl * n_h, n * n), axis=1)
        self._cdf = Float((cdf / cdf[:, -1:]).ravel().astype(np.float32))
        self._cells = n

    @staticmethod
    def _node(value, nodes: np.ndarray, u):
        """One of the two nodes around ``value`` (UInt32), each with its linear weight (``u`` uniform)."""
        import drjit as dr
        from drjit.llvm.ad import Float, UInt32

        last = nodes.size - 1
        if last == 0:
            return dr.zeros(UInt32, dr.width(value))
        x = dr.clip((value - float(nodes[0])) * (1.0 / float(nodes[1] - nodes[0])), 0.0, float(last))
        i = dr.minimum(UInt32(x), last - 1)
        return dr.select(u < x - Float(i), i + 1, i)

    def offsets(self, u, xy_mm, wavelength_nm):
        """Offsets ``(du, dv)`` (mm) from the chief ray's landing point: five uniforms ``u`` (Floats) per
        ray, its DMD point ``xy_mm`` (Array2f) and wavelength (nm)."""
        import drjit as dr
        from drjit.llvm.ad import Float, UInt32

        g, n = self.grid, self._cells
        height = dr.sqrt(xy_mm.x * xy_mm.x + xy_mm.y * xy_mm.y)
        k = self._node(height, g.heights_mm, u[0])
        wl = self._node(wavelength_nm, g.wavelengths_nm, u[1])
        base = (wl * g.heights_mm.size + k) * (n * n)
        cdf = self._cdf
        cell = dr.binary_search(0, n * n - 1, lambda i: dr.gather(Float, cdf, base + i) <= u[2])
        row, col = cell // UInt32(n), cell % UInt32(n)
        half = 0.5 * n * g.cell_mm
        du, dv = (Float(col) + u[3]) * g.cell_mm - half, half - (Float(row) + u[4]) * g.cell_mm
        # Turn the PSF of (h, 0) to the ray's azimuth.
        safe = dr.maximum(height, 1e-12)
        c = dr.select(height > 0, xy_mm.x / safe, 1.0)
        s = dr.select(height > 0, xy_mm.y / safe, 0.0)
        return c * du - s * dv, s * du + c * dv

    def land(self, tracer, starts, angle, uv):
        """The chief ray's landing point for each ray's DMD point, wavelength and galvo angle, moved by a
        PSF sample; ``uv`` (the ray's own landing point) is not used."""
        from drjit.llvm.ad import Array2f, Float

        centre = Array2f(Float(0.5), Float(0.5))
        chief, _, _ = tracer.trace_from_dmd(starts.xy_mm, centre, starts.wavelength_nm, angle, aim="stop")
        du, dv = self.offsets(starts.diffraction, starts.xy_mm, starts.wavelength_nm)
        return type(uv)(chief.x + du, chief.y + dv)


def diffraction_offsets(kind: str | None, tracer):
    """The landing model ``kind`` (``'airy'``, ``'wavefront'``; None: none) for ``tracer``'s relay.

    An ideal relay has no aberrations, so its wavefront PSF is the Airy pattern and its
    rays land where their chief ray does: ``'wavefront'`` is ``'airy'`` there.
    """
    if kind is None:
        return None
    if kind == "wavefront" and not getattr(tracer, "ideal", True):
        from ..optics.diffraction import wavefront_psf_grid

        return WavefrontOffsets(wavefront_psf_grid(tracer))
    return AiryOffsets(tracer.working_na, getattr(tracer, "working_na_sweep", None))
