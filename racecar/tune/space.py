"""The search space of `racecar tune`: a TOML file naming config keys and their ranges.

    [trial]                          # what each trial runs (all optional; these are the defaults)
    sweep_count = 100                # runs of the randomized safety sweep, the same every trial
    sweep_seed = 1
    suite_trials = 1                 # noise seeds per row of Tables II and III
    suite_rows = []                  # only these rows of the seed suite, by name; [] = every row

    [keys]                           # dotted config keys, as in config.toml
    steering.max_rate_per_s = { float = [1.5, 6.0] }
    steering.min_lookahead_m = { log = [0.1, 1.0] }        # float on a log scale
    wall_follow.fit = { choice = ["ols", "tls"] }
    pid.kp = { float = [0.5, 3.0], step = 0.1 }            # int = [lo, hi] for integer keys
    drive.controller_options.bubble_m = { float = [0.3, 0.8] }   # a controller's option

A trial's config is the `best` preset written out key by key under `preset = "custom"`, over
the base config's other sections (the car, the task), with the trial's values on top, and it
goes through `racecar.config.parse_config` like any config file. So every range end and choice
is checked with the loader when the space is read, and an error is one line naming the key.

This module owns the space format, trial configs and their TOML snippet and diff. It runs
nothing (`racecar.tune.objective`) and knows nothing of Optuna (`racecar.tune.study`).
"""

from __future__ import annotations

import copy
import enum
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from racecar.config import Config, ConfigError, load_file, parse_config, schema, to_toml
from racecar.config.presets import Preset, preset_values

KINDS = ("float", "int", "log", "choice")
TRIAL_DEFAULTS: dict[str, Any] = {"sweep_count": 100, "sweep_seed": 1, "suite_trials": 1,
                                  "suite_rows": []}
# Keys no trial may set: the preset is always "custom" (best's values written out), and
# [drive] is the task each scenario sets for itself.
FIXED_SECTIONS = ("drive",)
# ... except the options of the controller that drives (`--controller`): searched like keys,
# trial 0 taking their values from the base config.
CONTROLLER_OPTIONS = "drive.controller_options."


@dataclass(frozen=True, slots=True)
class Dimension:
    """One searched key: `kind` is float, int, log (float on a log scale) or choice."""

    key: str
    kind: str
    low: float | None = None
    high: float | None = None
    step: float | None = None
    choices: tuple[Any, ...] = ()

    def describe(self) -> dict[str, Any]:
        """The dimension as plain data (stored with the study, to refuse a changed space)."""
        return {"key": self.key, "kind": self.kind, "low": self.low, "high": self.high,
                "step": self.step, "choices": list(self.choices)}


@dataclass(frozen=True, slots=True)
class Space:
    dimensions: tuple[Dimension, ...]
    sweep_count: int
    sweep_seed: int
    suite_trials: int
    suite_rows: tuple[str, ...]

    def describe(self) -> dict[str, Any]:
        return {"keys": [d.describe() for d in self.dimensions], "sweep_count": self.sweep_count,
                "sweep_seed": self.sweep_seed, "suite_trials": self.suite_trials,
                "suite_rows": list(self.suite_rows)}


def load_space(path: str | Path, base: Mapping[str, Any] | None = None) -> Space:
    """Read and check a space file; every error names the file and the key."""
    return load_file(path, lambda table: parse_space(table, base))


def parse_space(table: Mapping[str, Any], base: Mapping[str, Any] | None = None) -> Space:
    """Check a parsed space file against the config schema, each value with the config loader."""
    unknown = sorted(set(table) - {"trial", "keys"})
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown section (known: keys, trial)")
    trial = _trial_section(table.get("trial", {}))
    keys = table.get("keys")
    if not isinstance(keys, Mapping) or not keys:
        raise ConfigError("keys: the space needs at least one key to search")
    specs = {spec.key: spec for spec in schema(Config)}
    dims = tuple(_dimension(key, spec, specs, base or {}) for key, spec in _leaves(keys, ""))
    return Space(dims, **trial)


def _trial_section(table: Any) -> dict[str, Any]:
    if not isinstance(table, Mapping):
        raise ConfigError("trial: must be a table")
    unknown = sorted(set(table) - set(TRIAL_DEFAULTS))
    if unknown:
        raise ConfigError(f"trial.{unknown[0]}: unknown key (known: {', '.join(TRIAL_DEFAULTS)})")
    out = {**TRIAL_DEFAULTS, **table}
    for name, lo in (("sweep_count", 1), ("sweep_seed", 0), ("suite_trials", 1)):
        value = out[name]
        if isinstance(value, bool) or not isinstance(value, int) or value < lo:
            raise ConfigError(f"trial.{name} = {value!r}: must be an integer, at least {lo}")
    rows = out["suite_rows"]
    if not isinstance(rows, list) or not all(isinstance(r, str) for r in rows):
        raise ConfigError(f"trial.suite_rows = {rows!r}: must be a list of row names")
    out["suite_rows"] = tuple(rows)
    return out


def _leaves(table: Mapping[str, Any], prefix: str) -> list[tuple[str, Mapping[str, Any]]]:
    """`steering.x = {...}` and `"steering.x" = {...}` alike: the tables that name a kind."""
    out = []
    for name, value in table.items():
        key = f"{prefix}{name}"
        if not isinstance(value, Mapping):
            raise ConfigError(f"keys.{key}: must be a table such as {{ float = [lo, hi] }}")
        if set(value) & set(KINDS) or not value:
            out.append((key, value))
        else:
            out.extend(_leaves(value, f"{key}."))
    return out


