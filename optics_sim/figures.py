"""Figures of a run (matplotlib, headless); computing happens elsewhere."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .io import atomic_path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def comparison_figure(
    path: str | Path, truth: np.ndarray, estimate: np.ndarray, psnr_per_frame, *, n_frames: int = 7, title: str = ""
) -> Path:
    """Ground truth, reconstruction and absolute error at evenly spaced frames (as the paper's Fig. 4)."""
    plt = _pyplot()
    T = truth.shape[0]
    picks = np.unique(np.linspace(0, T - 1, min(n_frames, T)).round().astype(int))
    fig, axes = plt.subplots(3, len(picks), figsize=(1.9 * len(picks), 6.0), squeeze=False)
    for col, k in enumerate(picks):
        rows = (truth[k], np.clip(estimate[k], 0, 1), np.abs(estimate[k] - truth[k]))
        for row, (img, vmax) in enumerate(zip(rows, (1.0, 1.0, 0.25), strict=True)):
            ax = axes[row, col]
            ax.imshow(img, cmap="gray" if row < 2 else "magma", vmin=0, vmax=vmax)
            ax.set_xticks([])
            ax.set_yticks([])
        axes[0, col].set_title(f"frame {k + 1}", fontsize=9)
        axes[1, col].set_xlabel(f"{psnr_per_frame[k]:.2f} dB", fontsize=9)
    for row, label in enumerate(("truth", "reconstruction", "|error|")):
        axes[row, 0].set_ylabel(label, fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".") or "png")
    plt.close(fig)
    return Path(path)


def image_figure(
    path: str | Path,
    image: np.ndarray,
    *,
    title: str = "",
    cmap: str = "gray",
    colorbar: bool = False,
    axes: tuple[str, str] | None = None,
    colorbar_label: str = "",
) -> Path:
    """One image with a title (a measurement, a mask's coverage map, a raw frame).

    ``axes``: labels of the (x, y) axes, drawn with pixel ticks; None: no axes.
    """
    plt = _pyplot()
    h, w = image.shape
    fig, ax = plt.subplots(figsize=(min(10.0, 2.0 + 6.0 * w / max(h, w)), min(8.0, 1.0 + 6.0 * h / max(h, w))))
    im = ax.imshow(image, cmap=cmap, interpolation="nearest")
    ax.set_title(title, fontsize=10)
    if axes is None:
        ax.set_xticks([])
        ax.set_yticks([])
    else:
        ax.set_xlabel(axes[0], fontsize=9)
        ax.set_ylabel(axes[1], fontsize=9)
    if colorbar:
        fig.colorbar(im, ax=ax, fraction=0.046, label=colorbar_label)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".") or "png")
    plt.close(fig)
    return Path(path)


