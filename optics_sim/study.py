"""Declarative sensitivity studies: a TOML file -> a grid of runs -> a resumable results table.

A study file names a base :class:`~optics_sim.pipeline.RunConfig`, the axes to vary
(any configuration field by its dotted name), the scenes, coded apertures,
reconstruction methods and noise repeats, and what to plot; see ``docs/studies.md``.
Every point of the grid is a complete ``RunConfig``; its key is the configuration
hash, so a point is the same point whichever study or order produced it.

Output folder::

    study.json          the parsed study and its point plan (key and parameters)
    parts/<key>.json    one row per finished point, written atomically when it ends
    results.parquet     the consolidated table (rebuilt from ``parts/``)
    results.csv         the same, as CSV (lists and tables as JSON text)
    artifacts/          per-optical-configuration artefacts (:func:`artifact_cache`)

``parts/`` is the durable record: a kill at any moment loses at most the points in
flight, and a restart skips every key that has a part file.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime
import itertools
import json
import math
import os
import platform
import socket
import sys
import time
import traceback
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import tomllib

from . import io
from ._validate import ParameterError, check_choice, check_int
from .cache import ARTIFACT_DIR_ENV, artifact_cache, artifact_key  # noqa: F401  (re-exported)
from .config import config_hash, from_dict, get_dotted, load_toml, replace_dotted, to_dict
from .pipeline import ReconConfig, RunConfig

STUDY_KEYS = ("study", "base", "axes", "scenes", "masks", "methods", "repeats", "plot")
EXECUTORS = ("local", "ray")
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
              "VECLIB_MAXIMUM_THREADS")
"""Thread-pool variables pinned to 1 in every worker: one point per core, no oversubscription."""


VERSION_PACKAGES = ("cosup-toolkit", "numpy", "scipy", "scikit-image", "torch", "mitsuba", "drjit", "pyarrow")
CONSOLIDATE_EVERY_S = 10.0


@dataclass(frozen=True)
class Axis:
    """One varied parameter.

    Attributes
    ----------
    keys : tuple of str
        Dotted configuration names set together to each value (a linked axis, e.g.
        ``mask.T`` and ``exposure.n_frames``); the first names the axis.
    values : tuple
        The values, in order.
    log : bool
        Whether plots use a logarithmic x axis.
    """

    keys: tuple[str, ...]
    values: tuple
    log: bool = False

    @property
    def name(self) -> str:
        return self.keys[0]


@dataclass(frozen=True)
class PlotSpec:
    """What :func:`optics_sim.study_plots.plot_study` draws.

    Attributes
    ----------
    metrics : tuple of str
        Result columns on the y axis.
    x : tuple of str
        Axes drawn against (default: every axis).
    heatmaps : tuple of (str, str)
        Axis pairs drawn as heat maps (default: the two axes of a two-axis study).
    spread : {'std', 'minmax'}
        The band around the mean over scenes, seeds and the other axes.
    formats : tuple of str
        File formats (``png``, ``pdf``, ``svg``).
    """

    metrics: tuple[str, ...] = ("psnr_db", "ssim")
    x: tuple[str, ...] = ()
    heatmaps: tuple[tuple[str, str], ...] = ()
    spread: str = "std"
    formats: tuple[str, ...] = ("png", "pdf")


@dataclass(frozen=True)
class Point:
    """One run of the grid: its key (the configuration hash), configuration and grid coordinates."""

    key: str
    index: int
    config: RunConfig
    params: dict


@dataclass(frozen=True)
class Study:
    """A parsed, validated study file.

    Attributes
    ----------
    name, description : str
    base : RunConfig
    axes : tuple of Axis
    scenes, masks : tuple of str
        Values of ``scene.name`` and ``mask.kind`` (empty: the base's).
    methods : tuple of ReconConfig
        Reconstructions (empty: the base's).
    repeats : int
        Noise realisations per point.
    seed_keys : tuple of str
        Dotted seeds that repeat ``r`` sets to their base value plus ``r``.
    plot : PlotSpec
    keep_outputs : bool
        Also write every point's images (``points/<key>/``), not only its row.
    source : Path or None
        The study file.
    """

    name: str
    description: str
    base: RunConfig
    axes: tuple[Axis, ...] = ()
    scenes: tuple[str, ...] = ()
    masks: tuple[str, ...] = ()
    methods: tuple[ReconConfig, ...] = ()
    repeats: int = 1
    seed_keys: tuple[str, ...] = ("seed",)
    plot: PlotSpec = field(default_factory=PlotSpec)
    keep_outputs: bool = False
    source: Path | None = None

    def points(self) -> list[Point]:
        """Expand the grid (scenes x masks x methods x axes x repeats, the last varying fastest).

        Every point's configuration is built and validated here, so a bad value is
        an error before anything runs; identical configurations are kept once.
        """
        dims: list[list[tuple[dict, dict]]] = []
        if self.scenes:
            dims.append([({"scene.name": s}, {"scene.name": s}) for s in self.scenes])
        if self.masks:
            dims.append([({"mask.kind": m}, {"mask.kind": m}) for m in self.masks])
        if self.methods:
            dims.append([({"recon": r}, {"recon.method": r.method}) for r in self.methods])
        for axis in self.axes:
            dims.append([({k: v for k in axis.keys}, {axis.name: v}) for v in axis.values])
        points, seen = [], set()
        for combo in itertools.product(*dims, range(self.repeats)):
            config, params = self.base, {}
            for updates, labels in combo[:-1]:
                for key, value in updates.items():
                    config = _replace(config, key, value, params)
                params.update(labels)
            # Labels hold the coerced values (2 -> 2.0 for a float field), so columns keep one type.
            params = {k: get_dotted(config, k) for k in params}
            # A repeat offsets the seeds the point already has, so an axis over a seed still counts.
            repeat = combo[-1]
            for key in self.seed_keys:
                config = _replace(config, key, get_dotted(config, key) + repeat, params)
            params["repeat"] = repeat
            key = config_hash(config)
            if key not in seen:
                seen.add(key)
                points.append(Point(key, len(points), config, params))
        return points


def _replace(config: RunConfig, key: str, value, where: dict) -> RunConfig:
    try:
        return replace_dotted(config, key, value)
    except ParameterError as err:
        context = f" (study point {where})" if where else ""
        raise ParameterError(err.name, err.value, err.allowed + context) from None
    except (TypeError, ValueError) as err:
        raise ParameterError(key, value, str(err)) from None


def _expect(name: str, value, types, what: str):
    if isinstance(value, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
        raise ParameterError(name, value, what)
    if not isinstance(value, types):
        raise ParameterError(name, value, what)
    return value


def _check_keys(name: str, table: dict, allowed: Iterable[str]) -> None:
    allowed = tuple(allowed)
    for key in table:
        if key not in allowed:
            prefix = f"{name}." if name else ""
            raise ParameterError(f"{prefix}{key}", table[key], "unknown key; allowed: " + ", ".join(allowed))


def _number(name: str, value) -> float:
    return _expect(name, value, (int, float), "expected a number")


def range_values(name: str, spec: dict) -> tuple:
    """Values of a range table.

    Parameters
    ----------
    name : str
        The axis, for error messages.
    spec : dict
        ``{start, stop, step}`` (``stop`` included when a step lands on it) or
        ``{start, stop, num}`` (``num`` evenly spaced values, both ends included);
        ``log = true`` spaces ``num`` values geometrically.

    Returns
    -------
    tuple of int or float
        Integers when start, stop and step are all integers.
    """
    _check_keys(name, spec, ("start", "stop", "step", "num", "log", "keys"))
    for key in ("start", "stop"):
        if key not in spec:
            raise ParameterError(f"{name}.{key}", None, "a range needs start and stop, and step or num")
    start, stop = _number(f"{name}.start", spec["start"]), _number(f"{name}.stop", spec["stop"])
    log = _expect(f"{name}.log", spec.get("log", False), bool, "expected true or false")
    if ("step" in spec) == ("num" in spec):
        raise ParameterError(name, spec, "give exactly one of step and num")
    if "num" in spec:
        num = check_int(f"{name}.num", spec["num"], low=1)
        if log:
            if start <= 0 or stop <= 0:
                raise ParameterError(f"{name}.start", start, "a logarithmic range needs start and stop > 0")
            ratio = (stop / start) ** (1.0 / max(num - 1, 1))
            return tuple(start * ratio**k for k in range(num))
        return tuple(start + (stop - start) * k / max(num - 1, 1) for k in range(num))
    if log:
        raise ParameterError(f"{name}.log", log, "a logarithmic range takes num, not step")
    step = _number(f"{name}.step", spec["step"])
    if step == 0 or (stop - start) * step < 0:
        raise ParameterError(f"{name}.step", step, f"a non-zero step going from {start} towards {stop}")
    count = math.floor((stop - start) / step + 1e-9) + 1
    if all(isinstance(v, int) for v in (start, stop, step)):
        return tuple(start + k * step for k in range(count))
    # Rounding to 12 digits keeps 0.1-steps from producing 0.30000000000000004 as a label.
    return tuple(round(start + k * step, 12) for k in range(count))


def _parse_axis(key: str, spec) -> Axis:
    name = f"axes.{key}"
    if key in STUDY_KEYS:
        raise ParameterError(name, spec, f"a dotted configuration name; to set the study's {key!r}, put it "
                             "above the first [table] of the file (TOML puts later keys into that table)")
    if isinstance(spec, list):
        if not spec:
            raise ParameterError(name, spec, "a non-empty list of values")
        return Axis((key,), tuple(tuple(v) if isinstance(v, list) else v for v in spec))
    if not isinstance(spec, dict):
        raise ParameterError(name, spec, "a list of values or a table {start, stop, step|num} or {values}")
    keys = spec.get("keys", [key])
    if not (isinstance(keys, list) and keys and all(isinstance(k, str) for k in keys)):
        raise ParameterError(f"{name}.keys", keys, "a non-empty list of dotted names")
    keys = tuple(keys if key in keys else [key, *keys])
    log = _expect(f"{name}.log", spec.get("log", False), bool, "expected true or false")
    if "values" in spec:
        _check_keys(name, spec, ("values", "keys", "log"))
        return dataclasses.replace(_parse_axis(key, spec["values"]), keys=keys, log=log)
    return Axis(keys, range_values(name, spec), log)


def _parse_methods(entries) -> tuple[ReconConfig, ...]:
    import reconstruct

    out = []
    for k, entry in enumerate(_expect("methods", entries, list, "a list of method names or tables")):
        name = f"methods[{k}]"
        if isinstance(entry, str):
            entry = {"method": entry}
        if not isinstance(entry, dict):
            raise ParameterError(name, entry, "a method name or a table {method, options}")
        _check_keys(name, entry, ("method", "options"))
        method = check_choice(f"{name}.method", entry.get("method"), sorted(reconstruct.METHODS))
        options = _expect(f"{name}.options", entry.get("options", {}), dict, "a table of method options")
        out.append(ReconConfig(method, dict(options)))
    return tuple(out)


def _parse_scenes(entries, root: Path) -> tuple[str, ...]:
    import scenes

    out = []
    for k, entry in enumerate(_expect("scenes", entries, list, "a list of scene names or video paths")):
        _expect(f"scenes[{k}]", entry, str, "a scene name or a video path")
        if entry in scenes.SCENES:
            out.append(entry)
            continue
        path = Path(entry) if Path(entry).is_absolute() else root / entry
        if not path.exists():
            allowed = ", ".join(scenes.list_scenes())
            raise ParameterError(f"scenes[{k}]", entry, f"a procedural scene ({allowed}) or an existing video path")
        out.append(str(path.resolve()))
    return tuple(out)


def _parse_repeats(spec, base: RunConfig) -> tuple[int, tuple[str, ...]]:
    if isinstance(spec, int) and not isinstance(spec, bool):
        spec = {"count": spec}
    _expect("repeats", spec, dict, "a count or a table {count, seed_keys}")
    _check_keys("repeats", spec, ("count", "seed_keys"))
    count = check_int("repeats.count", spec.get("count", 1), low=1)
    keys = spec.get("seed_keys", ["seed"])
    if not (isinstance(keys, list) and all(isinstance(k, str) for k in keys)):
        raise ParameterError("repeats.seed_keys", keys, "a list of dotted names of integer seeds")
    for key in keys:
        value = get_dotted(base, key)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError("repeats.seed_keys", key, f"an integer seed field (it holds {value!r})")
    return count, tuple(keys)


def _parse_plot(spec, axes: tuple[Axis, ...]) -> PlotSpec:
    _expect("plot", spec, dict, "a table")
    _check_keys("plot", spec, [f.name for f in dataclasses.fields(PlotSpec)])
    names = [a.name for a in axes]

    def strings(key, default):
        value = spec.get(key, list(default))
        if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            raise ParameterError(f"plot.{key}", value, "a list of strings")
        return tuple(value)

    x = strings("x", names)
    for name in x:
        check_choice("plot.x", name, names)
    default_pairs = [names] if len(names) == 2 else []
    pairs = spec.get("heatmaps", default_pairs)
    if not (isinstance(pairs, list) and all(isinstance(p, list) and len(p) == 2 for p in pairs)):
        raise ParameterError("plot.heatmaps", pairs, "a list of [x axis, y axis] pairs")
    for pair in pairs:
        for name in pair:
            check_choice("plot.heatmaps", name, names)
    formats = strings("formats", PlotSpec.formats)
    for fmt in formats:
        check_choice("plot.formats", fmt, ("png", "pdf", "svg"))
    spread = check_choice("plot.spread", spec.get("spread", "std"), ("std", "minmax"))
    return PlotSpec(strings("metrics", PlotSpec.metrics), x, tuple(map(tuple, pairs)), spread, formats)


def _parse_base(spec, root: Path) -> RunConfig:
    if isinstance(spec, str):
        path = Path(spec) if Path(spec).is_absolute() else root / spec
        if not path.is_file():
            raise ParameterError("base", spec, "an inline table or the path of an existing config.toml")
        return load_toml(RunConfig, str(path))
    return from_dict(RunConfig, _expect("base", spec, dict, "an inline table or a config.toml path"))


def parse_study(data: dict, *, root: str | Path = ".", source: Path | None = None) -> Study:
    """Build and fully validate a :class:`Study` from the dict form of a study file.

    Parameters
    ----------
    data : dict
        The parsed TOML.
    root : path
        Folder that relative paths (base config, videos) are relative to.
    source : Path, optional
        The study file, recorded in the study.

    Raises
    ------
    ParameterError
        Naming the offending key, for an unknown key, a bad value, or a grid point
        whose configuration is invalid.
    """
    root = Path(root)
    _check_keys("", data, STUDY_KEYS)
    meta = _expect("study", data.get("study", {}), dict, "a table {name, description, keep_outputs}")
    _check_keys("study", meta, ("name", "description", "keep_outputs"))
    name = _expect("study.name", meta.get("name", source.stem if source else "study"), str, "a string")
    description = _expect("study.description", meta.get("description", ""), str, "a string")
    keep = _expect("study.keep_outputs", meta.get("keep_outputs", False), bool, "true or false")
    base = _parse_base(data.get("base", {}), root)
    axes_table = _expect("axes", data.get("axes", {}), dict, 'a table of "dotted.name" = values')
    axes = tuple(_parse_axis(key, spec) for key, spec in axes_table.items())
    for axis in axes:
        for key in axis.keys:
            _replace(base, key, axis.values[0], {})
    count, seed_keys = _parse_repeats(data.get("repeats", 1), base)
    study = Study(
        name=name,
        description=description,
        base=base,
        axes=axes,
        scenes=_parse_scenes(data["scenes"], root) if "scenes" in data else (),
        masks=tuple(_expect(f"masks[{k}]", m, str, "a coded-aperture kind")
                    for k, m in enumerate(_expect("masks", data.get("masks", []), list, "a list of mask kinds"))),
        methods=_parse_methods(data["methods"]) if "methods" in data else (),
        repeats=count,
        seed_keys=seed_keys,
        plot=_parse_plot(data.get("plot", {}), axes),
        keep_outputs=keep,
        source=source,
    )
    study.points()
    return study


def load_study(path: str | Path) -> Study:
    """Read and validate a study file (see :func:`parse_study`)."""
    path = Path(path)
    if not path.is_file():
        raise ParameterError("study", str(path), "no such file")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ParameterError("study", str(path), f"not valid TOML ({err})") from None
    return parse_study(data, root=path.parent, source=path.resolve())


# --- rows ----------------------------------------------------------------------------------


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


def software_versions() -> dict[str, str]:
    """Versions of Python and the packages a result depends on (``versions.<name>`` columns)."""
    out = {"versions.python": platform.python_version()}
    for name in VERSION_PACKAGES:
        with contextlib.suppress(metadata.PackageNotFoundError):
            out[f"versions.{name}"] = metadata.version(name)
    return out


def metrics_row(metrics: dict) -> dict[str, Any]:
    """The result columns of a :func:`optics_sim.pipeline.run` metrics dict.

    ``psnr_db``, ``ssim``, the per-frame lists, ``seconds.<stage>`` and
    ``seconds.total``; every other scalar as ``metrics.<dotted name>``.
    """
    known = ("psnr_db", "ssim", "psnr_per_frame", "ssim_per_frame", "seconds", "config_hash")
    row = {key: metrics[key] for key in known[:4] if key in metrics}
    seconds = {f"seconds.{k}": float(v) for k, v in metrics.get("seconds", {}).items()}
    row.update(seconds)
    row["seconds.total"] = sum(seconds.values())
    row.update(_scalars({k: v for k, v in metrics.items() if k not in known}, "metrics."))
    return row


def limit_threads() -> None:
    """Pin every thread pool of this process to one thread (environment and Dr.Jit)."""
    for name in THREAD_ENV:
        os.environ[name] = "1"
    import importlib.util

    from . import _llvm  # noqa: F401  (Dr.Jit needs its LLVM path before it is imported)

    if importlib.util.find_spec("drjit") is not None:
        # Dr.Jit ignores environment variables; only its API sets the pool size.
        import drjit

        drjit.set_thread_count(1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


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
    from .pipeline import run

    os.environ[ARTIFACT_DIR_ENV] = str(Path(out_dir) / "artifacts")
    row = _point_row(point)
    started = time.perf_counter()
    try:
        target = Path(out_dir) / "points" / point.key if keep_outputs else None
        metrics = run(point.config, target, log=lambda _msg: None)
        row.update(metrics_row(metrics))
        row.update({"status": "ok", "error": ""})
    except Exception as err:  # noqa: BLE001  (a failed point is recorded; the study goes on)
        row.update({"status": "error", "error": f"{type(err).__name__}: {err}",
                    "traceback": "".join(traceback.format_exception(err))[-4000:]})
    row["wall_seconds"] = time.perf_counter() - started
    row["finished_at"] = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    return row


def _point_row(point: Point) -> dict[str, Any]:
    """The identifying columns of a point's row: key, grid values, configuration, host, versions."""
    row = {"key": point.key, "point": point.index, **{f"grid.{k}": v for k, v in point.params.items()}}
    row.update(flatten_config(point.config))
    row.update({"host": socket.gethostname(), "pid": os.getpid()})
    row.update(software_versions())
    return row


def _crashed_row(point: Point, err: Exception) -> dict[str, Any]:
    """The row of a point whose worker process died (out of memory, a crash in native code)."""
    row = _point_row(point)
    row.update({"status": "error", "error": f"worker process died while running this point ({err})",
                "wall_seconds": float("nan"),
                "finished_at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")})
    return row


# --- results table ---------------------------------------------------------------------------


def part_path(out_dir: str | Path, key: str) -> Path:
    """The part file of point ``key``."""
    return Path(out_dir) / "parts" / f"{key}.json"


def read_parts(out_dir: str | Path) -> dict[str, dict]:
    """Every finished row of a study folder, by key (temporary files of interrupted writes ignored)."""
    out = {}
    for path in sorted((Path(out_dir) / "parts").glob("*.json")):
        if not path.name.startswith("."):
            out[path.stem] = json.loads(path.read_text())
    return out


def remove_stale_temporaries(out_dir: str | Path) -> list[Path]:
    """Delete temporary files that a killed write left in ``parts/`` (never a finished part)."""
    stale = [p for p in (Path(out_dir) / "parts").glob(".*.part.json")]
    for path in stale:
        path.unlink(missing_ok=True)
    return stale


def _csv_value(value):
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return "" if value is None else value


_LEADING = ("key", "point", "status", "error", "psnr_db", "ssim")
_GROUPS = ("grid.", "seconds.", "", "metrics.", "versions.")


def _column_rank(name: str) -> tuple:
    """Identity and headline results first, then grid coordinates, timings, configuration, the rest."""
    if name in _LEADING:
        return (0, _LEADING.index(name), name)
    group = next((k for k, g in enumerate(_GROUPS) if g and name.startswith(g)), _GROUPS.index(""))
    return (1 + group, 0, name)


def consolidate(out_dir: str | Path) -> tuple[Path, Path]:
    """Rebuild ``results.parquet`` and ``results.csv`` from the part files (atomically).

    Returns
    -------
    (Path, Path)
        The Parquet and CSV paths. Rows are sorted by grid index, then key.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    out_dir = Path(out_dir)
    rows = sorted(read_parts(out_dir).values(), key=lambda r: (r.get("point", 0), r["key"]))
    columns = sorted(dict.fromkeys(key for row in rows for key in row), key=_column_rank)
    table = pa.Table.from_pylist([{c: row.get(c) for c in columns} for row in rows])
    parquet, csv_path = out_dir / "results.parquet", out_dir / "results.csv"
    with io.atomic_path(parquet) as tmp:
        pq.write_table(table, tmp)
    with io.atomic_path(csv_path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({c: _csv_value(row.get(c)) for c in columns})
    return parquet, csv_path


def load_results(out_dir: str | Path):
    """The results table of a study folder as a ``pyarrow.Table`` (consolidated first)."""
    import pyarrow.parquet as pq

    return pq.read_table(consolidate(out_dir)[0])


# --- executors -------------------------------------------------------------------------------


def default_workers() -> int:
    """Cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@contextlib.contextmanager
def _thread_env():
    """Pin thread variables while workers start (they read them when their libraries load)."""
    saved = {name: os.environ.get(name) for name in THREAD_ENV}
    os.environ.update({name: "1" for name in THREAD_ENV})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _local(points: list[Point], out_dir: str, keep: bool, workers: int, run=run_point) -> Iterator[dict]:
    """Rows of ``points`` as they finish (``run``: the point runner)."""
    if workers == 1:
        # In-process: no start-up cost, and what the caller registered (methods, scenes) is visible.
        for point in points:
            yield run(point, out_dir, keep)
        return
    import concurrent.futures as cf
    import multiprocessing

    # spawn, not fork: a forked child would inherit the parent's thread pools and locks.
    context = multiprocessing.get_context("spawn")
    pending = list(points)
    with _thread_env():
        with cf.ProcessPoolExecutor(workers, mp_context=context, initializer=limit_threads) as pool:
            futures = {pool.submit(run, p, out_dir, keep): p for p in pending}
            try:
                for future in cf.as_completed(futures):
                    row = future.result()
                    pending.remove(futures[future])
                    yield row
            except cf.process.BrokenProcessPool:
                pass  # a worker died: find out which point killed it, below
            finally:
                for future in futures:
                    future.cancel()
        # After a crash every unfinished point runs alone, so only the one that kills its
        # worker is recorded as failed and the study goes on.
        for point in pending:
            with cf.ProcessPoolExecutor(1, mp_context=context, initializer=limit_threads) as pool:
                try:
                    yield pool.submit(run, point, out_dir, keep).result()
                except cf.process.BrokenProcessPool as err:
                    yield _crashed_row(point, err)


def _ray_point(point: Point, out_dir: str, keep: bool) -> dict:
    limit_threads()
    return run_point(point, out_dir, keep)


def _ray(points: list[Point], out_dir: str, keep: bool, address: str | None) -> Iterator[dict]:
    try:
        import ray
    except ImportError:
        raise ParameterError("executor", "ray", "the optional ray package: pip install '.[ray]'") from None
    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)
    # Ray sets OMP_NUM_THREADS to a task's num_cpus itself; limit_threads covers Dr.Jit and torch.
    remote = ray.remote(num_cpus=1)(_ray_point)
    pending = [remote.remote(p, out_dir, keep) for p in points]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:
            ray.cancel(ref)


