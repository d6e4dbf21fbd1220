"""Figures of a study folder: metrics against each varied parameter, and heat maps of axis pairs.

The aggregation (:func:`line_series`, :func:`heatmap_grid`) is separate from the
drawing, so that what a figure shows can be tested without looking at pixels. Each
line is one (reconstruction method, coded aperture) pair; its points are the mean
over every other coordinate of the grid (scenes, noise repeats, the other axes) with
a band of one standard deviation (or min to max).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from physics._validate import ParameterError, check_choice

from .. import io
from .results import consolidate, read_parts

GROUP_KEYS = ("recon.method", "mask.kind")
LABELS = {"psnr_db": "PSNR (dB)", "ssim": "SSIM"}


@dataclass(frozen=True)
class Series:
    """One line of a figure.

    Attributes
    ----------
    label : str
        ``method / mask``.
    x : tuple
        Axis values, in the study's order (only those with results).
    mean, low, high : (n,) ndarray
        Mean of the metric and the band around it.
    count : (n,) ndarray of int
        Rows behind each value.
    """

    label: str
    x: tuple
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    count: np.ndarray


def _hashable(value):
    return tuple(_hashable(v) for v in value) if isinstance(value, (list, tuple)) else value


def _group(row: dict) -> str:
    """A line's label: method / mask, the method's options where the study lists it with several."""
    method, mask = (str(row.get(k)) for k in GROUP_KEYS)
    options = row.get("grid.recon.options")
    return f"{method} {options} / {mask}" if options else f"{method} / {mask}"


def _ok_rows(rows, metric: str) -> list[dict]:
    return [r for r in rows if r.get("status") == "ok" and isinstance(r.get(metric), (int, float))]


def line_series(rows: list[dict], axis: str, values, metric: str, *, spread: str = "std") -> list[Series]:
    """Mean and spread of ``metric`` against ``axis``, one series per (method, mask).

    Parameters
    ----------
    rows : list of dict
        Result rows (failed rows are left out, and so is a value with fewer rows than the
        series' others: its mean would be over other scenes or seeds).
    axis : str
        The axis name (its rows carry it as ``grid.<axis>``).
    values : sequence
        The axis values in plotting order.
    metric : str
        Result column, e.g. ``psnr_db``.
    spread : {'std', 'minmax'}
    """
    check_choice("plot.spread", spread, ("std", "minmax"))
    column = f"grid.{axis}"
    by_group: dict[str, dict] = {}
    for row in _ok_rows(rows, metric):
        if column in row:
            by_group.setdefault(_group(row), {}).setdefault(_hashable(row[column]), []).append(float(row[metric]))
    out = []
    for label in sorted(by_group):
        samples = by_group[label]
        # a grid gives every value the same number of points; a mean short of some (failed or
        # not run) is of other scenes or seeds than its neighbours', and drew a false step
        full = max(len(v) for v in samples.values())
        xs = tuple(v for v in map(_hashable, values) if len(samples.get(v, ())) == full)
        data = [np.asarray(samples[v]) for v in xs]
        mean = np.array([d.mean() for d in data])
        if spread == "std":  # the sample's (n - 1): with 2-3 repeats the population's was 18-30 % narrower
            std = np.array([d.std(ddof=1) if d.size > 1 else 0.0 for d in data])
            low, high = mean - std, mean + std
        else:
            low, high = np.array([d.min() for d in data]), np.array([d.max() for d in data])
        out.append(Series(label, xs, mean, low, high, np.array([d.size for d in data])))
    return out


def heatmap_grid(rows: list[dict], x_axis: str, x_values, y_axis: str, y_values, metric: str
                 ) -> dict[str, np.ndarray]:
    """Mean of ``metric`` over each (y value, x value) cell, one ``(len(y), len(x))`` array per (method, mask).

    Cells without results, or with fewer than the others (a point failed or not run), are NaN.
    """
    xs, ys = [_hashable(v) for v in x_values], [_hashable(v) for v in y_values]
    sums: dict[str, np.ndarray] = {}
    counts: dict[str, np.ndarray] = {}
    for row in _ok_rows(rows, metric):
        try:
            i = ys.index(_hashable(row[f"grid.{y_axis}"]))
            j = xs.index(_hashable(row[f"grid.{x_axis}"]))
        except (KeyError, ValueError):
            continue
        label = _group(row)
        sums.setdefault(label, np.zeros((len(ys), len(xs))))[i, j] += float(row[metric])
        counts.setdefault(label, np.zeros((len(ys), len(xs))))[i, j] += 1
    with np.errstate(invalid="ignore", divide="ignore"):  # a cell short of points: NaN, as in line_series
        return {label: np.where(counts[label] == counts[label].max(), sums[label] / counts[label], np.nan)
                for label in sorted(sums)}


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _tick(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(list(value)) if isinstance(value, tuple) else str(value)


def _save(fig, stem: Path, formats) -> list[Path]:
    written = []
    for fmt in formats:
        path = stem.with_suffix(f".{fmt}")
        with io.atomic_path(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=150, bbox_inches="tight")
        written.append(path)
    return written


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _line_figure(rows, axis: dict, plot: dict, others: list[str], stem: Path, missing: str) -> list[Path]:
    import matplotlib.pyplot as plt

    name, values = axis["keys"][0], axis["values"]
    metrics = plot["metrics"]
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.8 * len(metrics), 3.6), squeeze=False)
    numeric = _numeric(values)
    if numeric:  # a line joins its points in the order of x, whatever the file's order
        values = sorted(values)
    order = [_hashable(v) for v in values]

    def positions(series: Series) -> np.ndarray:
        return np.array(series.x if numeric else [order.index(v) for v in series.x], float)

    # the floor: a still photograph of the scene (its time mean), the same for every method
    still = [{**r, **dict.fromkeys(GROUP_KEYS, ""), "grid.recon.options": None} for r in rows]
    for ax, metric in zip(axes[0], metrics, strict=True):
        for series in line_series(rows, name, values, metric, spread=plot["spread"]):
            ax.plot(positions(series), series.mean, "o-", ms=3.5, label=series.label)
            ax.fill_between(positions(series), series.low, series.high, alpha=0.2)
        for series in line_series(still, name, values, f"metrics.still.{metric}"):
            ax.plot(positions(series), series.mean, "--", color="0.45", lw=1.2,
                    label="a still of the scene (its time mean)")
        if numeric and axis.get("log"):
            ax.set_xscale("log")
        if not numeric:
            ax.set_xticks(range(len(values)), [_tick(v) for v in order], rotation=30, ha="right")
        ax.set_xlabel(" = ".join(axis["keys"]))
        ax.set_ylabel(LABELS.get(metric, metric))
        ax.grid(alpha=0.3)
    over = ", ".join(["scenes", "seeds", *others])
    band = "1 std" if plot["spread"] == "std" else "min to max"
    fig.suptitle(f"{name}: mean and {band} over {over}{missing}", fontsize=10)
    axes[0][0].legend(fontsize=8)
    written = _save(fig, stem, plot["formats"])
    plt.close(fig)
    return written


def _heatmap_figure(rows, x_axis: dict, y_axis: dict, metric: str, formats, stem: Path, missing: str
                    ) -> list[Path]:
    import matplotlib.pyplot as plt

    grids = heatmap_grid(rows, x_axis["keys"][0], x_axis["values"], y_axis["keys"][0], y_axis["values"], metric)
    if not grids:
        return []
    fig, axes = plt.subplots(1, len(grids), figsize=(4.2 * len(grids), 3.6), squeeze=False)
    finite = np.concatenate([g[np.isfinite(g)] for g in grids.values()])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    for ax, (label, grid) in zip(axes[0], grids.items(), strict=True):
        image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis", vmin=vmin, vmax=vmax)
        ax.set_xticks(range(len(x_axis["values"])), [_tick(_hashable(v)) for v in x_axis["values"]],
                      rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(y_axis["values"])), [_tick(_hashable(v)) for v in y_axis["values"]], fontsize=7)
        ax.set_xlabel(x_axis["keys"][0])
        ax.set_title(label, fontsize=9)
    axes[0][0].set_ylabel(y_axis["keys"][0])
    fig.suptitle(f"{LABELS.get(metric, metric)}: mean over scenes, seeds and other axes{missing}", fontsize=10)
    fig.colorbar(image, ax=axes[0].tolist(), label=LABELS.get(metric, metric))
    written = _save(fig, stem, formats)
    plt.close(fig)
    return written


def plot_study(out_dir: str | Path) -> list[Path]:
    """Draw a study folder's figures into ``out_dir/plots`` and return the files written.

    One figure per plotted axis (one panel per metric, one line per method and mask,
    mean and spread over everything else) and one heat map per listed axis pair and
    metric, in each of the study's formats. Only rows of the current plan count.
    """
    import matplotlib

    matplotlib.use("Agg")
    out_dir = Path(out_dir)
    plan_path = out_dir / "study.json"
    if not plan_path.is_file():
        raise ParameterError("out_dir", str(out_dir), "a study folder (with study.json) that optics-sim study wrote")
    try:
        plan = json.loads(plan_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        plan = None
    if not isinstance(plan, dict) or not {"points", "axes", "plot"} <= set(plan):
        raise ParameterError("study.json", str(plan_path), "the plan that optics-sim study wrote (this one is "
                             "damaged: run the study again to rewrite it)")
    consolidate(out_dir)
    keys = {p["key"] for p in plan["points"]}
    rows = [r for k, r in read_parts(out_dir).items() if k in keys]
    axes = {a["keys"][0]: a for a in plan["axes"]}
    plot = plan["plot"]
    if not axes:
        raise ParameterError("out_dir", str(out_dir), "a study with at least one axis to plot against")
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        raise ParameterError("out_dir", str(out_dir), f"a study with a finished point to plot: none of its "
                             f"{len(plan['points'])} has finished without an error yet")
    numeric = sorted({k for r in ok for k, v in r.items() if isinstance(v, (int, float)) and not isinstance(v, bool)})
    failed, unfinished = len(rows) - len(ok), len(keys) - len(rows)
    missing = "".join(f"\n{n} of {len(keys)} points {what}: not drawn, nor the means they belong to"
                      for n, what in ((failed, "failed"), (unfinished, "not run yet")) if n)
    for metric in plot["metrics"]:
        check_choice("plot.metrics", metric, numeric)
    # drawn beside, then put in place whole: no figure of an earlier plan or [plot] table stays
    tmp = Path(tempfile.mkdtemp(prefix=".plots.partial-", dir=out_dir))
    try:
        written = []
        for name in plot["x"]:
            others = [a for a in axes if a != name]
            written += _line_figure(ok, axes[name], plot, others, tmp / _safe(f"vs_{name}"), missing)
        for x_name, y_name in plot["heatmaps"]:
            for metric in plot["metrics"]:
                stem = tmp / _safe(f"heatmap_{metric}_{x_name}_{y_name}")
                written += _heatmap_figure(ok, axes[x_name], axes[y_name], metric, plot["formats"], stem, missing)
        shutil.rmtree(out_dir / "plots", ignore_errors=True)
        os.replace(tmp, out_dir / "plots")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [out_dir / "plots" / path.relative_to(tmp) for path in written]
