"""The rows of a study's results table: one per point, from its configuration and metrics."""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import socket
import time
import traceback
from pathlib import Path
from typing import Any

from .. import cache
from ..cache import ARTIFACT_DIR_ENV
from ..provenance import software_versions
from .spec import Point


def flatten_config(config, prefix: str = "") -> dict[str, Any]:
    """Every field of a configuration by dotted name (tuples as lists, tables as JSON text)."""
    out = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        name = prefix + f.name
        if dataclasses.is_dataclass(value):
            out.update(flatten_config(value, name + "."))
        elif isinstance(value, tuple):
            out[name] = list(value)
        elif isinstance(value, dict):
            out[name] = json.dumps(value, sort_keys=True)
        else:
            out[name] = value
    return out


def _scalars(data: dict, prefix: str) -> dict:
    out = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(_scalars(value, f"{prefix}{key}."))
        elif isinstance(value, (bool, int, float, str)):
            out[prefix + key] = value
    return out


def metrics_row(metrics: dict) -> dict[str, Any]:
    """The result columns of a :func:`optics_sim.run.pipeline.run` metrics dict.

    ``psnr_db``, ``ssim``, the per-frame lists, ``seconds.<stage>`` and
    ``seconds.total``, ``scene_files`` (JSON text: path -> SHA-256, where the scene read
    files); every other scalar as ``metrics.<dotted name>``.
    """
    known = ("psnr_db", "ssim", "psnr_per_frame", "ssim_per_frame", "seconds", "config_hash", "versions",
             "scene_files")
    row = {key: metrics[key] for key in known[:4] if key in metrics}
    if metrics.get("scene_files"):  # one column (by path they made a column per file and host)
        row["scene_files"] = json.dumps(metrics["scene_files"], sort_keys=True)
    seconds = {f"seconds.{k}": float(v) for k, v in metrics.get("seconds", {}).items()}
    row.update(seconds)
    row["seconds.total"] = sum(seconds.values())
    row.update(_scalars({k: v for k, v in metrics.items() if k not in known}, "metrics."))
    return row


def run_point(point: Point, out_dir: str, keep_outputs: bool = False) -> dict[str, Any]:
    """Run one point and return its row; an exception becomes ``status = 'error'`` with its text.

    Parameters
    ----------
    point : Point
    out_dir : str
        The study folder (artefact cache; per-point outputs with ``keep_outputs``).
    keep_outputs : bool
        Write the run's images to ``out_dir/points/<key>``.
    """
    from ..run.pipeline import run

    os.environ[ARTIFACT_DIR_ENV] = str(Path(out_dir) / "artifacts")
    row = point_row(point)
    started = time.perf_counter()
    built = len(cache.BUILT)
    messages = []
    try:
        target = Path(out_dir) / "points" / point.key if keep_outputs else None
        metrics = run(point.config, target, log=messages.append)
        row.update(metrics_row(metrics))
        row.update({"status": "ok", "error": ""})
    except Exception as err:  # noqa: BLE001  (a failed point is recorded; the study goes on)
        row.update({"status": "error", "error": f"{type(err).__name__}: {err}",
                    "traceback": "".join(traceback.format_exception(err))[-4000:]})
    # what the run said (a calibration that kept crowded dots, a render that did not reach
    # its noise target, ...), which a study has no console for
    row["log"] = " | ".join(str(m) for m in messages)
    row["wall_seconds"] = time.perf_counter() - started
    row["finished_at"] = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    # Which shared artefacts (calibrations, ...) this point had to build rather than reuse.
    row["artifacts_built"] = " ".join(cache.BUILT[built:])
    return row


def grid_columns(point: Point) -> dict[str, Any]:
    """Where a point sits in its study's grid: ``point`` (its index) and ``grid.<axis>`` values."""
    return {"point": point.index, **{f"grid.{k}": v for k, v in point.params.items()}}


def relabel(row: dict[str, Any], point: Point) -> dict[str, Any]:
    """A finished row placed in an edited study's grid: the same run, its grid columns from ``point``."""
    kept = {k: v for k, v in row.items() if k != "point" and not k.startswith("grid.")}
    return {"key": kept.pop("key"), **grid_columns(point), **kept}


def point_row(point: Point) -> dict[str, Any]:
    """The identifying columns of a point's row: key, grid values, configuration, host, versions."""
    row = {"key": point.key, **grid_columns(point)}
    row.update(flatten_config(point.config))
    # as the point's run resolves it (unset: by its method); the ideal model has no blur to choose
    row["camera.field_psf"] = point.config.bench_setup.camera.field_psf if point.config.model == "bench" else None
    row.update({"host": socket.gethostname(), "pid": os.getpid()})
    row.update({f"versions.{k}": v for k, v in software_versions().items()})
    return row


def crashed_row(point: Point, err: Exception) -> dict[str, Any]:
    """The row of a point whose worker process died (out of memory, a crash in native code)."""
    row = point_row(point)
    row.update({"status": "error", "error": f"worker process died while running this point ({err})",
                "wall_seconds": float("nan"),
                "finished_at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")})
    return row
