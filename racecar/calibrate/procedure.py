"""The calibration procedure: scans and telemetry in, drive requests out, run by run.

The car measures itself with its lidar, in a straight lane with a wall across its end (and, for
steering, a wall beside: the side `[drive] side` names), seen per scan by
`racecar.calibrate.view.lane_view`. The runs, each from rest, one after the other toward the
wall (the car never reverses: the lidar does not see behind it), are recorded as
`racecar.calibrate.runs.Run`s, whose fits give the estimates:

1. **Steering** (`steering`): at `STEERING_SPEED_FRACTION` of the cap the car drives segments
   at the servo positions of 0 and +-`STEERING_TEST_RAD` of believed steering (the sign chosen
   to bring the heading back), then one at each end of the servo's range (the locks), past the
   config's steering limit: the daemon drives this procedure on `drive_config`, whose limit is
   the loader's widest, so only the servo's range clips. Later runs drive straight with the
   servo position the small segments measured, and steer back to the start's heading.
2. **Speed and braking** (`speed`, `brake`): at `SPEED_FRACTIONS` of the cap, a step from
   rest, a steady window, a brake.

How long the segments, locks, windows and rests last is the config's `[calibrate]`.

A run is cut short, braking, when the free distance ahead less the stopping distance falls
below `END_MARGIN_M`; a stop the procedure did not ask for (the gate, a device fault, a hold)
ends the whole calibration, braked, with what was measured so far. Time is the lidar's clock
mapped onto the host's (`Calibration.time_offset_s`, the least latency seen), so a late scan
does not move its sample.

What it must not do: write to the VESC or look at a clock. It returns requests (a desired
`DriveCommand`, which the caller passes through the pipeline and its gate, or a brake), and the
caller (`racecar.calibrate.cli`) carries them out.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drivers.types import Beam, Scan, Telemetry
from racecar.calibrate.fits import gain_fit
from racecar.calibrate.runs import (
    Estimate,
    Kind,
    Run,
    RunFits,
    Sample,
    Segment,
    SteeringFit,
    estimates,
)
from racecar.calibrate.view import FRONT_HALF_WIDTH_M, SIDE_MAX_M, SIDE_REACH_M, LaneView, lane_view
from racecar.config import CarConfig, Config
from racecar.control.command import DriveCommand

PHASES = ("speed", "brake", "steering")
DEFAULT_MAX_SPEED_MPS = 2.0
SPEED_FRACTIONS = (0.25, 0.5, 0.75)  # of the cap: the straight runs' setpoints
STEERING_SPEED_FRACTION = 0.5  # of the cap
STEERING_TEST_RAD = 0.1  # believed steering of the small turning segments
SMALL_SEGMENTS = 3  # one straight, then one each way
SETTLE_MIN_S = 0.3  # at least this long after the step before the speed may count as steady
STEADY_SPAN_S = 0.15  # steady: ERPM changed less than STEADY_TOLERANCE over this long
STEADY_TOLERANCE = 0.02
STEADY_TIMEOUT_S = 4.0
REST_SCANS_FIRST = 10  # scans at rest before the first run: the lane check
REST_SPEED_MPS = 0.03
JUMP_M = 0.15  # the wall ahead nearer by this (beyond the car's travel) between scans: not it
END_MARGIN_M = 0.6  # free distance ahead kept beyond the stopping distance
PLAN_ACCEL_MPS2 = 2.0  # planning only: a slow car's figures, so the plan's space is enough
PLAN_DECEL_MPS2 = 3.0
PLAN_DELAY_S = 0.1
HEADING_GAIN = 1.0  # straight runs: steering (rad) per rad of heading error
HEADING_LIMIT_RAD = 0.15  # the locks may leave the car turned by a few tenths of a radian
AHEAD_CONE_RAD = math.radians(2.0)  # the beams "straight ahead" that say why no wall is seen
# The loader's upper bound of car.max_steering_deg.
WIDEST_STEERING_DEG = next(f.metadata["hi"] for f in dataclasses.fields(CarConfig)
                           if f.name == "max_steering_deg")


def drive_config(config: Config, phases: Sequence[str]) -> Config:
    """The config the daemon drives the calibration on: with steering, the config's steering
    limit widened to the loader's widest (the locks must go past it to find the real one);
    the servo's range (`[actuation] servo_min`, `servo_max`) still clips, and the gate judges
    every command on the arc it asks for."""
    if "steering" not in phases:
        return config
    return dataclasses.replace(config, car=dataclasses.replace(
        config.car, max_steering_deg=WIDEST_STEERING_DEG))


@dataclass(frozen=True, slots=True)
class Request:
    """What to do on this scan: drive `command` (through the gate), or brake (`command` None)."""

    command: DriveCommand | None
    reason: str = ""


class Calibration:
    """The procedure as a state machine: `step()` once per scan; `done` once it has ended,
    `outcome` then says how; `estimates()` at any time gives what was measured so far."""

    def __init__(self, config: Config, phases: Sequence[str] = PHASES,
                 max_speed_mps: float = DEFAULT_MAX_SPEED_MPS) -> None:
        unknown = sorted(set(phases) - set(PHASES))
        if unknown:
            raise ValueError(f"unknown calibration part {unknown[0]!r} (known: {', '.join(PHASES)})")
        self.config = config
        self.phases = tuple(p for p in PHASES if p in phases)
        self.max_speed_mps = max_speed_mps
        self.runs: list[Run] = []
        plan: list[Run] = []
        if "steering" in self.phases:
            plan.append(Run(Kind.STEERING, STEERING_SPEED_FRACTION * max_speed_mps))
        if "speed" in self.phases or "brake" in self.phases:
            plan += [Run(Kind.STRAIGHT, f * max_speed_mps) for f in SPEED_FRACTIONS]
        self._plan = plan
        self.done = False
        self.outcome = ""
        self.failed = False
        self.time_offset_s = math.inf  # host minus lidar clock, least seen
        self._state = "rest"
        self._rest_since: float | None = None
        self._rest_scans = 0
        self._last: Request = Request(None, "calibrate: at rest")
        self._heading0 = math.nan
        self._servo_fit: SteeringFit | None = None
        self._erpm_gain: float | None = None

    # -- space ------------------------------------------------------------------------------

    def needed_m(self, runs: Sequence[Run]) -> float:
        """The free distance ahead of the bumper the runs need (planning figures), plus the margin."""
        total, t = END_MARGIN_M, self.config.calibrate
        for run in runs:
            v = run.speed_mps
            hold = (SMALL_SEGMENTS * t.segment_s + 2 * (t.lock_min_s + t.lock_extra_s)
                    if run.kind is Kind.STEERING else t.window_s)
            total += (v * v / (2 * PLAN_ACCEL_MPS2) + v * (SETTLE_MIN_S + STEADY_SPAN_S + hold)
                      + v * PLAN_DELAY_S + v * v / (2 * PLAN_DECEL_MPS2))
        return total

    def _stopping_m(self, v: float) -> float:
        return v * PLAN_DELAY_S + v * v / (2 * PLAN_DECEL_MPS2) + END_MARGIN_M

    # -- the state machine ------------------------------------------------------------------

    def step(self, scan: Scan, telemetry: Telemetry | None, written: DriveCommand | None,
             may_drive: bool, now_s: float) -> Request:
        """One scan. `written`: the command last written to the VESC (to see a stop that was
        not asked for); `may_drive`: the daemon allows driving (its supervisor, the dead-man):
        a run starts only then."""
        if self.done:
            return Request(None, f"calibrate: {self.outcome}")
        self.time_offset_s = min(self.time_offset_s, scan.host_time_s - scan.sensor_time_s)
        if self._last.command is not None and written is not None and written.brake \
                and written.reason != self._last.reason:
            return self._end(f"stopped by {written.reason or 'a brake'} during a run", failed=True)
        view = lane_view(scan, self.config.drive.side, self.config.car.front_m)
        erpm = telemetry.erpm if telemetry is not None else math.nan
        sample = Sample(scan.sensor_time_s, view.front_m, view.heading_rad, erpm,
                        telemetry.duty if telemetry is not None else math.nan,
                        telemetry.host_time_s if telemetry is not None else math.nan)
        speed = abs(erpm - self.config.actuation.speed_to_erpm_offset) / abs(self._gain())
        if self._state == "rest":
            request = self._at_rest(scan, view, speed, may_drive, now_s)
        else:
            run = self.runs[-1]
            run.samples.append(sample)
            run.host_s.append(now_s)
            request = self._in_run(run, view, speed, now_s)
        self._last = request
        return request

    def _gain(self) -> float:
        return self._erpm_gain if self._erpm_gain else self.config.actuation.speed_to_erpm_gain

    def _at_rest(self, scan: Scan, view: LaneView, speed: float, may_drive: bool,
                 now_s: float) -> Request:
        resting = speed < REST_SPEED_MPS  # no telemetry (NaN): not known to be at rest
        if not resting or not may_drive:
            self._rest_since, self._rest_scans = None, 0
            return Request(None, "calibrate: waiting at rest")
        if self._rest_since is None:
            self._rest_since = now_s
        self._rest_scans += 1
        if not self._plan:
            return self._end("done")
        first = not self.runs
        rested = now_s - self._rest_since >= self.config.calibrate.rest_s
        if not rested or (first and self._rest_scans < REST_SCANS_FIRST):
            return Request(None, "calibrate: waiting at rest")
        free = view.front_m - self.config.car.front_m
        need = self.needed_m(self._plan)
        if first:
            problem = self._lane_problem(scan, view, free, need)
            if problem:
                return self._end(problem, failed=True)
            self._heading0 = view.heading_rad
        elif not free >= self.needed_m(self._plan[:1]):
            return self._end(f"stopped early: {free:.2f} m free ahead, the next run needs "
                             f"{self.needed_m(self._plan[:1]):.2f} m", failed=True)
        run = self._plan.pop(0)
        run.t_cmd = now_s
        self.runs.append(run)
        self._state = "accel"
        return self._drive(run, 0.0, view)

    def _lane_problem(self, scan: Scan, view: LaneView, free: float, need: float) -> str:
        side = self.config.drive.side.value
        if not math.isfinite(view.front_m):
            ahead = scan.beams[np.abs(scan.angles_rad) <= AHEAD_CONE_RAD]
            if ahead.size and np.count_nonzero(ahead == Beam.NO_ECHO) > ahead.size / 2:
                # Nothing echoes straight ahead: a wall may be there, beyond what the lidar sees.
                return (f"sees no wall ahead: the beams straight ahead have no echo, so the wall "
                        f"across the lane is beyond the lidar's range (it sees a light wall "
                        f"farther than a dark one): move the car nearer to the wall, leaving "
                        f"{need:.1f} m free ahead of the bumper")
            return (f"needs a straight lane with a wall ahead across it (within "
                    f"{FRONT_HALF_WIDTH_M:.1f} m either side of the car's path): none seen")
        if "steering" in self.phases and not math.isfinite(view.side_m):
            return (f"needs a straight wall on the {side} ({SIDE_MAX_M:.1f} m away at most, "
                    f"along {SIDE_REACH_M:.0f} m ahead and behind) for steering: none seen")
        if free < need:
            return (f"needs {need:.1f} m free ahead of the bumper for these runs at up to "
                    f"{self.max_speed_mps:.1f} m/s, sees {free:.2f} m: move the car back, or "
                    f"lower --max-speed")
        return ""

    def _in_run(self, run: Run, view: LaneView, speed: float, now_s: float) -> Request:
        free = view.front_m - self.config.car.front_m
        before, travel = math.nan, 0.0
        if len(run.samples) > 1:
            prev, this = run.samples[-2], run.samples[-1]
            before = prev.front_m
            # What the car may have covered since (a stalled host skips scans: 0.2 m at 1 m/s).
            travel = self.max_speed_mps * max(this.sensor_s - prev.sensor_s, 0.0)
        if before - view.front_m > JUMP_M + travel or (math.isfinite(before)
                                                       and not math.isfinite(view.front_m)):
            run.complete = False
            return self._end(f"stopped: something entered the lane ahead (the wall ahead was "
                             f"{before:.2f} m away, now {view.front_m:.2f} m)", failed=True)
        if self._state == "brake":
            if speed < REST_SPEED_MPS:
                if self._rest_since is None:
                    self._rest_since = now_s
                if now_s - self._rest_since >= self.config.calibrate.rest_s:
                    run.complete = True
                    self._finish_run(run)
                    self._state, self._rest_scans = "rest", 0
            else:
                self._rest_since = None
            return Request(None, "calibrate: brake test")
        if not free > self._stopping_m(speed):  # NaN too: no wall ahead, no distance
            return self._brake(run, now_s)
        if self._state == "accel":
            if now_s - run.t_cmd > STEADY_TIMEOUT_S:
                return self._end(f"no steady speed within {STEADY_TIMEOUT_S:.0f} s of the step",
                                 failed=True)
            if now_s - run.t_cmd >= SETTLE_MIN_S and _steady(run):
                run.t_steady = now_s
                self._state = "hold"
                if run.kind is Kind.STEERING:
                    run.segments.append(Segment(now_s, math.nan, 0.0))
            return self._drive(run, 0.0, view)
        # hold
        if run.kind is Kind.STRAIGHT:
            if now_s - run.t_steady >= self.config.calibrate.window_s:
                return self._brake(run, now_s)
            return self._drive(run, 0.0, view)
        return self._steer(run, view, now_s)

    def _steer(self, run: Run, view: LaneView, now_s: float) -> Request:
        """A steering run's segments: the small ones (0, then +-STEERING_TEST_RAD, the first
        sign bringing the heading back), then the two locks, the first toward the start's
        heading; a lock goes on past `lock_min_s` while it turns the car back toward it (the
        `[calibrate]` durations)."""
        seg = run.segments[-1]
        turned = view.heading_rad - self._heading0
        back = -math.copysign(1.0, turned) if math.isfinite(turned) else 1.0
        elapsed, t = now_s - seg.start_s, self.config.calibrate
        if seg.lock:
            toward = seg.believed_rad * back > 0  # still turning the car back
            if elapsed < t.lock_min_s or (toward and elapsed < t.lock_min_s + t.lock_extra_s):
                return self._drive(run, seg.believed_rad, view)
        elif elapsed < t.segment_s:
            return self._drive(run, seg.believed_rad, view)
        seg.end_s = now_s
        locks = [x for x in run.segments if x.lock]
        if len(locks) == 2:
            return self._brake(run, now_s)
        if len(run.segments) < SMALL_SEGMENTS:
            used = {math.copysign(1.0, x.believed_rad) for x in run.segments if x.believed_rad}
            sign = -back if back in used else back
            nxt = Segment(now_s, math.nan, sign * STEERING_TEST_RAD)
        else:
            side = -math.copysign(1.0, locks[0].believed_rad) if locks else back
            nxt = Segment(now_s, math.nan, self._lock_rad(side), lock=True)
        run.segments.append(nxt)
        return self._drive(run, nxt.believed_rad, view)

    def _lock_rad(self, side: float) -> float:
        """The believed steering of the servo's end on `side` (+1 left): the pipeline clips
        a command to the servo's range, so asking this much gives that end exactly."""
        act = self.config.actuation
        ends = [(end - act.steering_to_servo_offset) / act.steering_to_servo_gain
                for end in (act.servo_min, act.servo_max)]
        return max(ends) if side > 0 else min(ends)

    def _drive(self, run: Run, believed_rad: float, view: LaneView) -> Request:
        """Drive at the run's speed. Steering runs command the believed angle; straight runs
        steer toward the start's heading with the servo as measured (when it was)."""
        if run.kind is Kind.STEERING:
            steering = believed_rad
        else:
            error = view.heading_rad - self._heading0 if math.isfinite(view.heading_rad) else 0.0
            if not math.isfinite(error):
                error = 0.0
            true = min(max(-HEADING_GAIN * error, -HEADING_LIMIT_RAD), HEADING_LIMIT_RAD)
            steering = self._believed_for(true)
        return Request(DriveCommand(run.speed_mps, steering), "")

    def _believed_for(self, true_rad: float) -> float:
        """The steering (in the config's belief) whose servo position gives `true_rad`."""
        act = self.config.actuation
        if self._servo_fit is None:
            return true_rad
        fit = self._servo_fit
        servo = fit.gain.value * true_rad + fit.offset.value
        return (servo - act.steering_to_servo_offset) / act.steering_to_servo_gain

    def _brake(self, run: Run, now_s: float) -> Request:
        if self._state == "hold" and run.kind is Kind.STEERING and run.segments \
                and math.isnan(run.segments[-1].end_s):
            run.segments[-1].end_s = now_s
        if math.isnan(run.t_steady):
            run.t_steady = now_s
        run.t_brake = now_s
        self._state, self._rest_since = "brake", None
        return Request(None, "calibrate: brake test")

    def _end(self, outcome: str, failed: bool = False) -> Request:
        self.done, self.outcome, self.failed = True, outcome, failed
        return Request(None, f"calibrate: {outcome}")

    def _finish_run(self, run: Run) -> None:
        """What later runs use at once: the servo's line after steering, the ERPM gain."""
        fits = self._fits()
        if run.kind is Kind.STEERING:
            self._servo_fit = fits.steering([run]) or self._servo_fit
            return
        points = fits.speed_points(self.runs)
        if points:
            offset = self.config.actuation.speed_to_erpm_offset
            self._erpm_gain = gain_fit([p.speed.value for p in points],
                                       [p.erpm - offset for p in points]).value

    def _fits(self) -> RunFits:
        return RunFits(self.config, self.time_offset_s, self._gain(), self.max_speed_mps)

    def timed_brakes(self) -> list[tuple[float, float]]:
        """The brakes the delay's estimate rests on: when each was asked for (host clock, s)
        and its weight in the estimate (the inverse variance, as `combine` weighs it)."""
        r = self._fits().rates(self.runs)
        return [(t, 1.0 / max(f.sigma, 1e-9) ** 2) for t, f in zip(r.delay_brakes_s, r.delay)]

    def estimates(self) -> list[Estimate]:
        """Every value measured so far, keyed by its config key (those of the chosen parts)."""
        return estimates(self._fits(), self.runs, self.phases)


def _steady(run: Run) -> bool:
    """The ERPM changed by less than STEADY_TOLERANCE (relative) over the last STEADY_SPAN_S."""
    host = np.array(run.host_s)
    recent = host >= host[-1] - STEADY_SPAN_S
    if host[-1] - host[0] < STEADY_SPAN_S or np.count_nonzero(recent) < 3:
        return False
    erpm = np.array([s.erpm for s in run.samples])[recent]
    if not np.isfinite(erpm).all() or abs(erpm.mean()) < 1e-9:
        return False
    return float(erpm.max() - erpm.min()) <= STEADY_TOLERANCE * abs(float(erpm.mean()))
