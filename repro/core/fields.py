"""Declaring the keys of a file: dataclass fields that carry their checks as metadata.

Every file the toolkit reads (scenarios, replay configs, sweeps, the claims table, the figure manifest, ROBOTS.toml)
is declared as frozen dataclasses whose fields are made by :func:`setting`. The annotation gives the type; the
metadata gives the shape of nested lists, bounds on every number, allowed choices and a short doc. This module only
*declares*: it holds no checks and reads no file, so the numerical core can import the declarations (the scenario
dataclasses of :mod:`repro.core.scenario`). The builder that checks a TOML table against them is
:func:`repro.io.schema.build`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import field
from typing import Any


def setting(default: Any = dataclasses.MISSING, *, shape: tuple[int, ...] | None = None, gt: float | None = None,
            ge: float | None = None, lt: float | None = None, le: float | None = None,
            choices: tuple | None = None, nonempty: bool = False, from_file: bool = True, doc: str = ""):
    """A dataclass field with its checks: no ``default`` means the key is required.

    Parameters
    ----------
    default : optional
        The value when the key is absent; lists are frozen to tuples, a dict becomes a default factory.
    shape : tuple of int, optional
        Lengths of nested lists, outermost first; -1 is any length (``(-1, 3)``: rows of 3 numbers).
    gt, ge, lt, le : float, optional
        Bounds on the number, or on every number of a list: ``>``, ``>=``, ``<``, ``<=``.
    choices : tuple, optional
        The values allowed (a ``Literal`` annotation says the same for strings).
    nonempty : bool
        A string must hold more than blanks; a list or table must hold at least one entry.
    from_file : bool
        False for a field the loader fills in (e.g. the file name): it is not a key of the file.
    doc : str
        What the key means, with its unit.
    """
    meta = {"shape": shape, "gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices, "nonempty": nonempty,
            "from_file": from_file, "doc": doc}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    if isinstance(default, dict):
        return field(default_factory=lambda: dict(default), metadata=meta)
    return field(default=freeze(default), metadata=meta)


def freeze(value):
    """Nested lists as nested tuples (the frozen dataclasses hold no mutable lists)."""
    if isinstance(value, list | tuple):
        return tuple(freeze(v) for v in value)
    return value


def is_required(f: dataclasses.Field) -> bool:
    """Whether the field has no default (its key must be in the file)."""
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