def _mosaic(tiles: list[np.ndarray], columns: int) -> tuple[np.ndarray, int]:
    """``tiles`` in rows of ``columns``, each normalised to its peak, one NaN pixel apart; and
    the side of a cell (the largest tile's, plus the gap)."""
    cell = max(max(t.shape) for t in tiles) + 1
    mosaic = np.full((-(-len(tiles) // columns) * cell, columns * cell), np.nan)
    for k, tile in enumerate(tiles):
        i, j = divmod(k, columns)
        mosaic[i * cell: i * cell + tile.shape[0], j * cell: j * cell + tile.shape[1]] = (
            tile / max(float(tile.max()), 1e-30))
    return mosaic, cell


def _kernel_mosaic(ax, kernels: np.ndarray, errors: dict) -> None:
    """The measured kernels (G_rows, G_cols, k, k) as a mosaic in their regions' places, each normalised."""
    grid, side = kernels.shape[:2], kernels.shape[-1]
    ax.imshow(_mosaic(list(kernels.reshape(-1, side, side)), grid[1])[0], cmap="magma", vmin=0, vmax=1)
    ax.set_xticks([])
    ax.set_yticks([])
    chosen = errors.get(f"kernels_{grid[0]}x{grid[1]}")
    held_out = (f"\nheld-out dot error {errors['gaussian']:.1%} (Gaussian), {chosen:.1%} (these)"
                if chosen is not None and "gaussian" in errors else "")
    ax.set_title(f"measured kernels ({grid[0]} x {grid[1]} regions, {side} px, each normalised){held_out}",
                 fontsize=9)


def calibration_figure(path: str | Path, summary: dict, arrays: dict) -> Path:
    """A lab calibration's report: dot residuals, fitted distortion, flat field, PSFs across the field,
    the measured kernels where the calibration kept them and, with a mask frame, the operator's
    residual on it.

    ``summary`` and ``arrays`` as :func:`optics_sim.lab.report.calibration_report` returns them.
    """
    plt = _pyplot()
    mask_frame, kernels = arrays.get("mask_frame_residual"), arrays.get("psf_kernels")
    wide = mask_frame is not None or kernels is not None
    fig, axes = plt.subplots(2, 3 if wide else 2, figsize=(15 if wide else 10, 8.6))
    rows, cols = arrays["gain"].shape
    dots, residual, distortion = arrays["dots_sensor"], arrays["residual"], arrays["distortion"]
    for ax, vectors, what in ((axes[0, 0], residual, "dot residual (measured - model)"),
                              (axes[0, 1], distortion, f"fitted distortion ({summary['distortion_model']})")):
        longest = float(np.max(np.linalg.norm(vectors, axis=1), initial=0.0))
        scale = 0.08 * max(rows, cols) / longest if longest > 0 else 1.0
        ax.quiver(dots[:, 1], dots[:, 0], vectors[:, 1] * scale, vectors[:, 0] * scale, angles="xy",
                  scale_units="xy", scale=1, width=0.004)
        ax.set_xlim(0, cols)
        ax.set_ylim(rows, 0)
        ax.set_aspect("equal")
        ax.set_xlabel("sensor column (px)")
        ax.set_ylabel("sensor row (px)")
        ax.set_title(f"{what}\nlongest {longest:.3f} px, arrows x{scale:.0f}", fontsize=9)
    im = axes[1, 0].imshow(arrays["gain"], cmap="viridis")
    fig.colorbar(im, ax=axes[1, 0], label="relative response")
    axes[1, 0].set_title("flat field (open DMD / geometric model)", fontsize=9)
    axes[1, 0].set_xlabel("sensor column (px)")
    axes[1, 0].set_ylabel("sensor row (px)")
    crops = arrays["psf"]
    n = int(round(len(crops) ** 0.5))
    mosaic, cell = _mosaic(crops, n)
    axes[1, 1].imshow(mosaic, cmap="magma", vmin=0, vmax=1)
    for k, value in enumerate(np.ravel(summary["psf_sigma_field_px"])):
        i, j = divmod(k, n)
        axes[1, 1].text(j * cell + 1, i * cell + 2, f"{value:.2f} px", color="w", fontsize=7)
    axes[1, 1].set_xticks([])
    axes[1, 1].set_yticks([])
    axes[1, 1].set_title(f"dot images across the field (frame 0, {n} x {n}, each normalised)\n"
                         f"calibrated blur sigma per region (median {summary['psf_sigma_px']:.2f} px)",
                         fontsize=9)
    if wide:
        axes[0, 2].axis("off")
        axes[1, 2].axis("off")
    if kernels is not None:
        _kernel_mosaic(axes[1, 2], kernels, summary.get("psf_errors") or {})
    if mask_frame is not None:
        axes[0, 2].axis("on")
        limit = float(np.nanpercentile(np.abs(mask_frame), 99)) or 1.0
        im = axes[0, 2].imshow(mask_frame, cmap="coolwarm", vmin=-limit, vmax=limit)
        fig.colorbar(im, ax=axes[0, 2], label="of the model's peak")
        axes[0, 2].set_title(f"mask frame: measured - model (lit pixels)\noperator's own error "
                             f"{arrays['mask_frame_error']:.2%} of the signal", fontsize=9)
        axes[0, 2].set_xlabel("sensor column (px)")
        axes[0, 2].set_ylabel("sensor row (px)")
    fig.suptitle(f"calibration: {summary['magnification_px']:.4f} px per DMD pixel, rotation "
                 f"{summary['rotation_deg']:.3f} deg, sweep {summary['shear_px_per_frame'][1]:.4f} px/frame, "
                 f"residual {summary['residual_px']:.3f} px RMS ({summary['dots']} dots)", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return Path(path)
