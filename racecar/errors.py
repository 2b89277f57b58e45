"""Errors of the racecar package itself (the drivers have theirs in `drivers.errors`)."""

from drivers.errors import DriverError


class RacecarError(Exception):
    """Base of the errors the racecar package raises on purpose."""


class ConfigError(RacecarError, ValueError):
    """A config or scenario file that cannot be used. The message names the key."""


__all__ = ["ConfigError", "DriverError", "RacecarError"]
