"""The calibration procedure against the lock-step simulator: no daemon, no real time.

`calibrate_lockstep(scenario, base)` steps `racecar.calibrate.procedure.Calibration` on every simulated
scan, passes its drive requests through the daemon's own `Pipeline` (and so the gate, on
`drive_config` as the daemon is) and its
brakes as the daemon's stop, and gives the true car the result (`wheel_command`), as
`racecar.sim.runner.LockStep` does for the wall follower. The fits see what they would on the
car, minus the real-time jitter HIL adds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from racecar.calibrate.procedure import PHASES, Calibration, drive_config
from racecar.control.command import DriveCommand
from racecar.control.pipeline import Pipeline
from racecar.sim.runner import Simulation
from racecar.sim.scenario import Scenario
from racecar.sim.vehicle import wheel_command


def calibrate_lockstep(scenario: Scenario, base: Mapping[str, Any],
                       **options: Any) -> tuple[Calibration, Simulation]:
    config = scenario.config(base)
    sim = Simulation(scenario, config)
    cal = Calibration(config, **options)
    pipeline = Pipeline(drive_config(config, options.get("phases", PHASES)))
    period = sim.lidar.params.scan_period_s
    delay = scenario.sim.processing_delay_s
    written: DriveCommand | None = None
    sim.start()
    for n in range(math.floor(scenario.duration_s / period) + 1):
        now = n * period
        sim.advance(now)
        if sim.collided or (cal.done and abs(sim.vehicle.state.speed_mps) < 0.01):
            break  # ended, and braked to rest
        scan = sim.lidar.scan(sim.pose, sim.world, now)
        telemetry = sim.telemetry(sim.vehicle.state.speed_mps, now)
        request = cal.step(scan, telemetry, written, True, now)
        if request.command is not None:
            command = pipeline.step(scan, telemetry, now, desired=request.command)
        else:
            steering = written.steering_rad if written is not None else 0.0
            command = DriveCommand(0.0, steering, brake=True, reason=request.reason)
        written = command
        sim.vehicle.command(wheel_command(command, config.actuation, sim.true_actuation),
                            now + delay)
    return cal, sim
