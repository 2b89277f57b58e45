"""`racecar run`: drive the car (the systemd service runs this).

Reads the config (default /etc/racecar/config.toml, else the repository's), takes the car's
lock, opens the lidar and the VESC, and drives until SIGTERM or SIGINT; SIGHUP reloads the
config. Logs one line per state change and a status line a second. Exit codes: 0 after a
signal, 1 when the daemon failed or the car is busy, 2 for a bad config.
"""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path
from typing import Any

from drivers import port_lock
from racecar.car.daemon import Daemon
from racecar.car.lock import car_lock
from racecar.config import Config, default_config_path, load_config
from racecar.control.pipeline import Pipeline
from racecar.errors import EXIT_CONFIG, EXIT_FAILURE, ConfigError

_LOGGER = logging.getLogger("racecar")

LOG_LEVEL = logging.INFO  # state changes and the status line are the journal's content


def add_arguments(parser: Any) -> None:
    parser.add_argument("--config", type=Path, default=None,
                        help="config file (default /etc/racecar/config.toml, else the repo's)")


def run(args: Any) -> int:
    path = args.config or default_config_path()
    try:
        config = load_config(path) if path is not None else Config()
        Pipeline(config)  # mode "controller": the controller loads and takes its options
    except ConfigError as err:
        _LOGGER.error("config: %s", err)
        return EXIT_CONFIG
    if path is None:
        _LOGGER.warning("no config file found: running on built-in defaults")
    try:
        with car_lock("racecar run", config) as lock:
            return asyncio.run(Daemon(config, path, lock=lock).run())
    except port_lock.CarBusyError as err:
        _LOGGER.error("%s", err)
        return EXIT_FAILURE
