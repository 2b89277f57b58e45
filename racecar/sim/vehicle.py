"""The simulated car: a kinematic bicycle with a steering servo, a motor and an actuation delay.

This module owns the vehicle's parameters (`VehicleParams`, the `[vehicle]` section of a scenario
file), its state and its response to a `DriveCommand`, and what the true car's actuation does
with a command the config's gains encoded (`wheel_command`: the config's `[actuation]` is a
belief, `[vehicle]` may say otherwise). It knows nothing about walls, the lidar or
the control pipeline; the footprint it exposes is a rectangle in the sensor's frame, which
`racecar.sim.world` measures against the world.

Frames: the pose is the lidar's position and the car's heading in the world (x, y in metres,
heading in radians counter-clockwise from +x). The car frame has its origin at the lidar, +x
forward and +y to the left, like the `Scan` angles.

What the model leaves out: tyre slip and under-steer (it is kinematic), weight transfer, motor
current limits and battery sag (the speed response is the same at any load), servo backlash,
the VESC's own speed loop (a reversal is modelled as braking to rest, then driving off), and
the drift to the right that the seed's car had.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from racecar.config import ActuationConfig, ActuationMode, param
from racecar.control.command import DriveCommand
from racecar.errors import ConfigError


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Every number of the vehicle model, with its source.

    Defaults are the model of `docs/seed-notes.md` (the literal simulation of the seed), where it
    gives one; the F1TENTH gym's vehicle parameters (protocols.md §2.8) are the second source.
    """

    wheelbase_m: float = param(
        0.325, lo=0.1, hi=1.0,
        doc="rear to front axle; MIT racecar (seed-notes); the F1TENTH gym uses 0.3302")
    lidar_ahead_of_rear_axle_m: float = param(
        0.27, lo=0.0, hi=1.0,
        doc="an estimate (the seed gives no figure), config.toml's car.rear_axle_m; the only "
            "damping the seed's PID gets comes from this offset")
    bumper_ahead_of_lidar_m: float = param(
        0.21, lo=0.0, hi=1.0, doc="front bumper ahead of the lidar; measured in the seed, §2.2.2")
    rear_behind_lidar_m: float = param(
        0.34, lo=0.0, hi=1.0,
        doc="rear bumper behind the lidar, config.toml's car.rear_m (an estimate; the F1TENTH "
            "gym's 0.58 m length minus the seed's 0.21 m would give 0.37)")
    half_width_m: float = param(
        0.14, lo=0.05, hi=0.5,
        doc="half the footprint's width: the seed's outsides of the front tyres, 0.14 m from the "
            "lidar (§2.2.2), taken as lateral; the F1TENTH gym's width is 0.31 m")
    max_steering_rad: float = param(
        0.34, lo=0.05, hi=1.0,
        doc="steering limit; seed-notes and the MIT/F1TENTH joystick scale (~20 deg); gym 0.4189")
    max_steering_rate_radps: float = param(
        3.2, lo=0.1, hi=50.0,
        doc="servo slew rate; seed-notes, the gym and the vesc throttle smoother's max_servo_speed")
    speed_time_constant_s: float = param(
        0.10, lo=0.001, hi=5.0, doc="first-order speed response to a speed command; seed-notes")
    max_accel_mps2: float = param(
        3.0, lo=0.1, hi=20.0,
        doc="acceleration limit; seed-notes (+3); the F1TENTH smoother uses 2.5, the gym 9.51")
    max_decel_mps2: float = param(
        6.0, lo=0.1, hi=20.0,
        doc="friction-limited braking, also a brake or zero-speed command's rate; seed-notes (-6)")
    max_speed_mps: float = param(
        20.0, lo=0.1, hi=50.0, doc="speed limit forward; the F1TENTH gym's v_max")
    min_speed_mps: float = param(
        -5.0, lo=-50.0, hi=0.0, doc="speed limit in reverse; the F1TENTH gym's v_min")
    actuation_delay_s: float = param(
        0.03, lo=0.0, hi=1.0,
        doc="from the pipeline's command to the motor and servo acting on it; seed-notes")
    # The true car's actuation, named as in config.toml's [actuation]: what a duty, an ERPM
    # or a servo position really does on this car. Absent (NaN), the config's belief is true.
    speed_to_erpm_gain: float = param(
        math.nan, lo=-1e6, hi=1e6, doc="true ERPM per m/s (the VESC's ERPM from the true speed)")
    duty_per_mps: float = param(math.nan, lo=0.0, hi=1.0, doc="true duty for 1 m/s")
    steering_to_servo_gain: float = param(math.nan, lo=-100.0, hi=100.0,
                                          doc="true servo position per rad of steering")
    steering_to_servo_offset: float = param(math.nan, lo=0.0, hi=1.0,
                                            doc="true servo position of straight wheels")

    def __post_init__(self) -> None:
        for key in ("speed_to_erpm_gain", "duty_per_mps", "steering_to_servo_gain"):
            if getattr(self, key) == 0.0:
                raise ConfigError(f"vehicle.{key}: must not be 0 (no speed or steering at all)")

    def true_actuation(self, believed: ActuationConfig) -> ActuationConfig:
        """The config's `[actuation]` with this car's true gains where the scenario gives them."""
        true = {key: getattr(self, key) for key in _TRUE_ACTUATION
                if not math.isnan(getattr(self, key))}
        return dataclasses.replace(believed, **true) if true else believed

    @property
    def footprint_x_m(self) -> tuple[float, float]:
        """The footprint's rear and front edges in the car frame (lidar at x = 0)."""
        return (-self.rear_behind_lidar_m, self.bumper_ahead_of_lidar_m)

    def front_points(self, poses: np.ndarray) -> np.ndarray:
        """(n, 2): the middle of the front bumper for each lidar pose (n, 3) in the world."""
        d = self.bumper_ahead_of_lidar_m
        return poses[:, :2] + d * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])

    def stopping_distance_m(self, speed_mps: float) -> float:
        """Distance from a stop command at `speed_mps` to rest: the delay, then braking."""
        v = abs(speed_mps)
        return v * self.actuation_delay_s + v * v / (2.0 * self.max_decel_mps2)


