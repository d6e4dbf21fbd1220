"""Matplotlib figures for the relay analyses; every function takes computed data only."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..io import atomic_path  # noqa: E402


def save(fig, path: str | Path) -> Path:
    """Write ``fig`` as PNG atomically and close it."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return Path(path)


def plot_spots(spots: dict, *, pixel_um: float | None = None):
    """Spot diagrams side by side, rays coloured by wavelength.

    Parameters
    ----------
    spots : dict
        Name -> :class:`optics_sim.optics.analysis.Spot`.
    pixel_um : float, optional
        Draw a sensor pixel of this size for scale.
    """
    fig, axes = plt.subplots(1, len(spots), figsize=(3.4 * len(spots), 3.4), squeeze=False)
    for ax, (name, s) in zip(axes[0], spots.items(), strict=True):
        cu, cv = s.centroid_mm
        sc = ax.scatter((s.u_mm - cu) * 1e3, (s.v_mm - cv) * 1e3, s=1.5, c=s.wavelength_nm,
                        cmap="viridis")
        if pixel_um:
            h = pixel_um / 2
            ax.plot([-h, h, h, -h, -h], [-h, -h, h, h, -h], "r-", lw=0.8, label="pixel")
        ax.set_title(f"{name}: DMD ({s.field_mm[0]:.2f}, {s.field_mm[1]:.2f}) mm\n"
                     f"RMS {s.rms_radius_um:.2f} um", fontsize=9)
        ax.set_xlabel("u - centroid (um)")
        ax.set_aspect("equal")
    axes[0][0].set_ylabel("v - centroid (um)")
    fig.colorbar(sc, ax=axes[0].tolist(), label="wavelength (nm)", shrink=0.8)
    return fig


def plot_curve(x, y, *, xlabel: str, ylabel: str, title: str = ""):
    """A single line plot (distortion, RMS spot against field, ...)."""
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    ax.plot(x, y, "o-", ms=3)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    return fig


def plot_field_map(coords_mm, values, *, label: str, title: str = ""):
    """A square field map (rows from +v down to -v), e.g. relative illumination."""
    fig, ax = plt.subplots(figsize=(4.2, 3.6))
    ext = [coords_mm[0], coords_mm[-1], coords_mm[0], coords_mm[-1]]
    im = ax.imshow(values, extent=ext, origin="upper", cmap="magma")
    ax.set_xlabel("u (mm)")
    ax.set_ylabel("v (mm)")
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, label=label)
    return fig


def plot_kernels(kernels: dict):
    """PSF kernels side by side (log scale), keyed by a label such as the wavelength."""
    fig, axes = plt.subplots(1, len(kernels), figsize=(3.0 * len(kernels), 3.0), squeeze=False)
    for ax, (name, k) in zip(axes[0], kernels.items(), strict=True):
        ax.imshow(np.log10(np.maximum(k, 1e-6)), cmap="inferno", vmin=-6, vmax=0)
        ax.set_title(f"{name}: centre {k[k.shape[0] // 2, k.shape[1] // 2]:.3f}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    return fig
