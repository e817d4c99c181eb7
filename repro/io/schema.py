"""The one schema mechanism of every TOML file: a table checked against dataclasses declared with ``setting``.

Scenarios (:mod:`repro.io.config`), replay configs (:mod:`repro.io.replay_config`), sweep files
(:mod:`repro.io.sweep_config`), the claims table (:mod:`repro.io.claims_config`), the figure manifest
(:mod:`repro.io.manifest`) and ROBOTS.toml (:mod:`repro.fly.robots`) are each declared as frozen dataclasses whose
fields come from :func:`repro.core.fields.setting`. :func:`build` checks a parsed TOML table against such a class:
unknown keys, missing required keys, types, list shapes, bounds and choices, in that order, the first problem
raising :class:`~repro.errors.ConfigError`. What one table cannot say (a subject map naming every UAV once,
``start_rest_fraction < start_speed_fraction``, a path resolving to a file) is a small validator run after the
build, raising through :func:`expected` so that it reads the same.

Every message is one line in one of three forms, ``<file>`` put in front by :func:`naming`::

    <file>: <key.path>: expected <what>, got <value>
    <file>: <table>: unknown key 'x'; allowed: a, b, c
    <file>: <table>: missing required key 'x' (expected <what>)

``<key.path>`` is the dotted path of the key, list entries by index (``phases[1].offsets[2]``); ``<table>`` is left
out at the top level of a file. ``<what>`` is written from the declaration (``a number in [0, 1]``,
``an integer >= 1``, ``one of 'osqp', 'daqp'``, ``a list of 3 numbers >= 0``, ``a table``); ``<value>`` is the value
found (Python notation, cut at 60 characters).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

from repro.core.fields import is_required
from repro.errors import ConfigError
from repro.io.tomlfile import read_toml

_SHOW_CHARS = 60


def show(value) -> str:
    """A value as a message quotes it (Python notation, at most 60 characters)."""
    text = repr(value)
    return text if len(text) <= _SHOW_CHARS else text[: _SHOW_CHARS - 3] + "..."


def expected(where: str, what: str, got=None, *, found: str | None = None) -> ConfigError:
    """The error ``<where>: expected <what>, got <value>`` (raise it); ``found`` words the value instead."""
    text = f"expected {what}, got {found if found is not None else show(got)}"
    return ConfigError(f"{where}: {text}" if where else text)


def unknown(where: str, keys, allowed) -> ConfigError:
    """The error ``<where>: unknown key 'x'; allowed: a, b, c`` (raise it)."""
    keys = sorted(keys)
    text = (f"unknown key{'s' if len(keys) > 1 else ''} {', '.join(repr(k) for k in keys)}; "
            f"allowed: {', '.join(sorted(allowed))}")
    return ConfigError(f"{where}: {text}" if where else text)


def missing(where: str, key: str, what: str) -> ConfigError:
    """The error ``<where>: missing required key 'x' (expected <what>)`` (raise it)."""
    text = f"missing required key {key!r} (expected {what})"
    return ConfigError(f"{where}: {text}" if where else text)


def require_unique(values, where, what: str) -> None:
    """Raise ``<where(k)>: expected each <what> once, got <value>`` at the first repeated ``values[k]``."""
    seen = set()
    for k, v in enumerate(values):
        if v in seen:
            raise expected(where(k), f"each {what} once", v)
        seen.add(v)


@contextmanager
def naming(path: str | Path):
    """Put ``<path>: `` in front of a ConfigError raised inside, unless it already names a file first."""
    try:
        yield
    except ConfigError as exc:
        msg = str(exc)
        if msg.startswith(str(path)):
            raise
        raise ConfigError(f"{path}: {msg}") from None


def load(cls, path: str | Path, what: str):
    """Read the TOML file ``path`` (a ``what``, for the messages) and build ``cls`` from it, errors naming it."""
    data = read_toml(path, what)
    with naming(path):
        return build(cls, data)


# --------------------------------------------------------------------------------------------------
# Building


def build(cls, table, where: str = ""):
    """An instance of the dataclass ``cls`` from the TOML table ``table`` (found at key path ``where``).

    Checks unknown keys, missing required keys, then each value against its field's annotation and
    :func:`~repro.core.fields.setting` metadata; fields declared ``from_file=False`` are not keys.
    """
    if not isinstance(table, dict):
        raise expected(where, "a table", table)
    fields = _file_fields(cls)
    if extra := set(table) - set(fields):
        raise unknown(where, extra, fields)
    hints = _hints(cls)
    kwargs = {}
    for name, f in fields.items():
        key = _join(where, name)
        if name not in table:
            if is_required(f):
                raise missing(where, name, describe(hints[name], f.metadata))
            continue
        kwargs[name] = check(hints[name], table[name], key, f.metadata)
    return cls(**kwargs)


def check(tp, value, where: str, meta: typing.Mapping | None = None):
    """``value`` checked against the annotation ``tp`` and the metadata ``meta``; lists come back as tuples."""
    meta = meta or {}
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp):
        return build(tp, value, where)
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return _union(tp, value, where, meta)
    if origin is tuple:
        return _list(tp, value, where, meta)
    if origin is dict:
        if not isinstance(value, dict) or (meta.get("nonempty") and not value):
            raise expected(where, describe(tp, meta), value)
        inner = _inner(meta)
        return {k: check(typing.get_args(tp)[1], v, _join(where, k), inner) for k, v in value.items()}
    return _scalar(tp, value, where, meta)


def _list(tp, value, where: str, meta):
    if not isinstance(value, list | tuple):
        raise expected(where, describe(tp, meta), value)
    shape = meta.get("shape") or ()
    if (shape and shape[0] != -1 and len(value) != shape[0]) or (meta.get("nonempty") and not value):
        raise expected(where, describe(tp, meta), value)
    inner = _inner(meta)
    return tuple(check(typing.get_args(tp)[0], v, f"{where}[{k}]", inner) for k, v in enumerate(value))


def _union(tp, value, where: str, meta):
    members = [m for m in typing.get_args(tp) if m is not type(None)]
    for m in members:
        if _kind_accepts(m, value):
            if not _is_scalar(m):
                return check(m, value, where, meta)  # a list or table: its own, deeper message
            try:
                return check(m, value, where, meta)
            except ConfigError:
                break
    raise expected(where, describe(tp, meta), value)


def _scalar(tp, value, where: str, meta):
    choices = meta.get("choices")
    if typing.get_origin(tp) is Literal:
        choices = typing.get_args(tp)
        ok = isinstance(value, str | int | float) and not isinstance(value, bool) and value in choices
    elif tp is bool:
        ok = isinstance(value, bool)
    elif tp is int:
        ok = isinstance(value, int) and not isinstance(value, bool) and _in_bounds(value, meta)
    elif tp is float:
        ok = (isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
              and _in_bounds(value, meta))
        value = float(value) if ok else value
    elif tp is str:
        ok = isinstance(value, str) and not (meta.get("nonempty") and not value.strip())
    else:
        raise TypeError(f"unsupported schema type {tp}")  # a programming error, not user input
    if not ok or (choices is not None and value not in choices):
        raise expected(where, describe(tp, meta), value)
    return value


def _in_bounds(x, meta) -> bool:
    return all(b is None or ok(x, b) for b, ok in (
        (meta.get("gt"), lambda x, b: x > b), (meta.get("ge"), lambda x, b: x >= b),
        (meta.get("lt"), lambda x, b: x < b), (meta.get("le"), lambda x, b: x <= b)))


def _kind_accepts(tp, value) -> bool:
    """Whether ``value`` is of the TOML kind of ``tp`` (a string for a string, a number for a number, ...)."""
    if tp is Any:
        return True
    if isinstance(value, bool):
        return tp is bool
    if typing.get_origin(tp) is Literal:
        return any(type(a) is type(value) for a in typing.get_args(tp))
    if tp is int:
        return isinstance(value, int)
    if tp is float:
        return isinstance(value, int | float)
    if tp is str:
        return isinstance(value, str)
    if typing.get_origin(tp) is tuple:
        return isinstance(value, list | tuple)
    if dataclasses.is_dataclass(tp) or typing.get_origin(tp) is dict:
        return isinstance(value, dict)
    return False


def _is_scalar(tp) -> bool:
    return not (typing.get_origin(tp) in (tuple, dict) or dataclasses.is_dataclass(tp) or tp is Any)


def _inner(meta):
    """The metadata of a list's entries: the shape one level down; ``nonempty`` was the list's own."""
    shape = meta.get("shape")
    return {**meta, "shape": shape[1:] if shape else None, "nonempty": False}


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


@functools.cache
def _hints(cls) -> dict:
    return typing.get_type_hints(cls)


def file_keys(cls) -> tuple[str, ...]:
    """The keys a table of ``cls`` may hold (its fields, less those the loader fills in)."""
    return tuple(_file_fields(cls))


@functools.cache
def _file_fields(cls) -> dict:
    return {f.name: f for f in dataclasses.fields(cls) if f.metadata.get("from_file", True)}


# --------------------------------------------------------------------------------------------------
# Describing what is expected


def describe(tp, meta: typing.Mapping | None = None) -> str:
    """What ``tp`` with ``meta`` expects, in words: ``a number in [0, 1]``, ``a list of 3 numbers >= 0``, ..."""
    meta = meta or {}
    origin = typing.get_origin(tp)
    if tp is Any:
        return "a value"
    if dataclasses.is_dataclass(tp):
        return "a table"
    if origin in (typing.Union, types.UnionType):
        members = [m for m in typing.get_args(tp) if m is not type(None)]
        if set(members) == {int, float}:
            return describe(float, meta)
        return " or ".join(describe(m, meta) for m in members)
    if origin is tuple:
        shape = meta.get("shape") or ()
        n = f"{shape[0]} " if shape and shape[0] != -1 else ""
        empty = "non-empty " if meta.get("nonempty") else ""
        return f"a {empty}list of {n}{_plural(describe(typing.get_args(tp)[0], _inner(meta)))}"
    if origin is dict:
        return f"a table of {_plural(describe(typing.get_args(tp)[1], _inner(meta)))}"
    if origin is Literal:
        args = typing.get_args(tp)
        return repr(args[0]) if len(args) == 1 else "one of " + ", ".join(repr(a) for a in args)
    if meta.get("choices") is not None:
        return "one of " + ", ".join(repr(a) for a in meta["choices"])
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a non-empty string" if meta.get("nonempty") else "a string"
    if tp is int:
        return " ".join(filter(None, ("an integer", _range(meta, integer=True))))
    if tp is float:
        return " ".join(filter(None, ("a number", _range(meta, integer=False))))
    raise TypeError(f"unsupported schema type {tp}")


def _range(meta, integer: bool) -> str:
    gt, ge, lt, le = (meta.get(k) for k in ("gt", "ge", "lt", "le"))
    lo, hi = (gt if gt is not None else ge), (lt if lt is not None else le)
    if lo is not None and hi is not None:
        if integer and ge is not None and le is not None:
            return f"in {_num(ge)}..{_num(le)}"
        return f"in {'(' if gt is not None else '['}{_num(lo)}, {_num(hi)}{')' if lt is not None else ']'}"
    if lo is not None:
        return f"{'>' if gt is not None else '>='} {_num(lo)}"
    if hi is not None:
        return f"{'<' if lt is not None else '<='} {_num(hi)}"
    return ""


def _num(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _plural(phrase: str) -> str:
    """``a number >= 0`` -> ``numbers >= 0``; ``true or false`` -> ``values: true or false``."""
    for article in ("a ", "an "):
        if phrase.startswith(article):
            words = phrase[len(article):].split(" ")
            noun = 1 if words[0] == "non-empty" and len(words) > 1 else 0
            words[noun] += "s"
            return " ".join(words)
    return f"values, each {phrase}"
