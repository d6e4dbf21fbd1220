"""Running a study: every point not yet in the study folder, one part file per finished point.

Output folder::

    study.json          the parsed study and its point plan (key and parameters)
    parts/<key>.json    one row per finished point, written atomically when it ends
    results.parquet     the consolidated table (rebuilt from ``parts/``)
    results.csv         the same, as CSV (lists and tables as JSON text)
    artifacts/          per-optical-configuration artefacts (:func:`optics_sim.cache.artifact_cache`)

``parts/`` is the durable record: a kill at any moment loses at most the points in
flight, and a restart skips every key that has a part file.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
import time
from pathlib import Path

from physics._validate import ParameterError, check_choice, check_int

from .. import io
from ..cache import ARTIFACT_DIR_ENV
from ..config import to_dict
from ..provenance import code_fingerprint
from .executors import EXECUTORS, default_workers, local_rows, ray_rows
from .results import consolidate, part_path, read_parts, remove_stale_temporaries, set_aside_points_not_in
from .rows import relabel
from .spec import Point, Study, load_study

CONSOLIDATE_EVERY_S = 10.0


LOCK = ".study.lock"
"""The lock file a running study holds in its folder (:func:`_study_lock`)."""


@contextlib.contextmanager
def _study_lock(out_dir: Path):
    """Hold the study folder's lock while the study runs: a second study in the same folder is
    refused (both ran every point, and an edit's set-aside could move the other's rows)."""
    from filelock import FileLock, Timeout

    lock = FileLock(out_dir / LOCK)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise ParameterError("out_dir", str(out_dir), "a study folder that no other optics-sim study is running "
                             "in: one is (wait for it, or choose another folder)") from None
    try:
        yield
    finally:
        lock.release()


def _claim_folder(out_dir: Path, study: Study) -> list[str] | None:
    """Refuse a folder that holds another study (or anything else); an edited version of the same study is fine.

    Returns the point keys of the study the folder held, None for a new folder.
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise ParameterError("out_dir", str(out_dir), "a folder, not an existing file")
    saved = out_dir / "study.json"
    previous = None
    if saved.is_file():
        try:
            held = json.loads(saved.read_text())
            name, previous = held.get("name"), [p["key"] for p in held.get("points", [])]
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError, KeyError, TypeError):
            raise ParameterError("out_dir", str(out_dir), "a study folder whose study.json is readable (this one is "
                                 "damaged: restore it, or choose another folder)") from None
        if name != study.name:
            raise ParameterError("out_dir", str(out_dir), f"a folder of study {study.name!r} (or a new one): it holds "
                                 f"study {name!r}; a folder holds one study")
    elif out_dir.is_dir() and any(p.name != LOCK for p in out_dir.iterdir()):
        raise ParameterError("out_dir", str(out_dir), "a new or empty folder, or one of this study: it holds other "
                             "files")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ParameterError("out_dir", str(out_dir), f"a folder that can be created ({err.strerror})") from None
    return previous


def _write_shared(out_dir: Path, finished: dict, key: str, shared: dict) -> int:
    """Write the rows of the repeats that share point ``key``'s run (its row, their grid
    coordinates; ``repeat_of`` names it), if it has finished; returns how many."""
    if key not in finished:
        return 0
    for point in shared.get(key, ()):
        # its row, which cost nothing more: a sum of the table's wall_seconds counts each run once
        row = {**relabel(finished[key], point), "key": point.key, "repeat_of": key, "wall_seconds": 0.0}
        if finished.get(point.key) != row:
            io.write_json(part_path(out_dir, point.key), row)
            finished[point.key] = row
    return len(shared.get(key, ()))


