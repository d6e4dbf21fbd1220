"""Study files: the parsed, validated study and its grid of points.

A study file names a base :class:`~optics_sim.run.config.RunConfig`, the axes to vary
(any configuration field by its dotted name), the scenes, coded apertures,
reconstruction methods and noise repeats, and what to plot; see ``docs/studies.md``.
Every point of the grid is a complete ``RunConfig``; its key is the configuration's hash
(option values equal as numbers hashed alike) and, for a video file, its content's, so a
point is the same point whichever study or order produced it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from physics._validate import ParameterError, check_choice, check_int

from ..config import dict_hash, from_dict, get_dotted, load_toml, replace_dotted, to_dict
from ..run.config import ReconConfig, RunConfig
from ..run.pipeline import check_config

STUDY_KEYS = ("study", "base", "axes", "scenes", "masks", "methods", "repeats", "plot")
@dataclass(frozen=True)
class Axis:
    """One varied parameter.

    Attributes
    ----------
    keys : tuple of str
        Dotted configuration names set together to each value (a linked axis, e.g.
        ``scene.rows`` and ``scene.cols``); the first names the axis.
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


#: The plain numbers of a study's row that a plot may show (besides ``seconds.*`` and ``metrics.*``).
PLOT_METRICS = ("psnr_db", "ssim", "wall_seconds")


