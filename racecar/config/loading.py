"""Reading a config file: TOML in, a validated `Config` out, the preset applied.

`parse_config` validates a parsed table (every key, then the constraints between keys), applies
the preset's values and validates again; `load_file` adds the file's name to every error.
A key that a release removed is dropped with one warning naming it (`REMOVED_KEYS`), so that an
old config still starts the car; a release later it is an unknown key like any other.
"""

from __future__ import annotations

import logging
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from racecar.config.keys import parse_section
from racecar.config.presets import preset_values
from racecar.config.sections import Config, DriveMode
from racecar.errors import ConfigError

T = TypeVar("T")

_LOGGER = logging.getLogger(__name__)

# Keys a release removed, with what became of them: dropped with a warning for one release.
REMOVED_KEYS: dict[str, str] = {
    "daemon.rehearse_lead_s": "the rehearsal was removed in 0.2.0 (it cost CPU for no gain "
                              "the car could feel)",
}
_warned: set[str] = set()


def _without_removed(table: Mapping[str, Any]) -> Mapping[str, Any]:
    """`table` less the keys of `REMOVED_KEYS`, each named in one warning per process."""
    found = [dotted for dotted in REMOVED_KEYS
             if isinstance(table.get(dotted.split(".")[0]), Mapping)
             and dotted.split(".")[1] in table[dotted.split(".")[0]]]
    if not found:
        return table
    trimmed = {name: dict(value) if isinstance(value, Mapping) else value
               for name, value in table.items()}
    for dotted in found:
        section, key = dotted.split(".")
        del trimmed[section][key]
        if dotted not in _warned:
            _warned.add(dotted)
            _LOGGER.warning("config: %s is removed and ignored: %s; delete it from the file",
                            dotted, REMOVED_KEYS[dotted])
    return trimmed


def _check_cross_keys(config: Config) -> None:
    """Constraints between keys, which the per-key bounds cannot express."""
    if config.safety.side_cone_inner_deg >= config.safety.side_cone_outer_deg:
        raise ConfigError("safety.side_cone_inner_deg: must be below safety.side_cone_outer_deg")
    if config.actuation.servo_min >= config.actuation.servo_max:
        raise ConfigError("actuation.servo_min: must be below actuation.servo_max")
    if config.actuation.speed_to_erpm_gain == 0.0:
        raise ConfigError("actuation.speed_to_erpm_gain: must not be 0")
    if config.actuation.steering_to_servo_gain == 0.0:
        raise ConfigError("actuation.steering_to_servo_gain: must not be 0")
    if config.drive.mode is DriveMode.CONTROLLER and not config.drive.controller.strip():
        raise ConfigError("drive.controller: must name a controller when drive.mode is "
                          "'controller'")


def parse_config(table: Mapping[str, Any]) -> Config:
    """Validate a parsed TOML document into a `Config`, then apply its preset.

    The file is validated as written first, so a bad value is an error even where the preset
    replaces it; then the preset's keys are set (see `racecar.config.presets`) and validated again.
    """
    table = _without_removed(table)
    config = parse_section(Config, table)
    _check_cross_keys(config)
    overrides = preset_values(config.preset)
    if not overrides:
        return config
    merged = {name: dict(value) if isinstance(value, Mapping) else value
              for name, value in table.items()}
    for dotted, value in overrides.items():
        section, key = dotted.split(".")
        merged.setdefault(section, {})[key] = value
    config = parse_section(Config, merged)
    _check_cross_keys(config)
    return config


def load_file(path: str | Path, parse: Callable[[Mapping[str, Any]], T]) -> T:
    """Read a TOML file and validate it with `parse` (a config, a scenario).

    Every failure is a ConfigError that names the file, and the key where there is one.
    """
    path = Path(path)
    try:
        text = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err.strerror}") from None
    try:
        table = tomllib.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    try:
        return parse(table)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None


def load_config(path: str | Path) -> Config:
    """Read and validate a config file."""
    return load_file(path, parse_config)


# Where the car's config lives once installed, and the repository's copy for a checkout.
SYSTEM_CONFIG = Path("/etc/racecar/config.toml")
REPO_CONFIG = Path(__file__).resolve().parents[2] / "config.toml"


def default_config_path() -> Path | None:
    """The system config if there is one, else the repository's `config.toml`, else None."""
    for path in (SYSTEM_CONFIG, REPO_CONFIG):
        if path.is_file():
            return path
    return None
