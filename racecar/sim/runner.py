"""The lock-step runner: world, vehicle, lidar and the daemon's own `Pipeline` in one loop.

`Simulation` is what both modes share: the world, the vehicle, the simulated lidar and the
truth (clearance, collisions, the followed wall, one trace row per scan), reduced to the result
keys. `LockStep` drives it in simulated time; `racecar.sim.hil` drives it on the wall clock
with the real daemon in the loop.

`LockStep` owns simulated time and the order of events in it. Scans are snapshots taken every
scan period (the scan the driver would deliver at that instant); the pipeline's command is issued
`[sim] processing_delay_s` later and reaches the wheels `[vehicle] actuation_delay_s` after that.
Telemetry is polled at the config's `vesc.telemetry_rate_hz` from the true speed; only the
latest poll before a scan is synthesised, since the pipeline sees no other. Between scans the
car moves in integration steps of at most `[sim] physics_step_s`, a step ending exactly where a
command takes effect, and every step's footprint is measured against the world (in one
vectorised call per scan interval), so a collision is found to within a step. Nothing here
sleeps: the loop runs as fast as the machine allows, and a run is a pure function of the
scenario and the config table (the noise comes from a generator seeded by the scenario).

The truth (distance to the followed wall, footprint clearance, collisions, stop events) and the
result keys of the simulator's issue are `Simulation`'s. This module does not parse files
(`racecar.sim.scenario`), starts no process (`racecar.sim.hil`) and draws nothing
(`racecar.sim.plots`).
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from drivers.hokuyo_models import MODELS
from drivers.types import Scan, Telemetry
from racecar.config import Config, DriveMode, FollowSide
from racecar.control.command import DriveCommand
from racecar.control.controller import InlineRunner
from racecar.control.pipeline import Pipeline
from racecar.logs.recorder import LogConfig, Recorder
from racecar.sim.lidar import SimLidar
from racecar.sim.scenario import Scenario
from racecar.sim.vehicle import Motion, Vehicle, VehicleState, wheel_command
from racecar.sim.world import World

# The car is at rest below this speed.
AT_REST_MPS = 0.01
# Telemetry that the simulator does not model (it has no motor or battery model): a 3S LiPo's
# nominal voltage, zero currents, room temperature.
NOMINAL_VOLTAGE_V = 11.1
ROOM_TEMP_C = 25.0


@dataclass(frozen=True, slots=True)
class Trace:
    """One sample per scan: true state, truth measurements and the command the pipeline gave."""

    time_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    speed_mps: np.ndarray
    wall_distance_m: np.ndarray  # lidar to the followed wall; inf when none on that side
    clearance_m: np.ndarray  # footprint to anything, as last measured
    command_speed_mps: np.ndarray
    command_steering_rad: np.ndarray
    stop: np.ndarray  # bool: the gate's command was a stop
    reason: np.ndarray  # str: the gate's command's reason ("" when it passed unchanged)


@dataclass(frozen=True, slots=True)
class RunResult:
    """A finished run: the result keys, the trace, and what a plot needs to draw the world."""

    name: str
    collided: bool
    impact_speed_mps: float
    min_clearance_m: float
    end_distance_m: float
    stopped: bool
    score: float | None
    mean_abs_error_m: float | None
    safety_stops: int
    sim_time_s: float
    wall_time_s: float
    travel_m: float  # the lidar's path length: a car held by the gate scores well but goes nowhere
    desired_distance_m: float | None  # None in straight mode
    scenario: Scenario
    trace: Trace
    end_pose: tuple[float, float, float]  # the lidar's pose at the end (at impact if collided)
    obstacle_centers: np.ndarray  # (N, 2) where the obstacles were at the end
    obstacles_present: np.ndarray  # (N,) bool

    def as_dict(self) -> dict[str, Any]:
        """The result as JSON-ready values, in the issue's key order."""
        return {
            "name": self.name,
            "collided": self.collided,
            "impact_speed_mps": round(self.impact_speed_mps, 4),
            "min_clearance_m": _rounded(self.min_clearance_m),
            "end_distance_m": _rounded(self.end_distance_m),
            "stopped": self.stopped,
            "score": None if self.score is None else round(self.score, 4),
            "mean_abs_error_m": _rounded(self.mean_abs_error_m),
            "safety_stops": self.safety_stops,
            "sim_time_s": round(self.sim_time_s, 3),
            "wall_time_s": round(self.wall_time_s, 3),
            "travel_m": round(self.travel_m, 3),
            "map": None if self.scenario.map is None else self.scenario.map.path,
        }


