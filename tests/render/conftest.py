"""Shared helpers of the render tests: small benches, a stand-in relay, drives."""

from __future__ import annotations

import numpy as np
import pytest
from benches import standalone_bench

import optics_sim  # noqa: F401  (libLLVM before drjit)
from optics_sim.optics.dmd import DMDConfig
from optics_sim.radiometry import LEDConfig
from optics_sim.render.config import RenderConfig

pytest.importorskip("mitsuba")


def small_bench(*, rows=8, cols=8, layout="square", fill=1.0, roi=(16, 22), offset=(0.0, 0.0), ideal=True):
    """A bench with a small DMD pattern region and ROI."""
    dmd = DMDConfig(rows=rows, cols=cols, layout=layout, fill_factor=fill)
    return standalone_bench(ideal=ideal, dmd=dmd, roi_rows=roi[0], roi_cols=roi[1], roi_offset_mm=offset)


MITSUBA_ENGINES = ("mitsuba", "mitsuba_forward")


def render_cfg(**kw):
    """Render options for tests: unit LED radiance, no diffraction, the backward engine unless named.

    ``budget`` sets the engine's own budget (``spp`` or ``rays_per_mirror``).
    """
    kw.setdefault("diffraction", False)
    kw.setdefault("engine", "mitsuba")
    key = "spp" if kw["engine"] == "mitsuba" else "rays_per_mirror"
    budget = kw.pop("budget", None)
    if budget is not None:
        kw[key] = budget
    kw.setdefault(key, 16 if key == "spp" else 64)
    kw.setdefault("led", LEDConfig(radiance_w_per_mm2_sr=1.0))
    return RenderConfig(**kw)


def constant_drive(angle_rad: float):
    """A galvo drive that holds ``angle_rad`` (works on numpy and Dr.Jit arrays)."""
    return lambda t: t * 0.0 + float(angle_rad)


def staircase_drive(period_s: float, step_rad: float):
    """Galvo angle ``floor(t / period) * step``: the discrete shear of eq. 1."""

    def angle_at(t):
        if type(t).__module__.startswith("drjit"):
            import drjit as dr

            return dr.floor(t * (1.0 / period_s)) * float(step_rad)
        return np.floor(np.asarray(t) / period_s) * step_rad

    return angle_at


def centroids(image: np.ndarray, labels: np.ndarray, pitch_mm: float, offset=(0.0, 0.0)) -> np.ndarray:
    """Irradiance centroids ``(u, v)`` in mm of each labelled blob (labels 1..n)."""
    from scipy import ndimage

    rows, cols = image.shape
    j = np.arange(cols)
    i = np.arange(rows)
    u = (j - (cols - 1) / 2) * pitch_mm + offset[0]
    v = ((rows - 1) / 2 - i) * pitch_mm + offset[1]
    uu, vv = np.meshgrid(u, v)
    index = np.arange(1, labels.max() + 1)
    w = ndimage.sum(image, labels, index)
    return np.stack([ndimage.sum(image * uu, labels, index) / w, ndimage.sum(image * vv, labels, index) / w], 1)


