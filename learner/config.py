"""Typed configs: every component's config is a dataclass, loaded from a TOML table with clear errors.

Shared by both sides (the harness may import learner; the learner never imports the harness).
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


def from_dict(cls: type[T], raw: dict[str, Any], where: str = "") -> T:
    """Build dataclass `cls` from a mapping: nested dataclasses recurse, lists become tuples where the
    field is a tuple, and an unknown key is an error that names it (a typo is never silently ignored)."""
    where = where or cls.__name__
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(raw) - names)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; known: {sorted(names)}")
    kwargs = {}
    for name, value in raw.items():
        hint = hints[name]
        nested = _dataclass_in(hint)
        if nested is not None and isinstance(value, dict):
            value = from_dict(nested, value, f"{where}.{name}")
        elif isinstance(value, list) and _is_tuple(hint):
            value = tuple(value)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except TypeError as e:
        raise ValueError(f"{where}: {e}") from e


def from_toml(cls: type[T], path: str | Path, table: str | None = None) -> T:
    """Load `cls` from a TOML file, or from one of its tables."""
    path = Path(path)
    with path.open("rb") as fh:
        raw = tomllib.load(fh)
    if table is not None:
        if table not in raw:
            raise ValueError(f"{path}: no [{table}] table")
        raw = raw[table]
    return from_dict(cls, raw, f"{path}" + (f" [{table}]" if table else ""))


def _dataclass_in(hint: Any) -> type | None:
    for t in (hint, *typing.get_args(hint)):
        if dataclasses.is_dataclass(t):
            return t
    return None


def _is_tuple(hint: Any) -> bool:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_is_tuple(a) for a in typing.get_args(hint))
    return origin is tuple or hint is tuple