def _rounded(value: float | None) -> float | None:
    """4 decimals; None for no value and for infinity (nothing in sight), which JSON lacks."""
    return None if value is None or not math.isfinite(value) else round(value, 4)


def is_stop(cmd: DriveCommand) -> bool:
    """A command that holds the car: a brake, or zero speed with a reason from the gate."""
    return cmd.brake or (cmd.speed_mps == 0.0 and bool(cmd.reason))


def seed_score(errors_m: np.ndarray) -> float:
    """The seed's metric (report §3.1): 1 / (1 + 0.5 * mean |distance - desired|)."""
    return 1.0 / (1.0 + 0.5 * float(np.mean(errors_m)))


class Simulation:
    """One scenario's world, vehicle, lidar and truth; a mode decides when scans and commands
    happen (`LockStep` below, `racecar.sim.hil.Hil`) and calls, in time order: `start()` once
    at time 0, `advance(t)` to move everything on, `record(t, cmd)` once per scan, and
    `result(wall_s)` at the end."""

    def __init__(self, scenario: Scenario, config: Config) -> None:
        self.scenario = scenario
        self.config = config
        self.lidar = SimLidar(MODELS[scenario.lidar], scenario.sim.range_noise_m,
                              scenario.sim.dropout_fraction, np.random.default_rng(scenario.seed),
                              config.lidar.detection_range_m)
        x, y, heading = scenario.pose
        self.vehicle = Vehicle(scenario.vehicle, VehicleState(x, y, heading))
        # What the car's motor and servo really do (the scenario's [vehicle]), against what the
        # config believes they do (its [actuation]).
        self.true_actuation = scenario.vehicle.true_actuation(config.actuation)
        self.world = World(scenario.walls, scenario.obstacles, scenario.wall_reflectances,
                           () if scenario.map is None else scenario.map.walls)
        # A controller is scored on drive.side's wall too (the seed's score, as the follower).
        self.following = config.drive.mode in (DriveMode.WALL_FOLLOW, DriveMode.CONTROLLER)
        self._side = 1.0 if config.drive.side is FollowSide.LEFT else -1.0
        self._rows: list[tuple[float, ...]] = []
        self._reasons: list[str] = []  # one a row: the trace's text column
        self.collided = False
        self.impact_speed_mps = 0.0
        self.clearance_m = math.inf
        self.min_clearance_m = math.inf
        self.end_time_s = 0.0
        self.end_pose = scenario.pose
        self.travel_m = 0.0

    @property
    def pose(self) -> tuple[float, float, float]:
        s = self.vehicle.state
        return (s.x_m, s.y_m, s.heading_rad)

    def start(self) -> None:
        """Place the obstacles and measure the clearance at time 0."""
        start = np.array([self.pose])
        self.world.advance(np.zeros(1), self.vehicle.params.front_points(start))
        self.clearance_m = self.min_clearance_m = self.world.clearance_m(
            self.pose, self.vehicle.params.footprint_x_m, self.vehicle.params.half_width_m)
        self.collided = self.clearance_m <= 0.0  # placed inside something: nothing to run

    def advance(self, t_end: float) -> Motion:
        """Move car and world to `t_end`, measuring the clearance at every integration step.

        The run is cut at the first step where the footprint touches anything: the state
        reported is that step's (the vehicle's own state may have run on by one interval).
        """
        v, w = self.vehicle, self.world
        motion = v.advance(t_end, self.scenario.sim.physics_step_s)
        if not motion.time_s.size:
            return motion
        poses = motion.poses
        centers, present = w.advance(motion.time_s, v.params.front_points(poses))
        gaps = w.clearances(poses, v.params.footprint_x_m, v.params.half_width_m, centers,
                            present)
        hit = (gaps <= 0.0).nonzero()[0]
        last = int(hit[0]) if hit.size else len(gaps) - 1
        x = np.concatenate(([self.end_pose[0]], motion.x_m[: last + 1]))
        y = np.concatenate(([self.end_pose[1]], motion.y_m[: last + 1]))
        self.travel_m += float(np.hypot(x[1:] - x[:-1], y[1:] - y[:-1]).sum())
        self.min_clearance_m = min(self.min_clearance_m, float(gaps[: last + 1].min()))
        self.clearance_m = float(gaps[last])
        self.end_time_s = float(motion.time_s[last])
        self.end_pose = (float(poses[last, 0]), float(poses[last, 1]), float(poses[last, 2]))
        if hit.size:
            self.collided = True
            self.impact_speed_mps = abs(float(motion.speed_mps[last]))
        return motion

    def telemetry(self, v: float, time_s: float) -> Telemetry:
        """A GET_VALUES reply for true speed `v` (m/s), received at `time_s`: the ERPM and
        duty the true car's motor shows at that speed."""
        act = self.true_actuation
        return Telemetry(
            erpm=v * act.speed_to_erpm_gain + act.speed_to_erpm_offset,
            duty=max(-act.max_duty, min(act.max_duty, v * act.duty_per_mps)),
            input_voltage_v=NOMINAL_VOLTAGE_V, motor_current_a=0.0, input_current_a=0.0,
            fet_temp_c=ROOM_TEMP_C, motor_temp_c=ROOM_TEMP_C, fault_code=0, tachometer=0,
            tachometer_abs=0, host_time_s=time_s)

    def record(self, now: float, cmd: DriveCommand) -> float:
        """The trace row of the scan at `now`: the true state now and the command `cmd`.

        Returns the row's true distance to the followed wall (NaN when not following)."""
        wall = self.world.wall_distance_m(self.pose, self._side) if self.following else math.nan
        s = self.vehicle.state
        self._rows.append((now, s.x_m, s.y_m, s.heading_rad, s.speed_mps, wall,
                           self.clearance_m, cmd.speed_mps, cmd.steering_rad, is_stop(cmd)))
        self._reasons.append(getattr(cmd.reason, "value", cmd.reason))
        return wall

    def result(self, wall_s: float) -> RunResult:
        """The run reduced to the result keys, `wall_s` the wall-clock seconds it took."""
        cols = np.array(self._rows, dtype=np.float64).reshape(-1, 10).T
        trace = Trace(*cols[:9], stop=cols[9].astype(bool),
                      reason=np.array(self._reasons, dtype=str))
        stops = trace.stop
        rising = int(np.count_nonzero(stops[1:] & ~stops[:-1]) + (1 if stops[:1].any() else 0))
        desired = self.config.drive.desired_distance_m if self.following else None
        score = error = None
        seen = np.isfinite(trace.wall_distance_m)
        if desired is not None and seen.any():
            errors = np.abs(trace.wall_distance_m[seen] - desired)
            error, score = float(errors.mean()), seed_score(errors)
        at_rest = abs(self.vehicle.state.speed_mps) < AT_REST_MPS
        return RunResult(
            name=self.scenario.name, collided=self.collided,
            impact_speed_mps=self.impact_speed_mps, min_clearance_m=self.min_clearance_m,
            end_distance_m=0.0 if self.collided else self.clearance_m,
            stopped=not self.collided and at_rest, score=score, mean_abs_error_m=error,
            safety_stops=rising, sim_time_s=self.end_time_s, wall_time_s=wall_s,
            travel_m=self.travel_m, desired_distance_m=desired, scenario=self.scenario,
            trace=trace, end_pose=self.end_pose, obstacle_centers=self.world.centers.copy(),
            obstacles_present=self.world.present.copy())


