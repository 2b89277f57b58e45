"""One control step: scan (and the car's state) in, gated DriveCommand out.

Owns the wiring of the control core, the same for the daemon, the simulator and the tests:
the scan's points (`ScanPoints`), the desired command (the wall follower, or the `straight`
mode: constant speed, steering zero, as the seed's safety experiments drove, or a person's
teleop command), and the gate, which alone produces the returned command. Deterministic: the same sequence of inputs gives the
same sequence of commands. No I/O and no clock of its own: the caller passes `now_s`.

The conversion to VESC units (`racecar.control.actuation.Actuator`) is a separate step, so the caller
decides when commands are sent.
"""

from __future__ import annotations

import math

from drivers.types import Scan, Telemetry
from racecar.config import Config, DriveMode
from racecar.control.actuation import measured_speed_mps, steering_range_rad
from racecar.control.command import DriveCommand
from racecar.control.controller import StepRunner, controller_step
from racecar.control.gate import Gate, GateVerdict
from racecar.control.geometry import ScanPoints
from racecar.control.wall_fit import WallEstimate
from racecar.control.wall_follower import WallFollower


class Pipeline:
    """`step()` once per scan; `desired`, `wall` and `verdict` describe the last step."""

    def __init__(self, config: Config, runner: StepRunner | None = None) -> None:
        self.config = config
        self.steering_range = steering_range_rad(config.actuation,
                                                 math.radians(config.car.max_steering_deg))
        self._points = ScanPoints()
        self._follower = WallFollower(config, self.steering_range)
        self._gate = Gate(config, self.steering_range)
        # mode "controller": drive.controller's wish in the follower's place (`runner` calls
        # its step: the daemon's has a thread of its own, racecar.control.controller).
        self._controller = controller_step(config, self.steering_range, self._points,
                                           lambda: self._gate.holding, runner)
        self.desired = DriveCommand(0.0, 0.0)

    @property
    def wall(self) -> WallEstimate | None:
        """The last wall estimate (None in straight mode or when the fit failed)."""
        return self._follower.last

    @property
    def verdict(self) -> GateVerdict:
        return self._gate.last

    def step(self, scan: Scan, telemetry: Telemetry | None, now_s: float,
             speed_limit_mps: float | None = None,
             desired: DriveCommand | None = None) -> DriveCommand:
        """One control step.

        Args:
            scan: the newest scan.
            telemetry: the newest VESC reply, or None if there is none; the gate judges its age.
            now_s: the monotonic time of this step (s).
            speed_limit_mps: a cap on the desired forward speed set by the caller (the daemon
                caps it while telemetry is stale); None for no cap.
            desired: a command to gate instead of the driving mode's (teleop); the wall
                follower does not run on this step.

        Returns:
            The gate's command: the desired one if it may pass, else a braking stop with its
            reason.
        """
        self._points.update(scan)
        if desired is None:
            desired = self._mode_command(scan, telemetry, now_s)
        if speed_limit_mps is not None and desired.speed_mps > speed_limit_mps:
            desired = DriveCommand(speed_limit_mps, desired.steering_rad, desired.brake,
                                   desired.reason)
        self.desired = desired
        return self._gate.check(desired, self._points, telemetry, now_s)

    def _mode_command(self, scan: Scan, telemetry: Telemetry | None, now_s: float) -> DriveCommand:
        drive = self.config.drive
        if self._controller is not None:  # the controller's wish, where the follower's goes
            return self._controller.step(scan, telemetry, now_s)
        if drive.mode is DriveMode.STRAIGHT:
            return DriveCommand(drive.speed_mps, 0.0)
        # The follower schedules its steering on the speed the VESC measures, while that is fresh.
        speed = None
        if (telemetry is not None
                and 0.0 <= now_s - telemetry.host_time_s <= self.config.vesc.telemetry_timeout_s):
            speed = abs(measured_speed_mps(telemetry, self.config.actuation))
        return self._follower.step(self._points, scan.sensor_time_s, held=self._gate.holding,
                                   speed_mps=speed)
