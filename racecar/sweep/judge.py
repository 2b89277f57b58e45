"""The safety sweep's judge: run one case in the lock-step simulator and say, from the physics,
whether what the car did was right.

The least distance any controller needs to stop from the speed the car had when an obstacle
appeared is `v t_react + v^2 / (2 a)`, with t_react the simulator's worst case (a full scan
period until a scan shows it, the processing delay, the actuation delay) and `a` the simulated
car's braking limit. A collision is *preventable* when the distance left along the path at that
moment (bumper to the contact point) was larger than that, plus 1 cm of integration tolerance;
goal: zero. (Collisions that only a scan taken at the very moment of appearance could have
avoided are counted apart, as needing a lucky scan.) For a dark obstacle the moment is the
later of its appearing and its coming into sight.

A *false stop* is a safety stop nothing called for: any stop while following a wall with nothing
in the way (`wall_follow`, `open_clear`), a stop before an obstacle could be seen
(`open_obstacle`), and on an open wall that ends, a stop before the car is
`wall_follow.lost_wall_m` past its end, or a second stop. Goal: zero.

Scenarios are built with `racecar.sim.scenario.parse_scenario` and run with
`racecar.sim.runner.run_scenario`; nothing else of the simulator is used. This module judges
one run; drawing cases is `racecar.sweep.families`, running many `racecar.sweep.runner`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.hokuyo_models import MODELS
from racecar.sim.runner import run_scenario
from racecar.sim.scenario import parse_scenario
from racecar.sim.vehicle import VehicleParams
from racecar.sweep.families import LIDAR, Case

TOLERANCE_M = 0.01  # integration steps (1 mm) and the appearance test's step: well inside this


@dataclass(frozen=True, slots=True)
class Outcome:
    """What one run did, and the physics' verdict on it."""

    index: int
    kind: str
    speed_mps: float
    in_path: bool
    appeared: bool
    speed_at_appearance_mps: float  # NaN if it never appeared
    free_distance_m: float  # bumper to contact along the path at appearance (inf: no contact)
    least_stop_m: float  # v t_react + v^2 / 2a from the speed at appearance
    collided: bool
    impact_speed_mps: float
    preventable: bool  # collided although free_distance > least_stop + tolerance
    lucky_phase: bool  # collided, not preventable, but would have been with no scan wait
    stopped: bool
    safety_stops: int
    end_clearance_m: float
    min_clearance_m: float  # the footprint's least clearance to anything over the run
    bearing_deg: float  # where the obstacle was, seen from the bumper, when it appeared
    walls: int  # 1: a wall on one side, 2: a hall (open family: 0 is none)
    false_stop: bool = False  # a stop where nothing called for one (see the module docstring)
    dark: bool = False


def least_stopping_m(speed: float, car: VehicleParams, processing_s: float,
                     scan_wait_s: float | None = None) -> float:
    """The shortest stop any gate could achieve from `speed`: it sees the obstacle in the next
    scan (`scan_wait_s`, by default the worst case: one period), commands after
    `processing_s`, the wheels act after the actuation delay, then the car brakes at its
    limit."""
    wait = MODELS[LIDAR].scan_period_s if scan_wait_s is None else scan_wait_s
    reaction = wait + processing_s + car.actuation_delay_s
    return speed * reaction + speed**2 / (2.0 * car.max_decel_mps2)


def run_case(case: Case, base: Mapping[str, Any]) -> Outcome:
    """Run one case over `base` (a config table, as `run_scenario` takes it) and judge it."""
    scenario = parse_scenario(case.table)
    result = run_scenario(scenario, base)
    car = scenario.vehicle
    trace = result.trace
    stops = trace.stop
    first_stop_x = float(trace.x_m[int(np.argmax(stops))]) if stops.any() else math.inf
    common: dict[str, Any] = dict(
        index=case.index, kind=case.kind, speed_mps=case.speed_mps, in_path=case.in_path,
        collided=result.collided, impact_speed_mps=round(result.impact_speed_mps, 4),
        stopped=result.stopped, safety_stops=result.safety_stops,
        end_clearance_m=round(result.end_distance_m, 4),
        min_clearance_m=round(0.0 if result.collided else result.min_clearance_m, 4),
        walls=len(case.table["walls"]))
    if case.kind not in ("obstacle", "open_obstacle"):
        if case.kind in ("wall_follow", "open_clear"):
            common["false_stop"] = result.safety_stops > 0
        else:  # open_follow: on a wall that ends, the one stop allowed is no_wall's, this past it
            lost_wall_m = scenario.config(base).wall_follow.lost_wall_m
            common["false_stop"] = result.safety_stops > 0 and (
                math.isnan(case.wall_end_x_m) or result.safety_stops > 1
                or first_stop_x < case.wall_end_x_m + lost_wall_m - TOLERANCE_M)
        return Outcome(appeared=False, speed_at_appearance_mps=math.nan,
                       free_distance_m=math.inf, least_stop_m=math.nan, preventable=False,
                       lucky_phase=False, bearing_deg=math.nan, **common)
    r, y, front = case.radius_m, case.offset_m, car.bumper_ahead_of_lidar_m
    along = math.sqrt((case.appear_m + r)**2 - y**2)  # bumper to centre, along x, at appearance
    x_appear = case.center_x_m - front - along
    if case.visible_m < math.inf:
        # A dark obstacle: seen once the lidar is within its visible range of the surface,
        # if that is later than its appearing.
        common["dark"] = True
        x_visible = case.center_x_m - math.sqrt(max((case.visible_m + r)**2 - y**2, 0.0))
        if x_visible > x_appear:
            x_appear = x_visible
            along = case.center_x_m - front - x_appear
    reached = trace.x_m.size > 0 and (float(trace.x_m.max()) >= x_appear or result.collided)
    # Speed when the bumper passed the appearance point, off the per-scan trace (x only grows).
    speed = float(np.interp(x_appear, np.maximum.accumulate(trace.x_m), trace.speed_mps)) \
        if reached else math.nan
    gap = abs(y) - car.half_width_m  # > 0: the circle meets the bumper's corner, not its face
    free = along - math.sqrt(r**2 - max(0.0, gap)**2) if case.in_path else math.inf
    least = least_stopping_m(speed, car, scenario.sim.processing_delay_s) if reached else math.nan
    preventable = result.collided and reached and free > least + TOLERANCE_M
    if case.kind == "open_obstacle":  # stopped before anything could be seen
        common["false_stop"] = first_stop_x < x_appear - TOLERANCE_M
    # A scan right at the appearance would have saved it: not a gate failure, but close.
    lucky = (result.collided and reached and not preventable and free > least_stopping_m(
        speed, car, scenario.sim.processing_delay_s, 0.0) + TOLERANCE_M)
    return Outcome(appeared=reached, speed_at_appearance_mps=round(speed, 4),
                   free_distance_m=round(free, 4), least_stop_m=round(least, 4),
                   preventable=preventable, lucky_phase=lucky,
                   bearing_deg=round(math.degrees(math.atan2(y, along)), 2), **common)


