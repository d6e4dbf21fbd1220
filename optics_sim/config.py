"""Typed configuration objects that round-trip through TOML and hash stably.

Every physical component keeps its own dataclass next to its model (the DMD in
``dmd.py``, the galvo in ``galvo.py``, ...). This module holds the machinery they
share: conversion to and from plain dicts, TOML files, dotted-name overrides (used
by sensitivity studies) and a configuration hash saved with every output.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import tomli_w

from physics._validate import ParameterError

C = TypeVar("C")


def to_dict(config) -> dict[str, Any]:
    """Return a dataclass as nested plain dicts (tuples become lists, None is dropped)."""
    out = {}
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if value is None:
            continue
        if dataclasses.is_dataclass(value):
            value = to_dict(value)
        elif isinstance(value, tuple):
            value = [to_dict(v) if dataclasses.is_dataclass(v) else v for v in value]
        out[field.name] = value
    return out


def _coerce(name: str, tp, value):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        non_none = [a for a in args if a is not type(None)]
        for candidate in non_none:
            try:
                return _coerce(name, candidate, value)
            except (ParameterError, TypeError, ValueError):
                continue
        raise ParameterError(name, value, f"expected {tp}")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ParameterError(name, value, f"expected a table of {tp.__name__} fields")
        return from_dict(tp, value, prefix=name + ".")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ParameterError(name, value, "expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(name, args[0], v) for v in value)
        if len(args) != len(value):
            raise ParameterError(name, value, f"expected a list of {len(args)} values")
        return tuple(_coerce(name, a, v) for a, v in zip(args, value, strict=True))
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ParameterError(name, value, "expected a table")
        return dict(value)
    if origin is typing.Literal:
        if value not in args:
            raise ParameterError(name, value, "must be one of " + ", ".join(map(repr, args)))
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(name, value, "expected a number")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
            raise ParameterError(name, value, "expected an integer")
        return int(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ParameterError(name, value, "expected true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ParameterError(name, value, "expected a string")
        return value
    return value


def from_dict(cls: type[C], data: dict[str, Any], *, prefix: str = "") -> C:
    """Build dataclass ``cls`` from a nested dict, rejecting unknown keys by dotted name."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - names)
    if unknown:
        key = prefix + unknown[0]
        raise ParameterError(
            key,
            data[unknown[0]],
            f"unknown key; {prefix.rstrip('.') or cls.__name__} takes " + ", ".join(sorted(names)),
        )
    required = [f.name for f in dataclasses.fields(cls) if f.init and f.default is dataclasses.MISSING
                and f.default_factory is dataclasses.MISSING]
    missing = [k for k in required if k not in data]
    if missing:
        raise ParameterError(prefix + missing[0], None, f"required: {prefix.rstrip('.') or cls.__name__} needs "
                             + ", ".join(required))
    kwargs = {k: _coerce(prefix + k, hints[k], v) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ParameterError as err:
        name = _under(prefix, err.name, names)
        if name == err.name:
            raise
        # A dataclass validated itself by its own names: a file's [sensor] pitch_um read as
        # "pitch_um", which [bench.dmd] has too; report the dotted one, as --set does.
        raise ParameterError(name, err.value, err.allowed) from None


def _under(prefix: str, name: str, fields: set[str]) -> str:
    """The dotted name of ``name``, which a dataclass at ``prefix`` raised: its own field
    (``pitch_um``), or its section's (``galvo.sine_duty`` under ``bench.galvo.``)."""
    parts = prefix.rstrip(".").split(".") if prefix else []
    for k in range(len(parts)):
        if name.startswith(".".join(parts[k:]) + "."):
            return ".".join([*parts[:k], name])
    return prefix + name if name.partition(".")[0] in fields else name


def replace_dotted(config: C, dotted: str, value, *, _prefix: str = "") -> C:
    """Return a copy of ``config`` with the field at ``dotted`` (e.g. ``"sensor.read_noise_e"``) set.

    A name may go on into a table field (``"recon.options.iterations"``): the key is set
    in a copy of the table. The changed dataclasses validate themselves again.
    """
    head, _, rest = dotted.partition(".")
    names = {f.name for f in dataclasses.fields(config)}
    full = _prefix + dotted
    if head not in names:
        raise ParameterError(full, value, f"unknown key {head!r}; allowed: " + ", ".join(sorted(names)))
    if rest:
        child = getattr(config, head)
        if isinstance(child, dict):
            return dataclasses.replace(config, **{head: _replace_in_table(child, rest, value)})
        if not dataclasses.is_dataclass(child):
            raise ParameterError(full, value, f"{head!r} has no sub-keys")
        return dataclasses.replace(config, **{head: replace_dotted(child, rest, value, _prefix=_prefix + head + ".")})
    hint = typing.get_type_hints(type(config))[head]
    try:
        return dataclasses.replace(config, **{head: _coerce(full, hint, value)})
    except ParameterError as err:
        if err.name == full or err.name.startswith(full + "."):
            raise
        # A dataclass validated itself with its own field name; report the dotted one.
        raise ParameterError(full, value, err.allowed) from None


def _replace_in_table(table: dict, dotted: str, value) -> dict:
    head, _, rest = dotted.partition(".")
    if rest:
        child = table.get(head, {})
        value = _replace_in_table(child if isinstance(child, dict) else {}, rest, value)
    return {**table, head: value}


def get_dotted(config, dotted: str):
    """Return the value at a dotted name (into table fields too, as :func:`replace_dotted`)."""
    value = config
    for part in dotted.split("."):
        if isinstance(value, dict) and part in value:
            value = value[part]
        elif dataclasses.is_dataclass(value) and hasattr(value, part):
            value = getattr(value, part)
        else:
            raise ParameterError(dotted, None, f"unknown key {part!r}")
    return value


def require_derived(name: str, value, source: str):
    """``value`` of a setting that a bench setup derives (``optics_sim.bench.setup``), else a ParameterError.

    Standalone use of a component (a tracer, a render engine, a drive) must set it itself.
    """
    if value is None:
        raise ParameterError(name, None, f"a value: set it, or let a bench setup derive it from {source}")
    return value


def config_hash(config) -> str:
    """Return a short stable hash of a configuration (sorted JSON of its dict form)."""
    return dict_hash(to_dict(config))


def dict_hash(data: dict) -> str:
    """The short stable hash of a configuration's dict form (:func:`config_hash`)."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def dump_toml(config) -> str:
    """Return the TOML text of a configuration."""
    return tomli_w.dumps(to_dict(config))


def load_toml(cls: type[C], path_or_text: str | Path) -> C:
    """Read a configuration of type ``cls`` from a TOML file path or TOML text."""
    path = (
        Path(path_or_text)
        if not str(path_or_text).lstrip().startswith(("[", "#")) and "\n" not in str(path_or_text)
        else None
    )
    if path is not None:
        if not path.is_file():
            raise ParameterError("config", str(path), "no such file")
        text = path.read_text()
    else:
        text = str(path_or_text)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ParameterError("config", str(path_or_text)[:80], f"not valid TOML ({err})") from None
    return from_dict(cls, data)
