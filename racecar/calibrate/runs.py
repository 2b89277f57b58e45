"""The calibration's record of its runs, and the estimates the fits make of them.

A `Run` is one drive from rest to rest: what the procedure (`racecar.calibrate.procedure`) asked for
and when (host clock), and per scan a `Sample` (the lane's view in the lidar's clock, the
newest telemetry). `RunFits` turns finished runs into fits (`racecar.calibrate.fits`), and
`estimates` into one `Estimate` per config key:

- **Steering**, the steering run's segments: per segment the heading turns at
  omega = v tan(delta) / wheelbase (v the rear axle's, from the wall ahead), so
  delta = atan(omega wheelbase / v).
  The small segments give servo = gain x delta + offset (`steering_to_servo_gain`, `_offset`);
  the two at the servo's ends (`Segment.lock`) give the real steering limit
  (`car.max_steering_deg`): where a lock's delta stops short of the servo's line by more than
  its uncertainty, the wheels hit their stop there. A lock that follows the line shows only
  that the servo's range ends first, and gives no limit.
- **Speed**, each straight run's steady window: v = -d(front)/dt / cos(heading) against the
  mean ERPM and duty the VESC reported: `speed_to_erpm_gain`, `duty_per_mps`.
- **Acceleration, braking, delay**: the motor's ERPM ramp (`onset_fit`, late replies left
  out) says when the step and the brake began; the delay is the brake's onset less its
  command (`actuation_delay_s`). From the onset, the range's quadratic (the car's rate) and
  the ERPM ramp through the measured gain (the wheels') each give a rate, combined over the
  runs; where the two agree within their uncertainties their mean is the estimate, else the
  gate's safe side: the larger acceleration (`max_accel_mps2`), the smaller braking
  (`brake_decel_mps2`: sliding tyres slow the wheels more than the car).

What it must not do: decide what the car does next, or look at a clock.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from racecar.calibrate.fits import (
    MIN_RAMP_SAMPLES,
    Fit,
    combine,
    gain_fit,
    line_fit,
    onset_fit,
    quadratic_fit,
    servo_line,
)
from racecar.config import Config
from racecar.control.actuation import servo_position

SEGMENT_SETTLE_S = 0.12  # after a small servo change: the servo's slew and the actuation delay
LOCK_SETTLE_S = 0.25  # after a change to a lock: the servo's slew across the range, the delay
MIN_SEGMENT_SCANS = 5
ACCEL_MIN_FRACTION = 0.5  # of the speed cap: slower steps reach their speed too soon to fit
ACCEL_WINDOW_FRACTION = 0.6  # the step's range is fitted until this fraction of the speed
RISE_TOP_FRACTION = 0.65  # the step's ERPM ramp is a line to here (a motor's torque falls later)
BRAKE_LEVEL_S = 0.1  # the ERPM this long before a brake is the level its ramp falls from
SATURATION_MIN_RAD = 0.01  # a lock this far (and 3 sigma) short of the servo's line has hit its stop


@dataclass(frozen=True, slots=True)
class Sample:
    """One scan's view and the newest telemetry at it; times in the lidar's clock."""

    sensor_s: float
    front_m: float
    heading_rad: float
    erpm: float
    duty: float
    telemetry_s: float  # host time of the telemetry reply (the ERPM's own time)


class Kind(str, enum.Enum):
    STRAIGHT = "straight"
    STEERING = "steering"


@dataclass(slots=True)
class Segment:
    """One servo position of a steering run: host times, the believed steering commanded,
    and whether it is a servo end (a lock)."""

    start_s: float
    end_s: float
    believed_rad: float
    lock: bool = False


@dataclass(slots=True)
class Run:
    """One run from rest: what it asked for, when, and what was seen."""

    kind: Kind
    speed_mps: float
    samples: list[Sample] = field(default_factory=list)
    host_s: list[float] = field(default_factory=list)  # each sample's host time
    t_cmd: float = math.nan  # host time of the step
    t_steady: float = math.nan
    t_brake: float = math.nan
    segments: list[Segment] = field(default_factory=list)
    complete: bool = False


@dataclass(frozen=True, slots=True)
class Estimate:
    key: str  # "actuation.speed_to_erpm_gain"
    before: float
    measured: float
    uncertainty: float
    samples: int


@dataclass(frozen=True, slots=True)
class SpeedPoint:
    """A straight run's steady window: the true speed and what the VESC said meanwhile."""

    speed: Fit  # m/s, from the wall ahead
    erpm: float
    duty: float