class LockStep(Simulation):
    """One scenario's simulation in simulated time; `run()` carries it out once.

    With a `recorder` (`racecar.logs.recorder.Recorder`), every scan, telemetry poll, command with
    the gate's verdict and wall estimate, and the truth are recorded, in simulated time, as the
    daemon records a run on the car; `racecar report` reads the file.
    """

    def __init__(self, scenario: Scenario, config: Config, recorder: Recorder | None = None) -> None:
        super().__init__(scenario, config)
        # Lock-step: a controller's budget is its thread's CPU time, which no other process on
        # the machine can eat into (the car's daemon times it on the wall clock).
        self.pipeline = (Pipeline(config, InlineRunner(time.thread_time))
                         if config.drive.mode is DriveMode.CONTROLLER else Pipeline(config))
        self._recorder = recorder

    def run(self) -> RunResult:
        started = time.perf_counter()
        sc = self.scenario
        self.begin()
        for n_scan in range(self.scans):
            sensed = self.sense(n_scan)
            if sensed is None:
                break
            now, scan, telemetry = sensed
            self.act(now, scan, self.pipeline.step(scan, telemetry, now))
        if not self.collided:
            self.advance(sc.duration_s)
        return self.result(time.perf_counter() - started)

    # One scan's steps, in order, for `run` and for the Gymnasium environment
    # (`racecar.sim.gym_env`): `begin()` once, then per scan `sense(n)` and `act(...)`.

    @property
    def scans(self) -> int:
        """How many scans the scenario's duration holds (the first at time 0)."""
        return math.floor(self.scenario.duration_s / self.lidar.params.scan_period_s + 1e-9) + 1

    def begin(self) -> None:
        self._telemetry: Telemetry | None = None
        self._polls = 0  # telemetry polls taken so far, at multiples of the telemetry period
        self.start()
        if self._recorder is not None:
            self._recorder.config(self.config, 0.0)

    def sense(self, n_scan: int) -> tuple[float, Scan, Telemetry | None] | None:
        """Move everything on to scan `n_scan`'s time; its time, scan and the latest
        telemetry, or None when the car collided on the way."""
        now = n_scan * self.lidar.params.scan_period_s
        telemetry_period = 1.0 / self.config.vesc.telemetry_rate_hz
        before = (self.vehicle.time_s, self.vehicle.state.speed_mps)
        motion = self.advance(now)
        if self.collided:
            return None
        # The pipeline only sees the latest poll, so only that one is synthesised: the true
        # speed at its instant, read off this interval's samples.
        last_poll = math.floor(now / telemetry_period + 1e-9)
        if last_poll >= self._polls:
            t_poll = last_poll * telemetry_period
            speed = float(np.interp(t_poll, np.concatenate(([before[0]], motion.time_s)),
                                    np.concatenate(([before[1]], motion.speed_mps))))
            self._telemetry = self.telemetry(speed, t_poll)
            self._polls = last_poll + 1
            if self._recorder is not None:
                self._recorder.telemetry(self._telemetry)
        return now, self.lidar.scan(self.pose, self.world, now), self._telemetry

    def act(self, now: float, scan: Scan, cmd: DriveCommand) -> float:
        """Issue `cmd`, the answer to the scan at `now`; returns the trace row's wall distance."""
        sc = self.scenario
        self.vehicle.command(wheel_command(cmd, self.config.actuation, self.true_actuation),
                             now + sc.sim.processing_delay_s)
        wall = self.record(now, cmd)
        rec = self._recorder
        if rec is not None:
            p = self.pipeline
            rec.scan(scan)
            rec.command(cmd, p.verdict, p.wall, now, desired=p.desired,
                        latency_s=sc.sim.processing_delay_s)
            rec.truth(now, self.pose, self.vehicle.state.speed_mps, wall, self.clearance_m)
        return wall


def run_scenario(scenario: Scenario, base_config: Mapping[str, Any] | None = None,
                 record_dir: Path | None = None) -> RunResult:
    """Run `scenario` with its sections merged over `base_config` (config.toml's table);
    with `record_dir`, also record it there as an MCAP file named after the scenario."""
    config = scenario.config(base_config)
    if record_dir is None:
        return LockStep(scenario, config).run()
    grid = scenario.map
    recorder = Recorder(LogConfig(enabled=True, folder=str(record_dir)),
                        run_name=_slug(scenario.name), wait_when_full=True,
                        world=None if grid is None else {"path": str(grid.file),
                                                         "sha256": grid.sha256})
    try:
        return LockStep(scenario, config, recorder).run()
    finally:
        recorder.close()


def _slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-") or "run"