_TRUE_ACTUATION = ("speed_to_erpm_gain", "duty_per_mps", "steering_to_servo_gain",
                   "steering_to_servo_offset")


def wheel_command(cmd: DriveCommand, believed: ActuationConfig,
                  true: ActuationConfig) -> DriveCommand:
    """What the true car does with `cmd`: the config's gains encode it in VESC units (duty or
    ERPM, a servo position), the true car's gains decode those (without the VESC's limits,
    which lock-step mode does not model)."""
    if true == believed:
        return cmd  # the belief is the truth: decoding undoes the encoding exactly
    servo = believed.steering_to_servo_gain * cmd.steering_rad + believed.steering_to_servo_offset
    steering = (servo - true.steering_to_servo_offset) / true.steering_to_servo_gain
    if cmd.brake:
        speed = 0.0
    elif believed.mode is ActuationMode.ERPM:
        erpm = believed.speed_to_erpm_gain * cmd.speed_mps + believed.speed_to_erpm_offset
        speed = (erpm - true.speed_to_erpm_offset) / true.speed_to_erpm_gain
    else:
        speed = cmd.speed_mps * believed.duty_per_mps / true.duty_per_mps
    return DriveCommand(speed, steering, cmd.brake, cmd.reason)


@dataclass(slots=True)
class VehicleState:
    """The true state: lidar position (m), heading (rad), speed (m/s), steering angle (rad)."""

    x_m: float
    y_m: float
    heading_rad: float
    speed_mps: float = 0.0
    steering_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class Motion:
    """The car's path over one `Vehicle.advance`: one sample per integration step.

    The samples are the ends of the steps (the start is the previous call's last sample).
    """

    time_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    speed_mps: np.ndarray

    @property
    def poses(self) -> np.ndarray:
        """(n, 3): lidar x, y and heading at each sample."""
        return np.column_stack([self.x_m, self.y_m, self.heading_rad])