@dataclass(frozen=True, slots=True)
class SteeringFit:
    """The servo's line, and the steering limit where a lock showed one (rad, else None)."""

    gain: Fit
    offset: Fit
    limit: Fit | None


@dataclass(slots=True)
class Rates:
    """The straight runs' rates: each a list of one fit per run that showed it."""

    car_up: list[Fit] = field(default_factory=list)  # m/s^2, from the range
    wheels_up: list[Fit] = field(default_factory=list)  # m/s^2, from the ERPM ramp
    car_down: list[Fit] = field(default_factory=list)
    wheels_down: list[Fit] = field(default_factory=list)
    delay: list[Fit] = field(default_factory=list)  # s, from the brake to the ERPM's fall
    delay_brakes_s: list[float] = field(default_factory=list)  # each delay's brake (host clock)


class RunFits:
    """The fits over runs, given the host-minus-lidar clock offset (`time_offset_s`) and the
    ERPM gain to turn the wheels' ERPM into m/s (the measured one, once there is one)."""

    def __init__(self, config: Config, time_offset_s: float, erpm_gain: float,
                 max_speed_mps: float) -> None:
        self.config = config
        self.time_offset_s = time_offset_s
        self.erpm_gain = erpm_gain
        self.max_speed_mps = max_speed_mps

    def _times(self, run: Run) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Host-clock times of the run's samples (from the lidar's clock), fronts, headings, ERPM."""
        s = run.samples
        t = np.array([x.sensor_s for x in s]) + self.time_offset_s
        return (t, np.array([x.front_m for x in s]), np.array([x.heading_rad for x in s]),
                np.array([x.erpm for x in s]))

    def _axle_speed(self, front_rate: float, omega: float, heading: float) -> float:
        """The rear axle's speed (m/s) from the wall ahead's rate: the lidar rides rear_axle_m
        ahead of the axle the car turns about, so down the lane it moves at
        v cos(h) - omega rear_axle_m sin(h), not v cos(h) (2 % at a lock, 3 % in a straight
        run steering back from one)."""
        ahead = self.config.car.rear_axle_m
        return (-front_rate + omega * ahead * math.sin(heading)) / math.cos(heading)

    def speed_points(self, runs: Sequence[Run]) -> list[SpeedPoint]:
        out = []
        for run in runs:
            if run.kind is not Kind.STRAIGHT or not run.complete:
                continue
            t, front, heading, erpm = self._times(run)
            host = np.array(run.host_s)
            w = (host >= run.t_steady) & (host < run.t_brake) & np.isfinite(front)
            if np.count_nonzero(w) < MIN_SEGMENT_SCANS:
                continue
            along, _ = line_fit(t[w], front[w])
            seen = w & np.isfinite(heading)
            omega = line_fit(t[seen], heading[seen])[0].value if np.count_nonzero(seen) > 2 else 0.0
            h = float(heading[seen].mean()) if seen.any() else 0.0
            duty = np.array([x.duty for x in run.samples])[w]
            out.append(SpeedPoint(Fit(self._axle_speed(along.value, omega, h),
                                      along.sigma / math.cos(h), along.samples),
                                  float(np.nanmean(erpm[w])), float(np.nanmean(duty))))
        return out

    def _segment_deltas(self, run: Run) -> list[tuple[Segment, Fit]]:
        """Each segment's true steering angle (rad) from its yaw rate and speed."""
        wheelbase = self.config.car.wheelbase_m
        t, front, heading, _ = self._times(run)
        host = np.array(run.host_s)
        out = []
        for seg in run.segments:
            settle = LOCK_SETTLE_S if seg.lock else SEGMENT_SETTLE_S
            w = ((host >= seg.start_s + settle) & (host < seg.end_s) & np.isfinite(front)
                 & np.isfinite(heading))
            if np.count_nonzero(w) < MIN_SEGMENT_SCANS:
                continue
            omega, _ = line_fit(t[w], heading[w])
            along, _ = line_fit(t[w], front[w])
            v = self._axle_speed(along.value, omega.value, float(heading[w].mean()))
            if v <= 0.05:
                continue
            x = omega.value * wheelbase / v
            # d delta / d omega; the speed's own error is a fraction of a percent here.
            sigma = omega.sigma * wheelbase / v / (1.0 + x * x)
            out.append((seg, Fit(math.atan(x), sigma, omega.samples)))
        return out

    def steering(self, runs: Sequence[Run]) -> SteeringFit | None:
        act = self.config.actuation
        small: list[tuple[float, Fit]] = []
        locks: list[tuple[float, Fit]] = []
        for run in runs:
            if run.kind is not Kind.STEERING:
                continue
            for seg, delta in self._segment_deltas(run):
                servo = servo_position(seg.believed_rad, act)
                if seg.lock:
                    locks.append((servo, delta))
                else:
                    small.append((servo, delta))
        if len(small) < 3 or len({np.sign(round(d.value, 3)) for _, d in small}) < 2:
            return None
        gain, offset = servo_line([s for s, _ in small], [d.value for _, d in small])
        scans = sum(d.samples for _, d in small)  # the segments' scans the line rests on
        gain, offset = Fit(gain.value, gain.sigma, scans), Fit(offset.value, offset.sigma, scans)
        stops = []
        for servo, delta in locks:
            line = (servo - offset.value) / gain.value  # the angle the servo's line gives there
            # The line's own uncertainty at the servo's end, from the offset's and the gain's.
            sigma_line = math.hypot(offset.sigma, line * gain.sigma) / abs(gain.value)
            short = abs(line) - abs(delta.value)
            if short > max(3.0 * math.hypot(delta.sigma, sigma_line), SATURATION_MIN_RAD):
                stops.append(Fit(abs(delta.value), delta.sigma, delta.samples))
        # Either way: the smaller stop, which the other side reaches too.
        limit = min(stops, key=lambda f: f.value) if stops else None
        return SteeringFit(gain, offset, limit)

    def _telemetry(self, run: Run) -> tuple[np.ndarray, np.ndarray]:
        """The run's telemetry replies, each once: their host times and ERPM."""
        seen = {x.telemetry_s: x.erpm for x in run.samples if math.isfinite(x.telemetry_s)}
        times = np.array(sorted(seen))
        return times, np.array([seen[t] for t in times])

    def _wheels(self, slope: Fit, sign: float = 1.0) -> Fit:
        """An ERPM ramp as the wheels' acceleration (m/s^2), through the ERPM gain."""
        gain = abs(self.erpm_gain)
        return Fit(sign * slope.value / gain, slope.sigma / gain, slope.samples)

    def rates(self, runs: Sequence[Run]) -> Rates:
        """Per straight run: the step's acceleration (the car's, the wheels'), the brake's
        deceleration (the car's, the wheels') and its delay."""
        out = Rates()
        for run in runs:
            if run.kind is not Kind.STRAIGHT or not run.complete:
                continue
            t, front, _, erpm = self._times(run)
            host = np.array(run.host_s)
            ok = np.isfinite(front)
            steady = float(np.nanmean(erpm[(host >= run.t_steady) & (host < run.t_brake)]))
            if not math.isfinite(steady) or steady == 0.0:
                continue
            tel_t, tel_erpm = self._telemetry(run)
            rising = (tel_t > run.t_cmd) & (tel_t < run.t_steady)
            start = onset_fit(tel_t[rising], tel_erpm[rising], 0.0, 0.05, RISE_TOP_FRACTION, steady)
            if start is not None and run.speed_mps >= ACCEL_MIN_FRACTION * self.max_speed_mps:
                onset = start.start.value
                end = onset + ACCEL_WINDOW_FRACTION * (start.end_s - onset)
                w = ok & (t >= run.t_cmd - 0.15) & (t <= end)
                if np.count_nonzero(w) >= MIN_SEGMENT_SCANS:
                    out.car_up.append(quadratic_fit(t[w], -front[w], onset, run.t_cmd, False))
                    out.wheels_up.append(self._wheels(start.slope))
            after = tel_t > run.t_brake
            # The ramp falls from the speed at the brake: the window's mean is lower while the
            # car still creeps up its speed response's tail (by ~1 %: 3 ms at 4 m/s^2).
            last = (tel_t > run.t_brake - BRAKE_LEVEL_S) & ~after
            level = float(tel_erpm[last].mean()) if np.count_nonzero(last) >= 2 else steady
            stop = onset_fit(tel_t[after], tel_erpm[after], level, 0.05, 0.9, 0.0)
            if stop is None or stop.start.samples < MIN_RAMP_SAMPLES:
                continue  # a slow run stops within a few replies: too few to time it
            onset = stop.start.value
            out.delay.append(Fit(onset - run.t_brake, stop.start.sigma, stop.start.samples))
            out.delay_brakes_s.append(run.t_brake)
            w = ok & (t >= max(run.t_steady, run.t_brake - 0.3)) & (t < stop.end_s - 0.01)
            if np.count_nonzero(w) >= MIN_SEGMENT_SCANS + 1:
                out.car_down.append(quadratic_fit(t[w], front[w], onset, run.t_brake, True))
                out.wheels_down.append(self._wheels(stop.slope, -1.0))
        return out


