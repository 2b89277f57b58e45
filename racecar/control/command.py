"""The drive command: what the control pipeline decides, in SI units, before VESC units.

Only the safety gate (`racecar.control.gate.Gate`) produces the `DriveCommand` that reaches the motor;
the conversion to duty, ERPM, brake current and servo position happens in `racecar.control.actuation`.
This module holds the value types only: no control logic, no I/O.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class StopReason(str, enum.Enum):
    """Why a command stops (or holds) the car. The value is what logs and `reason` carry.

    A str Enum, so `DriveCommand.reason == "front"` and `reason == StopReason.FRONT` agree and
    code that predates the Enum keeps working.
    """

    NONE = ""  # the command passed unchanged
    STOPPED = "stopped"  # a stop asked for by the caller (the daemon's `STOP`)
    FRONT = "front"  # seed cones: the front cone's inequality
    SIDE_LEFT = "side_left"  # seed cones: the left cone's inequality while the front is near
    SIDE_RIGHT = "side_right"
    PATH = "path"  # a valid point inside the footprint swept over the stopping distance
    NO_DATA = "no_data"  # too many error beams where the gate must look: it cannot justify motion
    # The speed was capped (or, at 0, the car stopped) so that the stopping region stays inside
    # the detection range, as far as beams with no echo prove the space free.
    DETECTION_RANGE = "detection_range"
    NO_WALL = "no_wall"  # no wall fitted, and (best) none found again over wall_follow.lost_wall_m
    BAD_COMMAND = "bad_command"  # a desired command with a non-finite speed or steering
    # drive.controller raised, overran its budget or never answered: the reason goes on
    # "controller NAME: what happened" (racecar.control.controller.failure_reason).
    CONTROLLER = "controller"
    # Backing up: something seen, or remembered from the recent scans, in the footprint swept
    # backwards over the stopping distance.
    REAR = "rear"
    # The recovery gave up: its attempts were used without progress (`[recovery] attempts`).
    STUCK = "stuck"


@dataclass(frozen=True, slots=True)
class DriveCommand:
    """Speed (m/s, forward positive), steering angle (rad, left positive), brake, and why.

    `brake` asks for active braking rather than coasting; `reason` says why the gate stopped or
    limited the car, and is empty (`StopReason.NONE`) when the command passed unchanged.
    """

    speed_mps: float
    steering_rad: float
    brake: bool = False
    reason: str = StopReason.NONE


STOP = DriveCommand(0.0, 0.0, brake=True, reason=StopReason.STOPPED)
