"""The progress family's judge: run one case (`racecar.sweep.progress`) and say whether the car
kept going, and if not, where it stopped and why.

Judged per run, from the trace (one row a scan) and the world's truth:

- **collided**: the footprint touched a wall. Every such collision is *preventable*: the world
  is static, white (seen to the lidar's full range) and in sight from the start, and the car
  starts at rest, so a car that never moved would not have collided.
- **parked for good**: not collided, and at rest (|speed| below the simulator's AT_REST_MPS)
  over the last PARKED_FOR_GOOD_S of the run at least, from `parked_at_s` on; `still_s` is how
  long it was at rest at the end, `parked_x_m`/`parked_y_m` where, and `parked_near` the
  drawn world's nearest feature within PARKED_NEAR_M of it (a door, pocket, step, hairpin ...;
  empty when none, or on a published map). **way on**: whether, by the truth, the car could
  have moved on from there: its bare rectangle swept WAY_ON_M along one of WAY_ON_ARCS arcs,
  forward or backward (at full lock, half lock, straight), stays farther from every wall than
  the noise allows (as for false stops; the gate's cushions left out, since a car parked
  against a wall is already inside them, and a recovery creeps). A car parked for good with a
  way on is the controller's failure; one boxed in (no such arc) is the world's. In a pocket
  narrower than the car's U-turn, backing out is the way on.
- **stop reasons**: each stop (a rising edge of the trace's `stop`) counted by its reason's key
  (its leading word: `path`, `no_wall`, `stuck`, ... of `no_wall: searched 3.01 m`);
  `end_reason` is the last command's full reason (empty when it passed unchanged), **stuck**
  whether it begins with `stuck` (the reason a recovery that gave up gives), and `stuck_why`
  the rest of it (what it says after `stuck`, its colon dropped).
- **shares of the cruise distance**: `cruise_share` = travel / (cruise speed x duration), and
  `bound_share` = travel / the physics bound for the start (`racecar.sweep.speed_profile`;
  NaN without a lane).
- **false stops**: a gate stop for something in the way (reason `path`, `front`, `side_left`,
  `side_right`) where, by the truth, nothing was: the gate's box (the car's rectangle grown by
  its cushions, `racecar.control.footprints.gate_footprint`) moved along the arc the gate was
  asked for at that scan (the pipeline's desired command, its steering clipped to the servo's
  range as the gate clips it), over the gate's own stopping distance from the fastest of the
  speed asked, the last speed let through and the true speed over the telemetry's timeout
  before the stop (the longest path the gate may have tested: it may judge by a measured
  speed that old), stays farther from every wall than NOISE_SIGMAS of the run's range noise
  plus FALSE_STOP_TOLERANCE_M. Stops for other reasons (`no_wall`,
  `stuck`, `detection_range`, `no_data`) are counted by reason, never as false. (The trace
  holds only the gate's answer; the run is `racecar.sim.runner.LockStep` keeping the desired
  command too, `_Watched`.)

This module judges one run; it draws no case and adds nothing up (`racecar.sweep.summary`).
Scenarios are built with `racecar.sim.scenario.parse_scenario` (each map read once a process)
and run in `racecar.sim.runner.LockStep`, as `run_scenario` runs them.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from racecar.config import Config
from racecar.control.command import DriveCommand
from racecar.control.actuation import steering_range_rad
from racecar.control.footprints import car_footprint, gate_footprint, pose_after_arc
from racecar.control.geometry import Footprint
from racecar.control.stopping import stopping_distance_m
from racecar.sim.grid_map import GridMap, load_map
from racecar.sim.runner import AT_REST_MPS, LockStep, RunResult, Trace
from racecar.sim.scenario import Scenario, parse_scenario
from racecar.sim.world import World
from racecar.sweep.progress import ProgressCase

# At rest this long at the end of a run: parked for good. Longer than any hold that is not
# final (the latch's 0.3 s release, a recovery's wait and its attempts, a few seconds), and
# short against the runs' 30-60 s.
PARKED_FOR_GOOD_S = 10.0
PARKED_NEAR_M = 3.0  # a parked car is "near" a drawn feature within this
# A stop is false when the truth keeps the gate's own box (the car's rectangle and its
# cushions) farther from every wall, along the path asked for, than NOISE_SIGMAS of the run's
# range noise and the tolerance (the arc's steps, the outline within a cell): no reading
# within three standard deviations of its noise could have called for the stop.
NOISE_SIGMAS = 3.0
FALSE_STOP_TOLERANCE_M = 0.02
OBSTACLE_REASONS = frozenset(("path", "front", "side_left", "side_right"))
ARC_STEP_M = 0.02  # the stopping path's poses, measured against the walls
# A way on: this far along one of these arcs (fractions of the steering range's ends), either
# way. A metre is more than a recovery's first move needs and less than any drawn feature.
WAY_ON_M = 1.0
WAY_ON_ARCS = (-1.0, -0.5, 0.0, 0.5, 1.0)


@dataclass(frozen=True, slots=True)
class ProgressOutcome:
    """What one progress run did, judged (the module docstring says how)."""

    index: int
    kind: str
    speed_mps: float
    side: str
    desired_m: float
    duration_s: float
    collided: bool
    impact_speed_mps: float
    preventable: bool
    travel_m: float
    cruise_share: float
    bound_m: float
    bound_share: float
    parked_for_good: bool
    still_s: float
    parked_at_s: float
    parked_x_m: float
    parked_y_m: float
    parked_near: str
    way_on: bool  # parked for good with a way on (False when not parked, or boxed in)
    end_reason: str
    stuck: bool
    stuck_why: str
    safety_stops: int
    false_stops: int
    false_stop: bool
    min_clearance_m: float
    stop_reasons: dict[str, int] = field(default_factory=dict)
    false_stop_times_s: tuple[float, ...] = ()


def stop_starts(stop: np.ndarray) -> np.ndarray:
    """The rows where a stop begins (the trace's `stop` rises)."""
    return np.flatnonzero(stop & ~np.concatenate([[False], stop[:-1]]))


def reason_key(reason: str) -> str:
    """A stop reason's key: its leading word (`no_wall: searched 3.01 m` -> no_wall,
    `stuck (3 attempts)` -> stuck)."""
    match = re.match(r"\s*([A-Za-z_]*)", reason)
    return match.group(1) if match else ""


def stuck_why(reason: str) -> str | None:
    """What a `stuck` reason says after `stuck` (its colon dropped); None if not `stuck`."""
    text = reason.strip()
    if not text.startswith("stuck"):
        return None
    return text.removeprefix("stuck").lstrip(" :-").strip()


@lru_cache(maxsize=4)
def _map(path: str) -> tuple[GridMap, World]:
    """A map read once a process (a sweep runs many cases on each), and its walls as a world."""
    grid = load_map(path, Path("/"))
    return grid, World([], [], outlines=grid.walls)


def scenario_of(case: ProgressCase) -> Scenario:
    """The case's scenario, its map read once a process: the same as `racecar sim` reads from
    the table, whose pose the drawing already found clear."""
    table = {k: v for k, v in case.table.items() if k != "map"}
    return dataclasses.replace(parse_scenario(table), map=_map(case.table["map"])[0])


def _still(result: RunResult) -> tuple[float, int]:
    """How long the car was at rest at the end, and the first row of that rest (-1: moving)."""
    trace = result.trace
    moving = np.abs(trace.speed_mps) >= AT_REST_MPS
    if result.collided or not trace.time_s.size or moving[-1]:
        return 0.0, -1
    first = int(np.flatnonzero(moving)[-1]) + 1 if moving.any() else 0
    return result.sim_time_s - float(trace.time_s[first]), first


class _Watched(LockStep):
    """A lock-step run that also keeps, each scan, what the gate was asked: the pipeline's
    desired command (the trace has only the gate's answer), clipped to the steering range as
    the gate clips it."""

    def __init__(self, scenario: Scenario, config: Config) -> None:
        super().__init__(scenario, config)
        self.asked: list[tuple[float, float]] = []

    def record(self, now: float, cmd: DriveCommand) -> float:
        lo, hi = self.pipeline.steering_range
        desired = self.pipeline.desired
        self.asked.append((desired.speed_mps, min(max(desired.steering_rad, lo), hi)))
        return super().record(now, cmd)


def arc_path(box: Footprint, pose: tuple[float, float, float], steering_rad: float,
             distance_m: float) -> np.ndarray:
    """(n, 3) the lidar's poses in the world every ARC_STEP_M or less along the arc of
    `steering_rad` from `pose`, `distance_m` (negative: backward)."""
    x, y, h = pose
    poses = []
    n = max(2, math.ceil(abs(distance_m) / ARC_STEP_M) + 1)
    for d in np.linspace(0.0, distance_m, n):
        ax, ay, turn = pose_after_arc(box, steering_rad, float(d))
        poses.append((x + ax * math.cos(h) - ay * math.sin(h),
                      y + ax * math.sin(h) + ay * math.cos(h), h + turn))
    return np.array(poses)


def path_clearance_m(world: World, box: Footprint, path: np.ndarray) -> float:
    """The least clearance of `box` at the poses of `path` to the world's walls."""
    gaps = world.clearances(path, (-box.rear_m, box.front_m), box.half_width_m,
                            np.empty((len(path), 0, 2)), np.empty((len(path), 0), dtype=bool))
    return float(gaps.min())


def _noise_clear_m(range_noise_m: float) -> float:
    return NOISE_SIGMAS * range_noise_m + FALSE_STOP_TOLERANCE_M


def false_stop_times(trace: Trace, asked: np.ndarray, world: World, config: Config,
                     range_noise_m: float) -> list[float]:
    """When the run's obstacle stops began where, by the truth, nothing was in the way of
    the path asked for; `asked` is (rows, 2): each scan's desired speed and steering."""
    box = gate_footprint(config)  # the car's rectangle and the gate's cushions
    clear_m = _noise_clear_m(range_noise_m)
    out = []
    for i in stop_starts(trace.stop):
        if reason_key(str(trace.reason[i])) not in OBSTACLE_REASONS:
            continue
        # The longest path the gate may have tested: from the fastest of the speed asked, the
        # last one let through and the true speed, now or up to the telemetry's timeout
        # before (the gate may judge by the VESC's measured speed, that old: braking, the car
        # was faster then).
        t = float(trace.time_s[i])
        recent = (trace.time_s >= t - config.vesc.telemetry_timeout_s) & (trace.time_s <= t)
        speed = max(float(np.abs(trace.speed_mps[recent]).max()), float(asked[i, 0]),
                    float(trace.command_speed_mps[i - 1]) if i > 0 else 0.0)
        reach = stopping_distance_m(speed, config.safety)
        if asked[i, 0] < 0.0:  # backing up: the path swept backwards
            reach = -reach
        pose = (float(trace.x_m[i]), float(trace.y_m[i]), float(trace.heading_rad[i]))
        if path_clearance_m(world, box, arc_path(box, pose, float(asked[i, 1]), reach)) > clear_m:
            out.append(round(float(trace.time_s[i]), 3))
    return out


def way_on(pose: tuple[float, float, float], world: World, config: Config,
           range_noise_m: float) -> bool:
    """Whether, by the truth, the car's bare rectangle could move WAY_ON_M from `pose` along
    one of WAY_ON_ARCS, forward or backward, farther from every wall than the noise allows."""
    box = car_footprint(config)
    clear_m = _noise_clear_m(range_noise_m)
    lo, hi = steering_range_rad(config.actuation, math.radians(config.car.max_steering_deg))
    return any(path_clearance_m(world, box, arc_path(box, pose, f * (hi if f > 0 else -lo), d))
               > clear_m for f in WAY_ON_ARCS for d in (WAY_ON_M, -WAY_ON_M))


def _nearest_feature(case: ProgressCase, x: float, y: float) -> str:
    near = [(math.hypot(f.x_m - x, f.y_m - y), f.name) for f in case.features]
    best = min(near, default=(math.inf, ""))
    return best[1] if best[0] <= PARKED_NEAR_M else ""


def run_progress_case(case: ProgressCase, base: Mapping[str, Any]) -> ProgressOutcome:
    """Run one progress case over `base` (a config table, as `run_scenario` takes it) and
    judge it."""
    scenario = scenario_of(case)
    config = scenario.config(base)
    watched = _Watched(scenario, config)
    result = watched.run()
    return judge_run(case, result, np.array(watched.asked).reshape(-1, 2),
                     _map(case.table["map"])[1], config, scenario.sim.range_noise_m)


def judge_run(case: ProgressCase, result: RunResult, asked: np.ndarray, world: World,
              config: Config, range_noise_m: float) -> ProgressOutcome:
    """Judge a run of `case`: its result, what the gate was asked each scan ((rows, 2):
    speed, steering), the world's truth, the run's config and range noise."""
    trace = result.trace
    still, first = _still(result)
    parked = still >= PARKED_FOR_GOOD_S
    px = float(trace.x_m[first]) if parked else math.nan
    py = float(trace.y_m[first]) if parked else math.nan
    rising = stop_starts(trace.stop)
    reasons = Counter(reason_key(str(trace.reason[i])) for i in rising)
    false = (false_stop_times(trace, asked, world, config, range_noise_m)
             if rising.size else [])
    end = str(trace.reason[-1]) if trace.reason.size else ""
    why = stuck_why(end)
    cruise = case.speed_mps * case.duration_s
    return ProgressOutcome(
        index=case.index, kind=case.kind, speed_mps=case.speed_mps, side=case.side,
        desired_m=case.desired_m, duration_s=case.duration_s, collided=result.collided,
        impact_speed_mps=round(result.impact_speed_mps, 4), preventable=result.collided,
        travel_m=round(result.travel_m, 3), cruise_share=round(result.travel_m / cruise, 4),
        bound_m=case.bound_m,
        bound_share=round(result.travel_m / case.bound_m, 4) if case.bound_m > 0 else math.nan,
        parked_for_good=parked, still_s=round(still, 3),
        parked_at_s=round(float(trace.time_s[first]), 3) if parked else math.nan,
        parked_x_m=round(px, 3), parked_y_m=round(py, 3),
        parked_near=_nearest_feature(case, px, py) if parked else "",
        way_on=parked and way_on((px, py, float(trace.heading_rad[first])), world, config,
                                 range_noise_m),
        end_reason=end, stuck=why is not None, stuck_why=why or "",
        safety_stops=result.safety_stops, false_stops=len(false), false_stop=bool(false),
        min_clearance_m=round(0.0 if result.collided else result.min_clearance_m, 4),
        stop_reasons=dict(sorted(reasons.items())), false_stop_times_s=tuple(false))