def agreed(car: Fit | None, wheels: Fit | None, larger: bool) -> Fit | None:
    """One rate from the car's and the wheels': their inverse-variance mean where they agree
    within two standard deviations, else the larger (`larger`) or the smaller one."""
    if car is None or wheels is None:
        return car or wheels
    if abs(car.value - wheels.value) <= 2.0 * math.hypot(car.sigma, wheels.sigma):
        return combine([car, wheels])
    pick = max if larger else min
    return pick(car, wheels, key=lambda f: f.value)


def estimates(fits: RunFits, runs: Sequence[Run], phases: Sequence[str]) -> list[Estimate]:
    """Every value measured so far, keyed by its config key (those of the chosen parts)."""
    cfg = fits.config
    act, safety = cfg.actuation, cfg.safety
    out: list[Estimate] = []

    def add(key: str, before: float, fit: Fit | None) -> None:
        if fit is not None and math.isfinite(fit.value):
            out.append(Estimate(key, before, fit.value, fit.sigma, fit.samples))

    if "steering" in phases:
        steering = fits.steering(runs)
        if steering is not None:
            add("actuation.steering_to_servo_gain", act.steering_to_servo_gain, steering.gain)
            add("actuation.steering_to_servo_offset", act.steering_to_servo_offset,
                steering.offset)
            if steering.limit is not None:
                lim = steering.limit
                add("car.max_steering_deg", cfg.car.max_steering_deg,
                    Fit(math.degrees(lim.value), math.degrees(lim.sigma), lim.samples))
    if "speed" in phases:
        points = fits.speed_points(runs)
        if points:
            v = [p.speed.value for p in points]
            sv = [p.speed.sigma for p in points]
            n = sum(p.speed.samples for p in points)
            erpm = gain_fit(v, [p.erpm - act.speed_to_erpm_offset for p in points], sv)
            duty = gain_fit(v, [p.duty for p in points], sv)
            add("actuation.speed_to_erpm_gain", act.speed_to_erpm_gain,
                Fit(erpm.value, erpm.sigma, n))
            add("actuation.duty_per_mps", act.duty_per_mps, Fit(duty.value, duty.sigma, n))
    if "brake" in phases:
        r = fits.rates(runs)
        add("safety.max_accel_mps2", safety.max_accel_mps2,
            agreed(combine(r.car_up), combine(r.wheels_up), larger=True))
        add("safety.brake_decel_mps2", safety.brake_decel_mps2,
            agreed(combine(r.car_down), combine(r.wheels_down), larger=False))
        add("safety.actuation_delay_s", safety.actuation_delay_s, combine(r.delay))
    return out
