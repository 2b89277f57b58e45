"""DriveCommand to VESC units, against the MIT/F1TENTH constants (protocols §2.7-2.8)."""

from __future__ import annotations

import math

import pytest

from drivers.types import Telemetry
from racecar.config import parse_config
from racecar.control.actuation import (
    Actuator,
    MotorMode,
    Setpoint,
    measured_speed_mps,
    servo_position,
    steering_range_rad,
)
from racecar.control.command import STOP, DriveCommand


def actuator(**actuation) -> Actuator:
    config = parse_config({"actuation": actuation})
    return Actuator(config.actuation, config.vesc.telemetry_timeout_s)


def telemetry(erpm: float, time_s: float) -> Telemetry:
    return Telemetry(erpm=erpm, duty=0.0, input_voltage_v=11.1, motor_current_a=0.0,
                     input_current_a=0.0, fet_temp_c=30.0, motor_temp_c=30.0, fault_code=0,
                     tachometer=0, tachometer_abs=0, host_time_s=time_s)


@pytest.mark.parametrize("steering,servo", [(0.0, 0.5304), (0.1, 0.5304 - 0.12135),
                                            (-0.2, 0.5304 + 0.2427), (1.0, 0.15), (-1.0, 0.85)])
def test_servo_is_gain_times_steering_plus_offset_clamped(steering, servo):
    # Gain -1.2135: left (positive) steering lowers the servo value; the limits clamp both ways.
    assert servo_position(steering, parse_config({}).actuation) == pytest.approx(servo)


def test_steering_range_is_the_servo_limits_within_the_steering_limit():
    cfg = parse_config({}).actuation
    lo, hi = steering_range_rad(cfg, math.radians(19.5))
    assert (lo, hi) == pytest.approx((-0.2634, 0.3135), abs=1e-4)  # protocols §2.8
    assert steering_range_rad(cfg, 0.2) == pytest.approx((-0.2, 0.2))


@pytest.mark.parametrize("speed,erpm", [(1.0, 4614.0), (-0.5, -2307.0), (10.0, 23250.0),
                                        (-10.0, -23250.0)])
def test_erpm_is_gain_times_speed_plus_offset_clamped(speed, erpm):
    sp = actuator(mode="erpm").setpoint(DriveCommand(speed, 0.0), None, 0.0)
    assert sp == Setpoint(MotorMode.ERPM, pytest.approx(erpm), pytest.approx(0.5304))


@pytest.mark.parametrize("speed,duty", [(1.0, 0.06), (2.5, 0.15), (-1.0, -0.06), (10.0, 0.3)])
def test_duty_is_the_calibrated_duty_per_mps_clamped(speed, duty):
    sp = actuator().setpoint(DriveCommand(speed, 0.0), telemetry(0.0, 0.0), 0.0)
    assert (sp.motor, sp.value) == (MotorMode.DUTY, pytest.approx(duty))


@pytest.mark.parametrize("mode", ["duty", "erpm"])
def test_a_braking_stop_is_the_brake_current(mode):
    sp = actuator(mode=mode).setpoint(STOP, None, 0.0)
    assert sp == Setpoint(MotorMode.BRAKE, 30.0, pytest.approx(0.5304))


def test_a_stop_without_brake_is_zero_duty_which_brakes_in_foc():
    sp = actuator().setpoint(DriveCommand(0.0, 0.0), None, 0.0)
    assert (sp.motor, sp.value) == (MotorMode.DUTY, 0.0)


def test_speed_pi_worked_by_hand():
    act = actuator(speed_pi=True)  # kp 0.02 duty/(m/s), ki 0.05 duty/m
    go = DriveCommand(1.0, 0.0)
    # 1: measured 0.5 m/s: 0.06 + 0.02 x 0.5 (no integral on the first sample)
    assert act.setpoint(go, telemetry(2307.0, 0.0), 0.0).value == pytest.approx(0.07)
    # 2: 20 ms later, integral 0.5 x 0.02 = 0.01 m: + 0.05 x 0.01
    assert act.setpoint(go, telemetry(2307.0, 0.02), 0.02).value == pytest.approx(0.0705)
    # 3: stale telemetry: feed-forward only, and the PI restarts
    assert act.setpoint(go, telemetry(2307.0, 0.02), 1.0).value == pytest.approx(0.06)
    assert act.setpoint(go, telemetry(2307.0, 1.0), 1.0).value == pytest.approx(0.07)


def test_measured_speed_is_erpm_over_the_gain():
    assert measured_speed_mps(telemetry(9228.0, 0.0), parse_config({}).actuation) == 2.0