@dataclass(frozen=True)
class PlotSpec:
    """What :func:`optics_sim.study.plots.plot_study` draws.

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
    """One run of the grid: its key (:meth:`Study._point_key`), configuration and grid coordinates."""

    key: str
    index: int
    config: RunConfig
    params: dict
    repeat_of: str | None = None
    """The key of the run this repeat shares (None: a run of its own): at a point whose seeds
    change nothing (a noise-free ideal model) the repeats are that one run, not run again."""


@dataclass(frozen=True)
class Study:
    """A parsed, validated study file.

    Attributes
    ----------
    name, description : str
    base : RunConfig
    axes : tuple of Axis
    scenes : tuple of (str, dict or None)
        Scenes by name or video path, each with its procedural options (None: the base's
        options for the base's scene, none for another); empty: the base's scene.
    masks : tuple of str
        Values of ``mask.kind`` (empty: the base's).
    methods : tuple of ReconConfig
        Reconstructions (empty: the base's). An entry of the base's method keeps the
        base's options, its own options taking precedence.
    repeats : int
        Noise realisations per point.
    seed_keys : tuple of str
        Dotted seeds that repeat ``r`` sets to their base value plus ``r`` (a study file's
        default: ``seed`` and, on the bench model, ``render.seed``).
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
    scenes: tuple[tuple[str, dict | None], ...] = ()
    masks: tuple[str, ...] = ()
    methods: tuple[ReconConfig, ...] = ()
    repeats: int = 1
    seed_keys: tuple[str, ...] = ("seed",)
    plot: PlotSpec = field(default_factory=PlotSpec)
    keep_outputs: bool = False
    source: Path | None = None

    def points(self) -> list[Point]:
        """Expand the grid (scenes x masks x methods x axes x repeats, the last varying fastest).

        Every point's configuration is built and validated here (its values, its method's
        options, what its run checks first), so a bad value is an error before anything
        runs; two points that are the same run, or an axis over a setting that no point uses
        (:meth:`~optics_sim.run.config.RunConfig.unused_settings`), are refused. The repeats of
        a point whose seeds change nothing share its run (:attr:`Point.repeat_of`).
        """
        dims: list[list[tuple[dict, dict]]] = []
        if self.scenes:
            dims.append([self._scene(name, options) for name, options in self.scenes])
        if self.masks:
            dims.append([({"mask.kind": m}, {"mask.kind": m}) for m in self.masks])
        if self.methods:
            # entries of one method apart by their options are told apart by them (one line each)
            names = [r.method for r in self.methods]
            dims.append([({"recon": self._with_base_options(r)},
                          {"recon.method": r.method, **({"recon.options": r.options} if names.count(r.method) > 1
                                                        else {})}) for r in self.methods])
        for axis in self.axes:
            dims.append([({k: v for k in axis.keys}, {axis.name: v}) for v in axis.values])
        points, seen, unused, fingerprints = [], {}, None, {}
        for combo in itertools.product(*dims, range(self.repeats)):
            config, params = self.base, {}
            for updates, labels in combo[:-1]:
                for key, value in updates.items():
                    config = _replace(config, key, value, params)
                params.update(labels)
            # Labels hold the coerced values (2 -> 2.0 for a float field), so columns keep one type;
            # a table (a scene's options) as its JSON text, one category of the grid.
            params = {k: get_dotted(config, k) for k in params}
            params = {k: json.dumps(v, sort_keys=True) if isinstance(v, dict) else v for k, v in params.items()}
            # A repeat offsets the seeds the point already has, so an axis over a seed still counts.
            repeat = combo[-1]
            ignored = config.unused_settings()
            if repeat and all(k in ignored for k in self.seed_keys):
                first = points[-repeat]
                points.append(Point(f"{first.key}-r{repeat}", len(points), first.config, {**params, "repeat": repeat},
                                    repeat_of=first.key))
                continue
            for key in self.seed_keys:
                config = _replace(config, key, get_dotted(config, key) + repeat, params)
            params["repeat"] = repeat
            key = self._point_key(config, fingerprints)
            if key in seen:
                if seen[key] == params:
                    raise ParameterError("study grid", "two points of one run", f"each value once: {params} is "
                                         "there twice (a value given twice, or two that coerce to one)")
                raise ParameterError("study grid", "two points of one run",
                                     f"points that differ: {seen[key]} and {params} are the same run (a value "
                                     "twice, or a repeat offsetting a seed that an axis also sets)")
            seen[key] = params
            _check_point(config, params)
            points.append(Point(key, len(points), config, params))
            unused = ignored if unused is None else {k: v for k, v in unused.items() if k in ignored}
        if self.repeats > 1 and all(k in (unused or {}) for k in self.seed_keys):
            raise ParameterError("repeats.seed_keys", list(self.seed_keys), f"seeds these runs use; at every point "
                                 f"they change nothing: {unused[self.seed_keys[0]]}")
        for axis in self.axes:
            left = [k for k in axis.keys if k in (unused or {})]
            if len(axis.values) > 1 and len(left) == len(axis.keys):
                raise ParameterError(f"axes.{axis.name}", list(axis.values),
                                     f"a setting these runs use; at every point it changes nothing: {unused[left[0]]}")
        return points


    @staticmethod
    def _point_key(config: RunConfig, fingerprints: dict) -> str:
        """The configuration's hash, with the files its scene reads (a video, the photo scene's
        image; ``fingerprints`` caches them by path) by their content, not their path: a
        resumed study reran no point after a video was replaced under its name, and reran
        every one after the study and its videos moved to another folder or machine."""
        import scenes

        files = scenes.scene_files(config.scene.name, config.scene.options)  # code or pinned data: none
        if not files:
            return _options_hash(to_dict(config))
        for path in files:
            if path not in fingerprints:
                fingerprints[path] = scenes.content_fingerprint(path)
        data = to_dict(config)
        scene = {**data["scene"], "name": config.scene.name if config.scene.name in scenes.SCENES else "<video>"}
        if "image" in scene.get("options", {}):  # a copy: to_dict shares the configuration's tables
            scene["options"] = {**scene["options"], "image": "<image>"}
        data = {**data, "scene": scene}
        return hashlib.sha256(":".join([_options_hash(data), *(fingerprints[p] for p in files)]).encode()
                              ).hexdigest()[:16]

    def _scene(self, name: str, options: dict | None) -> tuple[dict, dict]:
        """A ``scenes`` entry's update (the whole scene: another scene does not take the base's
        options) and its grid labels."""
        base = self.base.scene
        if options is None:
            options = dict(base.options) if name == base.name else {}
        labels = {"scene.name": name, **({"scene.options": options} if options else {})}
        return {"scene": dataclasses.replace(base, name=name, options=options)}, labels

    def _with_base_options(self, recon: ReconConfig) -> ReconConfig:
        """A ``methods`` entry of the base's method keeps the base's options (its own take precedence)."""
        if recon.method != self.base.recon.method:
            return recon
        return ReconConfig(recon.method, {**self.base.recon.options, **recon.options})


def _options_hash(data: dict) -> str:
    """:func:`~optics_sim.config.config_hash` of a configuration's ``to_dict`` with the option
    tables' whole floats as integers: ``white_level = 4095`` and ``4095.0`` (or a TV weight of
    1 and 1.0) are one run, which ran twice under two keys (the typed fields are coerced
    before they are hashed)."""
    def canonical(value, in_options=False):
        if isinstance(value, dict):
            return {k: canonical(v, in_options or k == "options") for k, v in value.items()}
        if isinstance(value, list):
            return [canonical(v, in_options) for v in value]
        if in_options and isinstance(value, float) and value.is_integer():
            return int(value)
        return value

    return dict_hash(canonical(data))


def _check_point(config: RunConfig, where: dict) -> None:
    """What a point's run would check first (:func:`optics_sim.run.pipeline.check_config`), now."""
    try:
        check_config(config)
    except ParameterError as err:
        context = f" (study point {where})" if where else ""
        raise ParameterError(err.name, err.value, err.allowed + context) from None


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


_ABOVE_THE_TABLES = "put it above the first [table] of the file (TOML puts later keys into that table)"


def _check_keys(name: str, table: dict, allowed: Iterable[str]) -> None:
    allowed = tuple(allowed)
    for key in table:
        if key not in allowed:
            prefix = f"{name}." if name else ""
            hint = f"; to set the study's {key!r}, {_ABOVE_THE_TABLES}" if name and key in STUDY_KEYS else ""
            raise ParameterError(f"{prefix}{key}", table[key], "unknown key; allowed: " + ", ".join(allowed) + hint)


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
        if num == 1 and stop != start:
            raise ParameterError(f"{name}.num", num, f"at least 2 to reach stop = {stop} from start = {start} "
                                 "(one value is start alone)")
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
        raise ParameterError(name, spec, f"a dotted configuration name; to set the study's {key!r}, "
                             f"{_ABOVE_THE_TABLES}")
    if isinstance(spec, list):
        if not spec:
            raise ParameterError(name, spec, "a non-empty list of values")
        return Axis((key,), tuple(tuple(v) if isinstance(v, list) else v for v in spec))
    if not isinstance(spec, dict):
        raise ParameterError(name, spec, "a list of values or a table {start, stop, step|num} or {values}")
    if spec and not set(spec) & {"start", "stop", "step", "num", "values", "keys", "log"}:
        # TOML reads an unquoted noise.sigma = [...] as the table noise = {sigma = [...]}
        inner = next(iter(spec))
        raise ParameterError(name, spec, f'a list or a range; a dotted name is quoted: "{key}.{inner}" = ... '
                             f"(unquoted, TOML reads {key}.{inner} as a table {key} holding {inner})")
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
        reconstruct.check_options(method, options, prefix=f"{name}.options")  # named where the file sets it
        out.append(ReconConfig(method, dict(options)))
    return tuple(out)


def _parse_scenes(entries, root: Path) -> tuple[tuple[str, dict | None], ...]:
    import scenes

    out = []
    for k, entry in enumerate(_expect("scenes", entries, list, "a list of scene names, video paths or tables "
                                      "{name, options}")):
        options = None
        if isinstance(entry, dict):
            _check_keys(f"scenes[{k}]", entry, ("name", "options"))
            options = _expect(f"scenes[{k}].options", entry.get("options", {}), dict, "a table of scene options")
            entry = entry.get("name")
        _expect(f"scenes[{k}]", entry, str, "a scene name, a video path or a table {name, options}")
        if entry in scenes.SCENES:
            options = None if options is None else scenes.absolute_files(entry, options, root)[1]
            scenes.check_scene_options(entry, options or {}, prefix=f"scenes[{k}].options")
            out.append((entry, options))
            continue
        scenes.check_video_options(entry, options or {}, prefix=f"scenes[{k}].options")
        if scenes.data.is_data_name(entry):
            scenes.data.pinned_data_path(entry)  # fetched or copied: else an error saying how to get it
            out.append((entry, options))
            continue
        path = Path(entry) if Path(entry).is_absolute() else root / entry
        if not path.exists():
            allowed = ", ".join(scenes.list_scenes())
            raise ParameterError(f"scenes[{k}]", entry, f"a procedural scene ({allowed}) or an existing video path")
        try:
            # read once here: a video the loader refuses (an ambiguous .mat, 0-255 floats, NaN)
            # failed every point of it at run time
            scenes.load_video(path, **(options or {}))
        except ParameterError as err:
            if err.name in (options or {}):
                raise ParameterError(f"scenes[{k}].options.{err.name}", err.value, err.allowed) from None
            raise ParameterError(f"scenes[{k}]", entry, err.allowed if err.name == "path" else str(err)) from None
        out.append((str(path.resolve()), options))
    return tuple(out)


def _parse_repeats(spec, base: RunConfig) -> tuple[int, tuple[str, ...]]:
    if isinstance(spec, int) and not isinstance(spec, bool):
        spec = {"count": spec}
    _expect("repeats", spec, dict, "a count or a table {count, seed_keys}")
    _check_keys("repeats", spec, ("count", "seed_keys"))
    count = check_int("repeats.count", spec.get("count", 1), low=1)
    # A bench shot's noise is the sensor's and the render's Monte-Carlo noise (the larger, with
    # camera.render_noise = 'add'): a repeat draws both anew.
    keys = spec.get("seed_keys", ["seed", "render.seed"] if base.model == "bench" else ["seed"])
    if not (isinstance(keys, list) and all(isinstance(k, str) for k in keys)):
        raise ParameterError("repeats.seed_keys", keys, "a list of dotted names of integer seeds")
    if count > 1 and not keys:
        raise ParameterError("repeats.seed_keys", keys, "at least one seed for repeats to differ (else the "
                             f"{count} repeats are one point)")
    for key in keys:
        try:
            value = get_dotted(base, key)
        except ParameterError as err:
            raise ParameterError("repeats.seed_keys", key, f"a seed of the run's configuration ({err.allowed})") \
                from None
        if not key.split(".")[-1].endswith("seed") or isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError("repeats.seed_keys", key, f"an integer seed field such as seed or mask.seed (it "
                                 f"holds {value!r})")
    if len(set(keys)) != len(keys):
        raise ParameterError("repeats.seed_keys", keys, "each seed once")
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
        if pair[0] == pair[1]:
            raise ParameterError("plot.heatmaps", pair, "a pair of two different axes")
    formats = strings("formats", PlotSpec.formats)
    for fmt in formats:
        check_choice("plot.formats", fmt, ("png", "pdf", "svg"))
    spread = check_choice("plot.spread", spec.get("spread", "std"), ("std", "minmax"))
    metrics = strings("metrics", PlotSpec.metrics)
    for metric in metrics:
        # a row's numbers (optics_sim.study.rows.metrics_row): refused now, not after the study ran
        if metric not in PLOT_METRICS and not metric.startswith(("seconds.", "metrics.")):
            raise ParameterError("plot.metrics", metric, f"one of {', '.join(PLOT_METRICS)}, a seconds.<stage> or a "
                                 "metrics.<name> column")
    return PlotSpec(metrics, x, tuple(map(tuple, pairs)), spread, formats)


def _parse_base(spec, root: Path) -> RunConfig:
    """The base configuration; a video path of its scene taken from its file's folder, else the
    study's (it resolved against the working folder at run time, fingerprint included)."""
    if isinstance(spec, str):
        path = Path(spec) if Path(spec).is_absolute() else root / spec
        if not path.is_file():
            raise ParameterError("base", spec, "an inline table or the path of an existing config.toml")
        base, folder = load_toml(RunConfig, str(path)), path.parent
    else:
        base = from_dict(RunConfig, _expect("base", spec, dict, "an inline table or a config.toml path"))
        folder = root
    return dataclasses.replace(base, scene=base.scene.with_absolute_files(folder))


def _check_leaf(name: str, base: RunConfig, key: str) -> None:
    """An axis sets single settings (``noise.sigma``), not a whole table (``noise``, ``recon.options``)."""
    try:
        value = get_dotted(base, key)
    except ParameterError:
        return  # a method or scene option the base does not set: replace_dotted checks it
    if dataclasses.is_dataclass(value) or isinstance(value, dict):
        raise ParameterError(name, key, f"dotted names of single settings (such as {key}.<name>), not the "
                             f"table {key!r}")


def _overlap(a: str, b: str) -> bool:
    return a == b or a.startswith(b + ".") or b.startswith(a + ".")


def _check_dimensions(dimensions) -> None:
    """No two dimensions of the grid set one setting: the later would silently override the earlier."""
    seen: list[tuple[str, str]] = []
    for dimension in filter(None, dimensions):
        name, keys = dimension
        for key in keys:
            for other, taken in seen:
                if _overlap(key, taken):
                    where = "it twice" if other == name else f"{other} sets {taken}"
                    raise ParameterError(name, key, f"a setting that no other dimension of the study sets "
                                         f"({where})")
            seen.append((name, key))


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
    if not set(data) - {"study"}:
        raise ParameterError("study", str(source) if source else data, "a study that says what to run: at least one "
                             "of " + ", ".join(k for k in STUDY_KEYS if k != "study"))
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
            _check_leaf(f"axes.{axis.name}", base, key)
            _replace(base, key, axis.values[0], {})
    scene_entries = _parse_scenes(data["scenes"], root) if "scenes" in data else ()
    scene_keys = ("scene.name", *sorted({f"scene.options.{k}" for _, options in scene_entries for k in options or {}}))
    _check_dimensions([("scenes", scene_keys) if "scenes" in data else None,
                       ("masks", ("mask.kind",)) if "masks" in data else None,
                       ("methods", ("recon",)) if "methods" in data else None,
                       *((f"axes.{axis.name}", axis.keys) for axis in axes)])
    count, seed_keys = _parse_repeats(data.get("repeats", 1), base)
    for dimension in ("scenes", "masks", "methods"):
        if dimension in data and data[dimension] == []:
            raise ParameterError(dimension, [], "a non-empty list (leave it out to use the base's)")
    study = Study(
        name=name,
        description=description,
        base=base,
        axes=axes,
        scenes=scene_entries,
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
    if path.is_dir():
        raise ParameterError("study", str(path), "a study file (.toml), not a folder")
    if not path.is_file():
        raise ParameterError("study", str(path), "no such file")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ParameterError("study", str(path), f"not valid TOML ({err})") from None
    return parse_study(data, root=path.parent, source=path.resolve())
