"""The one path to the motor: the gate's command in, VESC frames out.

`MotorOutput` is the only code in the package that writes to the VESC (a test walks every
module to prove it). It offers exactly two ways to write:

- `drive(pipeline, scan, telemetry, now_s)`: runs the control pipeline's step, whose last stage
  is the safety gate, and writes the gated result. A command of your own (teleop) can only be
  handed to it as the pipeline's `desired`: what moves the car is always what the gate just
  produced.
- `stop(reason, now_s)`: brake actively and hold the steering, always allowed.

`keepalive(now_s)` is for the loop timer. The VESC must hear a motor command often (its own
timeout then brakes or, with the firmware's defaults, lets the car coast), so when no write has
happened for a while the last decision is repeated, but only while it is still fresh (younger
than `fresh_for_s`); an older one turns into a brake. A keep-alive that outlived the control
loop would defeat the firmware's timeout, which is exactly what this rule prevents.

This module converts and writes; it decides nothing about whether the car may move.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from drivers.errors import DeviceLostError
from drivers.types import Scan, Telemetry
from drivers.vesc import Command, SetCurrentBrake, SetDuty, SetRpm, SetServoPos
from drivers.vesc_link import VescLink
from racecar.config import ActuationConfig
from racecar.control.actuation import Actuator, MotorMode, Setpoint
from racecar.control.command import DriveCommand
from racecar.control.pipeline import Pipeline

_LOGGER = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Written:
    """The last decision written, when it was decided, and what it became on the wire."""

    command: DriveCommand
    decided_s: float
    setpoint: Setpoint


class MotorOutput:
    """Writes gated commands and stops to the VESC; repeats fresh decisions as keep-alives."""

    def __init__(self, link: VescLink, actuation: ActuationConfig, telemetry_timeout_s: float,
                 *, fresh_for_s: float) -> None:
        self._link = link
        self._actuator = Actuator(actuation, telemetry_timeout_s)
        self.fresh_for_s = fresh_for_s
        self.last: Written | None = None
        self.last_write_s = float("-inf")
        self.writes = 0
        self.failed_writes = 0  # writes attempted while the VESC was not connected

    def drive(self, pipeline: Pipeline, scan: Scan, telemetry: Telemetry | None, now_s: float,
              speed_limit_mps: float | None = None,
              desired: DriveCommand | None = None) -> DriveCommand:
        """Step the pipeline on `scan` and write what its gate decided. Returns that command.

        `desired` (teleop) replaces the driving mode's command; it passes the same gate."""
        command = pipeline.step(scan, telemetry, now_s, speed_limit_mps=speed_limit_mps,
                                desired=desired)
        self._write(command, now_s, self._actuator.setpoint(command, telemetry, now_s))
        return command

    def stop(self, reason: str, now_s: float) -> None:
        """Brake, keeping the wheels where they point (a stop must not swerve)."""
        self._brake(reason, self.last.command.steering_rad if self.last is not None else 0.0, now_s)

    def centre(self, reason: str, now_s: float) -> None:
        """Brake with the wheels straight: the last words before the daemon exits."""
        self._brake(reason, 0.0, now_s)

    def _brake(self, reason: str, steering_rad: float, now_s: float) -> None:
        command = DriveCommand(0.0, steering_rad, brake=True, reason=reason)
        self._write(command, now_s, self._actuator.setpoint(command, None, now_s))

    def keepalive(self, now_s: float) -> None:
        """Repeat the last decision while it is fresh, else brake."""
        last = self.last
        if last is None or last.command.brake:
            self.stop(last.command.reason if last is not None else "no decision yet", now_s)
        elif now_s - last.decided_s > self.fresh_for_s:
            self.stop("no fresh decision", now_s)
        else:
            self._send_setpoint(last.setpoint, now_s)

    def _write(self, command: DriveCommand, now_s: float, setpoint: Setpoint) -> None:
        self.last = Written(command, now_s, setpoint)
        self._send_setpoint(setpoint, now_s)

    def _send_setpoint(self, setpoint: Setpoint, now_s: float) -> None:
        self.last_write_s = now_s
        try:
            self._link.send(*_messages(setpoint))  # both frames in one write
        except DeviceLostError:
            # Nothing to brake with: the VESC's own timeout is the last line now.
            self.failed_writes += 1
            return
        self.writes += 1


def _messages(setpoint: Setpoint) -> tuple[Command, Command]:
    """The motor frame first (it resets the VESC's timeout), then the servo."""
    motor: Command
    if setpoint.motor is MotorMode.BRAKE:
        motor = SetCurrentBrake(setpoint.value)
    elif setpoint.motor is MotorMode.ERPM:
        motor = SetRpm(round(setpoint.value))
    else:
        motor = SetDuty(setpoint.value)
    return motor, SetServoPos(setpoint.servo)

