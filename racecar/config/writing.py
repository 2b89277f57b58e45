"""`to_toml`: a table written back as TOML text, for the config files that the HIL simulator,
the sweeps and the tests hand to the daemon. Plain text out; nothing is validated here.
"""

from __future__ import annotations

import enum
import json
import math
from collections.abc import Mapping
from typing import Any

from racecar.errors import ConfigError


def to_toml(table: Mapping[str, Any]) -> str:
    """A table (scalars, lists, nested tables, arrays of tables) as TOML text."""
    lines: list[str] = []
    sections: list[str] = []

    def is_table_array(value: Any) -> bool:
        return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)

    def write(t: Mapping[str, Any], prefix: str) -> None:
        out = lines if not prefix else sections
        for key, value in t.items():
            if not isinstance(value, Mapping) and not is_table_array(value):
                out.append(f"{key} = {_toml_value(value)}")
        for key, value in t.items():
            if isinstance(value, Mapping):
                sections.append(f"\n[{prefix}{key}]")
                write(value, f"{prefix}{key}.")
            elif is_table_array(value):
                for item in value:
                    sections.append(f"\n[[{prefix}{key}]]")
                    write(item, f"{prefix}{key}.")

    write(table, "")
    return "\n".join(lines + sections) + "\n"


def _toml_value(value: Any) -> str:
    if isinstance(value, enum.Enum):
        return _toml_value(value.value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise ConfigError(f"cannot write {value!r} as TOML")
