"""A policy as a controller: what the Gymnasium environment observes, and the adapter that
lets a trained policy drive through `[drive] mode = "controller"`.

`observe` builds the observation of `racecar.sim.gym_env.RacecarEnv` from a scan and the
measured speed, so a policy sees on the car what it saw in training:
`{"ranges": float32 (m; 0 where a beam has no range), "beams": int64 (drivers.types.Beam),
"speed": float32 [m/s]}`. `PolicyController` calls a policy (`policy = "pkg.module:function"`
or "path/file.py:function" in `[drive.controller_options]`: a callable taking that
observation and returning the action `[speed_mps, steering_rad]`) and returns it as the wish;
the gate judges it as it judges any controller's. No I/O.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from drivers.types import Scan, Telemetry
from racecar.config import Config
from racecar.control.actuation import measured_speed_mps
from racecar.control.command import DriveCommand
from racecar.control.controller import ControllerContext, import_attr
from racecar.errors import ConfigError


def observe(scan: Scan, speed_mps: float) -> dict[str, np.ndarray]:
    """The environment's observation of `scan` with the car at `speed_mps`."""
    valid = scan.beams == 0  # Beam.RANGE
    ranges = np.where(valid & np.isfinite(scan.ranges_m), scan.ranges_m, 0.0)
    return {"ranges": ranges.astype(np.float32), "beams": scan.beams.astype(np.int64),
            "speed": np.array([speed_mps], dtype=np.float32)}


def fresh_speed_mps(telemetry: Telemetry | None, now_s: float, config: Config) -> float:
    """The VESC's measured speed while its telemetry is fresh, else 0."""
    if telemetry is None or not 0.0 <= now_s - telemetry.host_time_s \
            <= config.vesc.telemetry_timeout_s:
        return 0.0
    return measured_speed_mps(telemetry, config.actuation)


def load_policy(spec: str) -> Callable[[dict[str, np.ndarray]], Any]:
    module_name, sep, attr = spec.rpartition(":")
    where = f"drive.controller_options.policy = {spec!r}"
    if not sep:
        raise ConfigError(f"{where}: must be 'pkg.module:function' or 'file.py:function'")
    policy = import_attr(module_name, attr, where)
    if not callable(policy):
        raise ConfigError(f"{where}: {module_name} has no callable {attr!r}")
    return policy


class PolicyController:
    """A policy (observation -> [speed_mps, steering_rad]) behind the `Controller` protocol.

    Options: `policy` (required, see the module's docstring)."""

    def __init__(self, context: ControllerContext) -> None:
        unknown = sorted(set(context.options) - {"policy"})
        if unknown:
            raise ConfigError(f"drive.controller_options.{unknown[0]}: unknown option "
                              "(known: policy)")
        if not isinstance(context.options.get("policy"), str):
            raise ConfigError("drive.controller_options.policy: must name the policy "
                              "('pkg.module:function')")
        self._policy = load_policy(context.options["policy"])
        self._config = context.config

    def step(self, scan: Scan, telemetry: Telemetry | None, now_s: float) -> DriveCommand:
        obs = observe(scan, fresh_speed_mps(telemetry, now_s, self._config))
        speed, steering = (float(v) for v in np.asarray(self._policy(obs)).reshape(2))
        return DriveCommand(speed, steering)
