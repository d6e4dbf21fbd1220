"""Artefacts computed once per configuration and reused (calibrations, traced relay data).

Kept in memory within a process and, when a cache folder is set, pickled to disk so
that the workers of a study and its later resumptions share them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

from . import io
from .config import config_hash

ARTIFACT_DIR_ENV = "OPTICS_SIM_ARTIFACT_DIR"
"""Where :func:`artifact_cache` keeps its files; set by :func:`optics_sim.study.run_study` for its workers."""

_MEMORY: dict[str, Any] = {}


def artifact_key(key_config, name: str = "artifact") -> str:
    """The cache key of ``key_config`` (a configuration dataclass or a JSON-able value)."""
    if dataclasses.is_dataclass(key_config):
        digest = config_hash(key_config)
    else:
        text = json.dumps(key_config, sort_keys=True, separators=(",", ":"), default=str)
        digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    return f"{name}-{digest}"


def artifact_cache(
    key_config, build_fn: Callable[[], Any], *, name: str = "artifact", cache_dir: str | Path | None = None
):
    """Return ``build_fn()``, computed once per ``key_config`` and reused.

    Within a process the value is kept in memory; across processes (the workers of a
    study, later resumptions) it is pickled to ``cache_dir/<name>-<hash>.pkl``. A file
    lock makes concurrent workers wait for the first builder instead of repeating it.

    Parameters
    ----------
    key_config : dataclass or JSON-able value
        What the artefact depends on, e.g. the bench sub-configuration; its hash is the key.
    build_fn : callable
        Builds the artefact; its result must pickle (numpy arrays and dataclasses do,
        Dr.Jit arrays are rebuilt from numpy).
    name : str
        Kind of artefact, part of the file name (``"relay"``, ``"calibration"``).
    cache_dir : path, optional
        Default ``$OPTICS_SIM_ARTIFACT_DIR`` (set by :func:`run_study` to
        ``<study folder>/artifacts``); when neither is set, memory only.
    """
    key = artifact_key(key_config, name)
    if key in _MEMORY:
        return _MEMORY[key]
    folder = cache_dir if cache_dir is not None else os.environ.get(ARTIFACT_DIR_ENV)
    if not folder:
        _MEMORY[key] = build_fn()
        return _MEMORY[key]
    from filelock import FileLock  # portable (POSIX and Windows)

    path = Path(folder) / f"{key}.pkl"
    path.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(path.with_suffix(".lock")):
        if path.is_file():
            value = pickle.loads(path.read_bytes())
        else:
            value = build_fn()
            with io.atomic_path(path) as tmp:
                tmp.write_bytes(pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))
    _MEMORY[key] = value
    return value
