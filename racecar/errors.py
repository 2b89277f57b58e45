"""Errors of the racecar package itself (the drivers have theirs in `drivers.errors`), and what
every `racecar` command exits with."""

from drivers.errors import DriverError


class RacecarError(Exception):
    """Base of the errors the racecar package raises on purpose."""


class ConfigError(RacecarError, ValueError):
    """A config or scenario file that cannot be used. The message names the key."""


# The distribution's name, as `pyproject.toml`'s [project] name gives it. Not "racecar": a
# stranger's package on the index has that name, and installing 'racecar[plot]' fetches it.
DISTRIBUTION = "racecar-noros"


def install_hint(extra: str) -> str:
    """The command that adds one optional extra of this distribution to an installed one."""
    return f"pip install '{DISTRIBUTION}[{extra}]'"


# Exit codes, the same for every command; systemd restarts the daemon on a failure.
EXIT_OK = 0
EXIT_FAILURE = 1  # a device could not be reached or answered wrongly, the daemon crashed
EXIT_CONFIG = 2  # a bad config, scenario or argument

__all__ = ["DISTRIBUTION", "EXIT_CONFIG", "EXIT_FAILURE", "EXIT_OK", "ConfigError", "DriverError",
           "RacecarError", "install_hint"]