# --- the runner -------------------------------------------------------------------------------


def plan(study: Study, points: list[Point]) -> dict:
    """The JSON description of a study written to ``study.json`` (read by the plots)."""
    return {
        "name": study.name,
        "description": study.description,
        "source": str(study.source) if study.source else None,
        "base": to_dict(study.base),
        "axes": [{"keys": list(a.keys), "values": list(a.values), "log": a.log} for a in study.axes],
        "scenes": list(study.scenes),
        "masks": list(study.masks),
        "methods": [to_dict(m) for m in study.methods],
        "repeats": study.repeats,
        "seed_keys": list(study.seed_keys),
        "plot": to_dict(study.plot),
        "points": [{"key": p.key, "index": p.index, "params": p.params} for p in points],
    }


def run_study(
    path: str | Path | Study,
    out_dir: str | Path,
    *,
    executor: str = "local",
    ray_address: str | None = None,
    workers: int | None = None,
    retry_failed: bool = False,
    progress: bool = True,
) -> dict:
    """Run every point of a study not yet in ``out_dir``, appending one row per finished point.

    Parameters
    ----------
    path : path or Study
        The study file (or a parsed study).
    out_dir : path
        The study folder; an existing one is resumed.
    executor : {'local', 'ray'}
        A local process pool, or Ray tasks of one CPU each.
    ray_address : str, optional
        ``ray.init`` address (``"auto"``, ``"ray://host:10001"``); default a local Ray.
    workers : int, optional
        Local processes (default: the cores available); 1 runs in this process.
    retry_failed : bool
        Run points whose earlier attempt failed again (default: keep their error row).
    progress : bool
        Show a progress bar with the time left.

    Returns
    -------
    dict
        ``points`` (in the grid), ``skipped`` (already finished), ``ran``, ``ok``,
        ``failed`` (over the whole grid), ``seconds``, ``results`` and ``csv`` paths.
    """
    study = path if isinstance(path, Study) else load_study(path)
    check_choice("executor", executor, EXECUTORS)
    workers = check_int("workers", workers if workers is not None else default_workers(), low=1)
    out_dir = Path(out_dir)
    points = study.points()
    io.write_json(out_dir / "study.json", plan(study, points))
    if study.source is not None:
        io.write_text(out_dir / "study.toml", study.source.read_text())
    remove_stale_temporaries(out_dir)
    finished = read_parts(out_dir)
    todo = [p for p in points if p.key not in finished or (retry_failed and finished[p.key]["status"] != "ok")]
    keep = study.keep_outputs
    os.environ[ARTIFACT_DIR_ENV] = str((out_dir / "artifacts").resolve())
    if executor == "ray":
        rows = _ray(todo, str(out_dir.resolve()), keep, ray_address)
    else:
        rows = _local(todo, str(out_dir.resolve()), keep, min(workers, max(len(todo), 1)))
    from tqdm.auto import tqdm

    started = last = time.perf_counter()
    with tqdm(total=len(points), initial=len(points) - len(todo), desc=study.name, unit="point",
              disable=not progress, dynamic_ncols=True) as bar:
        for row in rows:
            io.write_json(part_path(out_dir, row["key"]), row)
            finished[row["key"]] = row
            bar.update(1)
            if row["status"] != "ok":
                bar.write(f"point {row['point']} ({row['key']}) failed: {row['error']}")
            if time.perf_counter() - last > CONSOLIDATE_EVERY_S:
                consolidate(out_dir)
                last = time.perf_counter()
    parquet, csv_path = consolidate(out_dir)
    statuses = [finished[p.key]["status"] for p in points if p.key in finished]
    return {
        "study": study.name,
        "out_dir": str(out_dir),
        "points": len(points),
        "skipped": len(points) - len(todo),
        "ran": len(todo),
        "ok": statuses.count("ok"),
        "failed": len(statuses) - statuses.count("ok"),
        "seconds": time.perf_counter() - started,
        "results": str(parquet),
        "csv": str(csv_path),
    }


# --- shared artefacts -------------------------------------------------------------------------



