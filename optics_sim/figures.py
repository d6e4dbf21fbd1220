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
