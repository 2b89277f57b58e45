"""The wall follower as a controller (`drive.controller = "wall_follower"`).

Proof that the controller interface carries what the follower needs: the scan's points (the
context's, updated by the pipeline before each step), the scan's timestamp, whether the gate
held the car on the previous step (the context's `gate_holding`) and the speed the VESC
measures while its telemetry is fresh. Driven through `[drive] mode = "controller"` it gives
the commands `mode = "wall_follow"` gives, scan for scan (tests/test_controller.py).
"""

from __future__ import annotations

from drivers.types import Scan, Telemetry
from racecar.control.actuation import measured_speed_mps
from racecar.control.command import DriveCommand
from racecar.control.controller import ControllerContext
from racecar.control.wall_fit import WallEstimate
from racecar.control.wall_follower import WallFollower


class WallFollowerController:
    """`racecar.control.wall_follower.WallFollower` behind the `Controller` protocol; shaped
    and recovered from as the follower is (`keep_going`), the window told its wall."""

    keep_going = True

    def __init__(self, context: ControllerContext) -> None:
        self._ctx = context
        self.follower = WallFollower(context.config, context.steering_range)

    @property
    def wall(self) -> WallEstimate | None:
        return self.follower.last

    def step(self, scan: Scan, telemetry: Telemetry | None, now_s: float) -> DriveCommand:
        cfg = self._ctx.config
        fresh = (telemetry is not None
                 and 0.0 <= now_s - telemetry.host_time_s <= cfg.vesc.telemetry_timeout_s)
        speed = abs(measured_speed_mps(telemetry, cfg.actuation)) if fresh else None
        return self.follower.step(self._ctx.points, scan.sensor_time_s,
                                  held=self._ctx.gate_holding(), speed_mps=speed)
