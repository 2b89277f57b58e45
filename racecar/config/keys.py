"""How a config key is declared and checked: `param`, `parse_section`, `schema`.

A section is a frozen dataclass whose fields are declared with `param(...)`: a default, an
allowed range or set of choices, and a one-line description with the unit in the key's name
(`desired_distance_m`, `front_cone_deg`). `parse_section` checks a TOML table against it:
unknown keys, wrong types and out-of-range values are `ConfigError`s that name the dotted key,
the value and what is allowed. Downstream code takes the dataclasses, never a dict.

`schema()` lists every key with its type and bounds, so tests can generate a bad value for each
key from the schema instead of hand-picking a few, and the docs' reference is generated from it.

Owns the machinery only: the sections themselves are `racecar.config.sections`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

from racecar.errors import ConfigError

T = TypeVar("T")


class Options(Mapping[str, Any]):
    """A table passed through unchecked (a controller's own options): read-only, hashable,
    equal to any mapping with the same items. Nested tables are `Options` too."""

    __slots__ = ("_items",)

    def __init__(self, table: Mapping[str, Any] | None = None) -> None:
        self._items = {k: (Options(v) if isinstance(v, Mapping) else v)
                       for k, v in (table or {}).items()}

    def __getitem__(self, key: str) -> Any:
        return self._items[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Mapping) and dict(self._items) == dict(other)

    def __hash__(self) -> int:
        return hash(repr(sorted(self._items.items(), key=lambda kv: kv[0])))

    def __repr__(self) -> str:
        return f"Options({self._items!r})"

def param(default: Any, *, lo: float | None = None, hi: float | None = None,
          doc: str = "") -> Any:
    """Declare a config key: its default, inclusive numeric bounds and a description."""
    return field(default=default, metadata={"lo": lo, "hi": hi, "doc": doc})


@dataclass(frozen=True, slots=True)
class KeySpec:
    """One key of the schema, as `schema()` reports it."""

    key: str  # dotted, e.g. "lidar.port"
    type: Any  # bool, int, float, str, an Enum class, or tuple[float, ...]
    default: Any
    lo: float | None
    hi: float | None
    doc: str


def _fields(cls: type) -> Iterator[tuple[dataclasses.Field[Any], Any]]:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        yield f, hints[f.name]


def _is_section(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _check_value(key: str, tp: Any, value: Any, lo: float | None, hi: float | None) -> Any:
    """Return `value` converted to `tp`, or raise ConfigError naming `key`."""
    if tp is Options:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key} = {value!r}: must be a table")
        return Options(value)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        choices = [m.value for m in tp]
        if value not in choices:
            raise ConfigError(f"{key} = {value!r}: must be one of {', '.join(map(repr, choices))}")
        return tp(value)
    origin = typing.get_origin(tp)
    if origin is tuple:
        (item_tp, _ellipsis) = typing.get_args(tp)
        if not isinstance(value, list):
            raise ConfigError(f"{key} = {value!r}: must be a list")
        return tuple(_check_value(f"{key}[{i}]", item_tp, v, lo, hi) for i, v in enumerate(value))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} = {value!r}: must be true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} = {value!r}: must be a string")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} = {value!r}: must be an integer")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} = {value!r}: must be a number")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key} = {value!r}: must be a finite number")
    else:  # pragma: no cover - a schema bug, not bad input
        raise TypeError(f"{key}: unsupported config type {tp!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(f"{key} = {value!r}: must be between {lo} and {hi}")
    return value


def parse_section(cls: type[T], table: Mapping[str, Any], where: str = "") -> T:
    """Build section `cls` from a TOML table; `where` is the dotted prefix used in errors."""
    prefix = f"{where}." if where else ""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: must be a table")
    specs = dict((f.name, (f, tp)) for f, tp in _fields(cls))
    unknown = sorted(set(table) - set(specs))
    if unknown:
        raise ConfigError(f"{prefix}{unknown[0]}: unknown key (known: {', '.join(sorted(specs))})")
    values: dict[str, Any] = {}
    for name, value in table.items():
        f, tp = specs[name]
        if _is_section(tp):
            values[name] = parse_section(tp, value, f"{prefix}{name}")
        else:
            values[name] = _check_value(f"{prefix}{name}", tp, value, f.metadata.get("lo"),
                                        f.metadata.get("hi"))
    return cls(**values)


def schema(cls: type, where: str = "") -> Iterator[KeySpec]:
    """Every key of `cls` (recursing into sections), with its type, default and bounds."""
    prefix = f"{where}." if where else ""
    for f, tp in _fields(cls):
        if _is_section(tp):
            yield from schema(tp, f"{prefix}{f.name}")
        else:
            yield KeySpec(f"{prefix}{f.name}", tp, f.default, f.metadata.get("lo"),
                          f.metadata.get("hi"), f.metadata.get("doc", ""))
