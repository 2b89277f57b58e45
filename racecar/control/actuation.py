"""DriveCommand (m/s, rad) to VESC units: a motor setpoint and a servo position.

Owns the conversions of protocols §2.7-2.8: duty = calibrated duty per m/s x speed (with an
optional PI on the speed measured from telemetry), or ERPM = gain x speed + offset; servo =
gain x steering + offset, clamped to the servo's limits; a brake current for stops. It also
owns the inverse conversions the other stages need: the steering range the servo can really
give, and the speed a telemetry reply measures.

It returns a `Setpoint` value and never talks to the VESC: mapping a setpoint to VESC frames is
the daemon's job (through the VESC driver, which this module must not import).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from drivers.types import Telemetry
from racecar.config import ActuationConfig, ActuationMode
from racecar.control.command import DriveCommand


class MotorMode(str, enum.Enum):
    DUTY = "duty"  # value: duty cycle, -1..1 (0 brakes actively in FOC, protocols §2.7)
    ERPM = "erpm"  # value: electrical RPM for the VESC's speed loop
    BRAKE = "brake"  # value: brake current in amperes (>= 0; the VESC applies the sign)


@dataclass(frozen=True, slots=True)
class Setpoint:
    """What to send the VESC for one command: a motor setpoint and a servo position (0..1)."""

    motor: MotorMode
    value: float
    servo: float


def steering_range_rad(cfg: ActuationConfig, max_steering_rad: float) -> tuple[float, float]:
    """The steering angles (lowest, highest) the servo can reach, within +-max_steering_rad.

    With the MIT/F1TENTH constants the servo limits are asymmetric (+0.3135 rad left, -0.2634
    rad right, protocols §2.8), so the range is not symmetric either.
    """
    a = (cfg.servo_min - cfg.steering_to_servo_offset) / cfg.steering_to_servo_gain
    b = (cfg.servo_max - cfg.steering_to_servo_offset) / cfg.steering_to_servo_gain
    return (max(min(a, b), -max_steering_rad), min(max(a, b), max_steering_rad))


def measured_speed_mps(telemetry: Telemetry, cfg: ActuationConfig) -> float:
    """Speed from the VESC's ERPM, signed as the gain makes it (check the sign on the car)."""
    return (telemetry.erpm - cfg.speed_to_erpm_offset) / cfg.speed_to_erpm_gain


def servo_position(steering_rad: float, cfg: ActuationConfig) -> float:
    servo = cfg.steering_to_servo_gain * steering_rad + cfg.steering_to_servo_offset
    return min(max(servo, cfg.servo_min), cfg.servo_max)


class Actuator:
    """Converts gated commands to setpoints; holds the speed PI's state in duty mode.

    The PI runs only on fresh telemetry (within `telemetry_timeout_s`) and only while driving:
    a stop, a zero speed or a reversal of direction resets it, so it never carries a wound-up
    duty into the next start. Without fresh telemetry the duty is the feed-forward alone.
    """

    def __init__(self, cfg: ActuationConfig, telemetry_timeout_s: float) -> None:
        self._cfg = cfg
        self._timeout_s = telemetry_timeout_s
        self._integral_m = 0.0
        self._last_s: float | None = None

    def reset(self) -> None:
        self._integral_m = 0.0
        self._last_s = None

    def setpoint(self, command: DriveCommand, telemetry: Telemetry | None,
                 now_s: float) -> Setpoint:
        """The VESC setpoint for a gated command.

        Args:
            command: the gate's command.
            telemetry: the newest VESC reply (for the speed PI), or None.
            now_s: the monotonic time (s), to judge the telemetry's age and the PI's dt.

        Returns:
            BRAKE with `brake_current_a` when the command brakes; else ERPM or DUTY by
            `mode`, clamped to its limits; the servo position clamped to the servo's range.
        """
        cfg = self._cfg
        servo = servo_position(command.steering_rad, cfg)
        if command.brake:
            self.reset()
            return Setpoint(MotorMode.BRAKE, cfg.brake_current_a, servo)
        speed = command.speed_mps
        if cfg.mode is ActuationMode.ERPM:
            erpm = cfg.speed_to_erpm_gain * speed + cfg.speed_to_erpm_offset
            return Setpoint(MotorMode.ERPM, min(max(erpm, -cfg.max_erpm), cfg.max_erpm), servo)
        duty = cfg.duty_per_mps * speed + self._speed_correction(speed, telemetry, now_s)
        return Setpoint(MotorMode.DUTY, min(max(duty, -cfg.max_duty), cfg.max_duty), servo)

    def _speed_correction(self, speed: float, telemetry: Telemetry | None, now_s: float) -> float:
        cfg = self._cfg
        fresh = telemetry is not None and now_s - telemetry.host_time_s <= self._timeout_s
        if not cfg.speed_pi or speed == 0.0 or telemetry is None or not fresh:
            self.reset()
            return 0.0
        measured = measured_speed_mps(telemetry, cfg)
        if measured * speed < 0.0:  # still rolling the other way: no correction yet
            self.reset()
            return 0.0
        error = speed - measured
        if self._last_s is not None and now_s > self._last_s:
            limit = cfg.speed_integral_limit_m
            self._integral_m = min(max(self._integral_m + error * (now_s - self._last_s),
                                       -limit), limit)
        self._last_s = now_s
        return cfg.speed_kp * error + cfg.speed_ki * self._integral_m