class Vehicle:
    """A kinematic bicycle that carries out `DriveCommand`s after the actuation delay.

    `command(cmd, now_s)` queues a command; it takes effect at `now_s + actuation_delay_s`.
    `advance(t_end_s, max_step_s)` moves the car to `t_end_s` and returns its path. Under one
    command, steering and speed have closed forms (a slew-limited servo; a first-order speed
    response whose rate is clipped to the acceleration or braking limit; a constant friction-
    limited deceleration for a brake or zero-speed command), so each stretch between command
    changes is computed at once with numpy; only the pose is integrated, with the trapezoidal
    rule on steps of at most `max_step_s`, in one pass over all the stretches.
    """

    def __init__(self, params: VehicleParams, state: VehicleState) -> None:
        self.params = params
        self.state = state
        self.time_s = 0.0
        self._active = DriveCommand(0.0, 0.0, brake=True, reason="initial")
        self._pending: deque[tuple[float, DriveCommand]] = deque()

    def command(self, cmd: DriveCommand, now_s: float) -> None:
        """Queue `cmd`, issued at `now_s`; commands must be issued in time order."""
        last = self._pending[-1][1] if self._pending else self._active
        if cmd != last:  # the same command again changes nothing, and costs a split stretch
            self._pending.append((now_s + self.params.actuation_delay_s, cmd))

    @property
    def next_change_s(self) -> float:
        """When the next queued command takes effect (infinity when none is queued)."""
        return self._pending[0][0] if self._pending else math.inf

    def advance(self, t_end_s: float, max_step_s: float) -> Motion:
        """Move the car from its current time to `t_end_s`; every command change is a sample."""
        p, s = self.params, self.state
        times, steers, speeds = [np.array([self.time_s])], [np.array([s.steering_rad])], \
            [np.array([s.speed_mps])]
        while self.time_s < t_end_s - 1e-12:
            while self._pending and self._pending[0][0] <= self.time_s + 1e-12:
                self._active = self._pending.popleft()[1]
            duration = min(t_end_s, self.next_change_s) - self.time_s
            n = max(1, math.ceil(duration / max_step_s - 1e-9))
            t = np.arange(1, n + 1) * (duration / n)
            steers.append(self._steering_profile(s.steering_rad, self._active, t))
            speeds.append(self._speed_profile(s.speed_mps, self._active, t))
            times.append(self.time_s + t)
            s.steering_rad, s.speed_mps = float(steers[-1][-1]), float(speeds[-1][-1])
            self.time_s += duration
        if len(times) == 1:
            empty = np.empty(0)
            return Motion(empty, empty, empty, empty, empty)
        # Only the pose needs integrating: the trapezoidal rule over all pieces' samples.
        time, steer, speed = np.concatenate(times), np.concatenate(steers), np.concatenate(speeds)
        dt = time[1:] - time[:-1]
        heading = s.heading_rad + _cumulative_trapezoid(speed * np.tan(steer) / p.wheelbase_m, dt)
        # The rear axle moves along the heading; the lidar rides `ahead` in front of it.
        ahead = p.lidar_ahead_of_rear_axle_m
        direction = np.array([np.cos(heading), np.sin(heading)])
        rear = (np.array([[s.x_m], [s.y_m]]) - ahead * direction[:, :1]
                + _cumulative_trapezoid(speed * direction, dt))
        x, y = rear + ahead * direction
        s.x_m, s.y_m = float(x[-1]), float(y[-1])
        s.heading_rad = math.remainder(float(heading[-1]), 2.0 * math.pi)
        return Motion(time[1:], x[1:], y[1:], heading[1:], speed[1:])

    def _steering_profile(self, steer0: float, cmd: DriveCommand, t: np.ndarray) -> np.ndarray:
        """The steering angle at times `t` after the start: slewing at the rate limit."""
        p = self.params
        target = min(p.max_steering_rad, max(-p.max_steering_rad, cmd.steering_rad))
        reach = p.max_steering_rate_radps * t
        return steer0 + np.minimum(np.maximum(target - steer0, -reach), reach)

    def _speed_profile(self, v0: float, cmd: DriveCommand, t: np.ndarray) -> np.ndarray:
        """The speed at times `t` after the start, under `cmd`, from speed `v0`."""
        p = self.params
        if cmd.brake or cmd.speed_mps == 0.0:
            return _braking(v0, p.max_decel_mps2, t)
        target = min(p.max_speed_mps, max(p.min_speed_mps, cmd.speed_mps))
        if v0 == target:
            return np.full_like(t, target)
        if v0 * target < 0.0:
            # Reversing brakes to rest first, as a hobby ESC does, then drives off from rest.
            t_rest = abs(v0) / p.max_decel_mps2
            off = _first_order(0.0, target, p.max_accel_mps2, p.speed_time_constant_s,
                               np.maximum(t - t_rest, 0.0))
            return np.where(t < t_rest, _braking(v0, p.max_decel_mps2, t), off)
        # Speeding up is limited by the motor, slowing down by the tyres.
        limit = p.max_accel_mps2 if abs(target) > abs(v0) else p.max_decel_mps2
        return _first_order(v0, target, limit, p.speed_time_constant_s, t)


def _braking(v0: float, decel: float, t: np.ndarray) -> np.ndarray:
    """Constant deceleration from v0 down to rest (never past it), at times t."""
    return np.copysign(np.maximum(abs(v0) - decel * t, 0.0), v0)


def _first_order(v0: float, target: float, limit: float, time_constant: float,
                 t: np.ndarray) -> np.ndarray:
    """Solution of v' = (target - v) / time_constant with |v'| <= limit, from v0, at times t.

    While the wanted rate exceeds the limit the speed changes linearly at the limit; from the
    moment it does not, it closes the remaining gap exponentially.
    """
    gap = target - v0
    direction = math.copysign(1.0, gap)
    t_linear = max(abs(gap) - limit * time_constant, 0.0) / limit
    v_switch = v0 + direction * limit * t_linear
    tail = target - (target - v_switch) * np.exp(-np.maximum(t - t_linear, 0.0) / time_constant)
    if t_linear <= 0.0:  # the wanted rate never exceeds the limit: no linear part
        return tail
    linear = v0 + direction * limit * t
    return np.where(t < t_linear, linear, tail)


def _cumulative_trapezoid(rate: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Integral of samples `rate` (along the last axis, `dt` apart) up to each; starts at 0."""
    out = np.zeros(rate.shape)
    ((0.5 * dt) * (rate[..., 1:] + rate[..., :-1])).cumsum(axis=-1, out=out[..., 1:])
    return out