def _dimension(key: str, table: Mapping[str, Any], specs: Mapping[str, Any],
               base: Mapping[str, Any]) -> Dimension:
    option = key.startswith(CONTROLLER_OPTIONS)
    if specs.get(key) is None and not option:
        raise ConfigError(f"keys.{key}: not a config key")
    if (key.split(".")[0] in FIXED_SECTIONS and not option) or "." not in key:
        raise ConfigError(f"keys.{key}: the preset and [drive] are not searched (a "
                          f"controller's options are: {CONTROLLER_OPTIONS}NAME)")
    if option and _get(best_table(base), key) is None:
        raise ConfigError(f"keys.{key}: trial 0 needs this option's value: give it in the "
                          "base config's [drive.controller_options]")
    kinds = [k for k in KINDS if k in table]
    extra = sorted(set(table) - set(KINDS) - {"step"})
    if len(kinds) != 1 or extra:
        raise ConfigError(f"keys.{key}: give exactly one of {', '.join(KINDS)} (and step)")
    kind, value = kinds[0], table[kinds[0]]
    if kind == "choice":
        if not isinstance(value, list) or not value or len(set(map(str, value))) != len(value):
            raise ConfigError(f"keys.{key}: choice must be a list of distinct values")
        if "step" in table:
            raise ConfigError(f"keys.{key}: a choice has no step")
        dim = Dimension(key, kind, choices=tuple(value))
        reference = reference_values((dim,), base)[key]
        if reference not in dim.choices:
            raise ConfigError(f"keys.{key}: choice must include best's value {reference!r} "
                              "(trial 0 is the best preset)")
        ends: Sequence[Any] = value
    else:
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
                or not value[0] < value[1]):
            raise ConfigError(f"keys.{key}: {kind} must be [low, high] with low < high")
        if kind == "log" and value[0] <= 0:
            raise ConfigError(f"keys.{key}: a log range must be above 0")
        step = table.get("step")
        if step is not None and (kind == "log" or isinstance(step, bool)
                                 or not isinstance(step, (int, float)) or step <= 0):
            raise ConfigError(f"keys.{key}: step must be a positive number (not with log)")
        if kind == "int" and not all(isinstance(v, int) for v in (*value, step or 1)):
            raise ConfigError(f"keys.{key}: int needs integer low, high and step")
        dim = Dimension(key, kind, low=value[0], high=value[1], step=step)
        ends = value
    for end in ends:  # the loader's own check: type, bounds, choices, cross-key rules
        trial_table(base, {key: end})
    return dim


def best_table(base: Mapping[str, Any]) -> dict[str, Any]:
    """`base` with the `best` preset written out key by key under `preset = "custom"`."""
    table = copy.deepcopy(dict(base))
    table["preset"] = Preset.CUSTOM.value
    for dotted, value in preset_values(Preset.BEST).items():
        _set(table, dotted, value)
    return table


def trial_table(base: Mapping[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """The config table of a trial: best's, with `values` over it, checked by the loader."""
    table = best_table(base)
    for key, value in values.items():
        _set(table, key, value)
    try:
        parse_config(table)
    except ConfigError as err:
        keys = ", ".join(f"{k} = {v!r}" for k, v in values.items())
        raise ConfigError(f"{err} (with {keys})") from None
    return table


def reference_values(dims: Sequence[Dimension], base: Mapping[str, Any]) -> dict[str, Any]:
    """Each searched key's value in best's config (trial 0), as TOML would write it."""
    table = best_table(base)
    defaults = {spec.key: spec.default for spec in schema(Config)}
    out = {}
    for dim in dims:
        value = _get(table, dim.key)
        if value is None:
            value = defaults[dim.key]
        out[dim.key] = value.value if isinstance(value, enum.Enum) else value
    return out


def snippet(values: Mapping[str, Any]) -> str:
    """The trial's keys as a config file: under `preset = "custom"` the keys it does not name
    take the schema's defaults, which are best's column (racecar.config.presets)."""
    table: dict[str, Any] = {"preset": Preset.CUSTOM.value}
    for key, value in values.items():
        _set(table, key, value)
    return to_toml(table)


def diff(values: Mapping[str, Any], reference: Mapping[str, Any]) -> list[str]:
    """One line per searched key: `key: best -> trial`, or `(same)`."""
    lines = []
    for key, value in values.items():
        old = reference[key]
        same = old == value or (isinstance(value, float) and isinstance(old, (int, float))
                                and math.isclose(old, value, rel_tol=1e-12))
        lines.append(f"  {key}: {old!r}" + (" (same)" if same else f" -> {value!r}"))
    return lines


def _set(table: dict[str, Any], dotted: str, value: Any) -> None:
    *tables, name = dotted.split(".")
    for section in tables:
        table = table.setdefault(section, {})
    table[name] = value


def _get(table: Mapping[str, Any], dotted: str) -> Any:
    """The value at `dotted` in nested tables, None if there is none."""
    value: Any = table
    for name in dotted.split("."):
        if not isinstance(value, Mapping) or name not in value:
            return None
        value = value[name]
    return value