def plan(study: Study, points: list[Point]) -> dict:
    """The JSON description of a study written to ``study.json`` (read by the plots)."""
    return {
        "name": study.name,
        "description": study.description,
        "source": str(study.source) if study.source else None,
        "base": to_dict(study.base),
        "axes": [{"keys": list(a.keys), "values": list(a.values), "log": a.log} for a in study.axes],
        "scenes": [{"name": name, "options": options} for name, options in study.scenes],
        "masks": list(study.masks),
        "methods": [to_dict(m) for m in study.methods],
        "repeats": study.repeats,
        "seed_keys": list(study.seed_keys),
        "plot": to_dict(study.plot),
        "points": [{"key": p.key, "index": p.index, "params": p.params, **({"repeat_of": p.repeat_of}
                                                                          if p.repeat_of else {})} for p in points],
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
        ``points`` (in the grid), ``skipped`` (already finished), ``ran``, ``shared``
        (repeats whose seeds change nothing, given their run's row: :attr:`Point.repeat_of`), ``ok``,
        ``failed`` (over the whole grid), ``set_aside`` and ``restored`` (points an edit of
        the study took out of the grid or brought back, :func:`set_aside_points_not_in`),
        ``other_code`` (finished points kept whose rows another version of the toolkit's code
        computed: ``versions.code``, :func:`~optics_sim.provenance.code_fingerprint`; delete
        their part files to run them again), ``seconds``, ``results`` and ``csv`` paths.
    """
    study = path if isinstance(path, Study) else load_study(path)
    check_choice("executor", executor, EXECUTORS)
    if executor == "ray" and workers is not None:
        raise ParameterError("workers", workers, "none with Ray, which runs a task per CPU it has (or a local "
                             "executor for worker processes)")
    if executor == "local" and ray_address is not None:
        raise ParameterError("ray_address", ray_address, "none with the local executor (or executor = 'ray')")
    workers = check_int("workers", workers if workers is not None else default_workers(), low=1)
    main = getattr(sys.modules.get("__main__"), "__file__", None)
    if executor == "local" and workers > 1 and main is not None and not Path(main).is_file():
        # spawned workers start by running the main script again; every point failed as "worker died"
        raise ParameterError("workers", workers, f"1 when the main script is {main!r}, which worker processes "
                             "cannot read again (or run the study from a script file)")
    out_dir = Path(out_dir)
    points = study.points()
    previous = _claim_folder(out_dir, study)
    with _study_lock(out_dir):
        remove_stale_temporaries(out_dir)
        keys = [p.key for p in points]
        aside, restored = set_aside_points_not_in(out_dir, set(keys))
        io.write_json(out_dir / "study.json", plan(study, points))
        if study.source is not None:
            io.write_text(out_dir / "study.toml", study.source.read_text())
        finished = read_parts(out_dir)
        relabelled = 0
        for point in points:
            # an edited study (an axis added, values reordered) keeps a run whose configuration
            # is unchanged; its grid columns come from the new plan
            if point.key in finished and (row := relabel(finished[point.key], point)) != finished[point.key]:
                io.write_json(part_path(out_dir, point.key), row)
                finished[point.key] = row
                relabelled += 1
        todo = [p for p in points if p.repeat_of is None
                and (p.key not in finished or (retry_failed and finished[p.key]["status"] != "ok"))]
        code, running = code_fingerprint(), {p.key for p in todo}
        shared = {}
        for point in points:
            if point.repeat_of is not None:
                shared.setdefault(point.repeat_of, []).append(point)
        for key in shared.keys() - running:  # a resumed study whose repeats' run had finished
            _write_shared(out_dir, finished, key, shared)
        stale = sum(1 for p in points if p.repeat_of is None and p.key in finished and p.key not in running
                    and finished[p.key].get("versions.code") != code)
        if todo or relabelled or previous != keys:
            shutil.rmtree(out_dir / "plots", ignore_errors=True)  # figures of other rows than these
            if finished:  # the table of this plan's rows from the start: a killed run's was stale until its next
                consolidate(out_dir)
        keep = study.keep_outputs
        os.environ[ARTIFACT_DIR_ENV] = str((out_dir / "artifacts").resolve())
        if executor == "ray":
            rows = ray_rows(todo, str(out_dir.resolve()), keep, ray_address)
        else:
            rows = local_rows(todo, str(out_dir.resolve()), keep, min(workers, max(len(todo), 1)))
        from tqdm.auto import tqdm

        started = last = time.perf_counter()
        try:
            with tqdm(total=len(points), initial=len(points) - len(todo) - sum(len(shared.get(p.key, ()))
                                                                               for p in todo),
                      desc=study.name, unit="point", disable=not progress, dynamic_ncols=True) as bar:
                for row in rows:
                    io.write_json(part_path(out_dir, row["key"]), row)
                    finished[row["key"]] = row
                    bar.update(1 + _write_shared(out_dir, finished, row["key"], shared))
                    if row["status"] != "ok":
                        bar.write(f"point {row['point']} ({row['key']}) failed: {row['error']}")
                    if time.perf_counter() - last > CONSOLIDATE_EVERY_S:
                        consolidate(out_dir)
                        last = time.perf_counter()
        finally:  # an interrupted study's table holds what finished
            parquet, csv_path = consolidate(out_dir)
        statuses = [finished[p.key]["status"] for p in points if p.key in finished]
        return {
            "study": study.name,
            "out_dir": str(out_dir),
            "points": len(points),
            "skipped": len(points) - len(todo) - sum(len(v) for v in shared.values()),
            "ran": len(todo),
            "shared": sum(len(v) for v in shared.values()),
            "ok": statuses.count("ok"),
            "failed": len(statuses) - statuses.count("ok"),
            "set_aside": len(aside),
            "restored": len(restored),
            "other_code": stale,
            "seconds": time.perf_counter() - started,
            "results": str(parquet),
            "csv": str(csv_path),
        }
