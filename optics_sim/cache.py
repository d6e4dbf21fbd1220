"""Artefacts computed once per configuration and reused (calibrations, traced relay data).

Kept in memory within a process and, when a cache folder is set, pickled to disk so
that the workers of a study and its later resumptions share them; the workers of a Ray
cluster, which share no folder, share them through an :class:`ArtifactStore` instead
(:func:`use_store`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pickle
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from . import io
from .config import config_hash

ARTIFACT_DIR_ENV = "OPTICS_SIM_ARTIFACT_DIR"
"""Where :func:`artifact_cache` keeps its files; set by :func:`optics_sim.study.run_study` for its workers."""

_MEMORY: dict[str, Any] = {}
_STORE = None
BUILT: list[str] = []
"""Keys of the artefacts this process built (not reused), in order; a study row reports its own."""


class ArtifactStore(Protocol):
    """Artefacts shared by processes without a common folder (a Ray actor implements it).

    ``claim(key)`` is true for the one caller that should build a missing artefact (and
    again once ``lease_s`` has passed without its ``put``, so that a crashed builder does
    not block the others); ``release(key)`` gives a claim back after a failed build.
    """

    def get(self, key: str) -> bytes | None: ...

    def claim(self, key: str) -> bool: ...

    def put(self, key: str, value: bytes) -> None: ...

    def release(self, key: str) -> None: ...


def use_store(store: ArtifactStore | None, *, poll_s: float = 0.2) -> None:
    """Share this process's artefacts through ``store`` (before any folder); None stops it.

    ``store`` is an :class:`ArtifactStore` or a Ray actor handle of one.
    """
    global _STORE
    _STORE = None if store is None else (store, poll_s)


def _from_store(key: str, build_fn: Callable[[], Any]):
    store, poll_s = _STORE

    def call(name, *args):
        method = getattr(store, name)
        if hasattr(method, "remote"):  # a Ray actor's method
            import ray

            return ray.get(method.remote(*args))
        return method(*args)

    while True:
        data = call("get", key)
        if data is not None:
            return pickle.loads(data)
        if call("claim", key):
            try:
                value = _build(key, build_fn)
            except BaseException:
                call("release", key)
                raise
            call("put", key, pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))
            return value
        time.sleep(poll_s)  # another process is building it


def _build(key: str, build_fn: Callable[[], Any]):
    value = build_fn()
    BUILT.append(key)
    return value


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
    With a store (:func:`use_store`), the store replaces the folder.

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
    if _STORE is not None:
        _MEMORY[key] = _from_store(key, build_fn)
        return _MEMORY[key]
    folder = cache_dir if cache_dir is not None else os.environ.get(ARTIFACT_DIR_ENV)
    if not folder:
        _MEMORY[key] = _build(key, build_fn)
        return _MEMORY[key]
    from filelock import FileLock  # portable (POSIX and Windows)

    path = Path(folder) / f"{key}.pkl"
    path.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(path.with_suffix(".lock")):
        if path.is_file():
            value = pickle.loads(path.read_bytes())
        else:
            value = _build(key, build_fn)
            with io.atomic_path(path) as tmp:
                tmp.write_bytes(pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))
    _MEMORY[key] = value
    return value
