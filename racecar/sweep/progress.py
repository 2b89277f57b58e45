"""The progress family of `racecar sweep`: random wall-following runs on worlds with what makes
cars park in real buildings and on race tracks, to measure whether the car keeps going.

A case is a start on a free cell along a corridor, heading along it (either way, within
HEADING_ERROR_DEG), following the left or the right wall at 0.5-1.0 m, at 1-5 m/s, for long
enough to meet the world's hard parts: one lap of the lane at the cruise speed, within
DURATION_S (maps without a lane: the longest). Sensor noise as the other families' (0-3 cm,
0-5 % dropouts). Where the cases are:

- by default on drawn worlds (`racecar.sweep.worlds`: corridor loops with doors, recesses,
  pillars and steps; loops with dead-end pockets; hairpin tracks), RUNS_PER_WORLD cases a world,
  the kinds in turn; world w of a seed is drawn from (seed, w) and case i's start and settings
  from (seed, i), so a case is the same whatever count it is drawn in. The worlds are written
  as maps (PNG and YAML) into a folder, which the rows' scenarios name;
- or, given folders of published maps (`racecar sweep --families progress --maps DIR`), on
  those maps in turn (`racecar.sweep.lanes.find_maps`): along a map's centre line when it has
  one (f1tenth_racetracks' `NAME_centerline.csv`), else on its corridor cells.

A start is drawn along the lane (anywhere along it, at most START_WALL_M nearer either of the
lane's walls than its middle allows) or on a corridor cell, and kept only where the footprint,
grown by START_CLEAR_M, covers free cells; up to START_TRIES draws. Each case carries the
physics bound for its start (`racecar.sweep.speed_profile`; NaN without a lane) and the
world's features. Judging a run is `racecar.sweep.progress_judge`. This module draws cases and
writes the drawn worlds; it runs nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from racecar.config import Config
from racecar.errors import ConfigError
from racecar.sim.vehicle import VehicleParams
from racecar.sweep.families import scenario_header
from racecar.sweep.lanes import Lane, PublishedMap, corridor_axis, footprint_free
from racecar.sweep.speed_profile import distance_bound_m
from racecar.sweep.worlds import WORLD_KINDS, DrawnWorld, Feature, draw_world

PROGRESS = "progress"
MAP_KIND = "progress_map"
KINDS = (*(f"progress_{k}" for k in WORLD_KINDS), MAP_KIND)
SEED_OFFSET = 2_000_003  # the family's generators: (seed + this, what, which)
RUNS_PER_WORLD = 5  # a few starts a drawn world: fewer files, each world still seen both ways
SPEED_MPS = (1.0, 5.0)
DESIRED_M = (0.5, 1.0)
DURATION_S = (30.0, 60.0)
HEADING_ERROR_DEG = 5.0
START_WALL_M = 0.5  # the lidar at least this far from the lane's walls
# The footprint this clear of everything at the start: the gate's 9 cm cushions and 3 sigma
# of 3 cm noise, so a run does not begin inside what the gate keeps clear.
START_CLEAR_M = 0.2
START_TRIES = 200


@dataclass(frozen=True, slots=True)
class ProgressCase:
    """One progress run: the scenario and what judging it needs."""

    index: int
    kind: str  # one of KINDS
    speed_mps: float
    table: dict[str, Any]  # the scenario, as parse_scenario takes it; `map` is absolute
    side: str
    desired_m: float
    duration_s: float
    bound_m: float  # the most distance any car covers from this start (NaN: no lane)
    features: tuple[Feature, ...] = ()


def _uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def progress_case(index: int, kind: str, world: Path, pose: tuple[float, float, float],
                  drive: tuple[str, float, float], bound_m: float, header: dict[str, Any],
                  features: tuple[Feature, ...] = ()) -> ProgressCase:
    """A case from its parts: the map, the lidar's pose (heading in rad), (side, desired
    distance, speed) and the scenario's header (name, duration, lidar, noise)."""
    side, desired, speed = drive
    table = header | {
        "map": str(world),
        "drive": {"mode": "wall_follow", "side": side, "speed_mps": round(speed, 4),
                  "desired_distance_m": round(desired, 4)},
        "car": {"pose": [round(pose[0], 4), round(pose[1], 4),
                         round(math.degrees(pose[2]), 3)]},
    }
    return ProgressCase(index, kind, round(speed, 4), table, side, round(desired, 4),
                        header["duration_s"], bound_m, features)


def lane_bound_m(lane: Lane, start_m: float, forward: bool, speed_mps: float,
                 duration_s: float, config: Config) -> float:
    """The physics bound from a start on `lane`: the config's lateral acceleration, the
    simulated car's acceleration and braking."""
    car = VehicleParams()
    return round(distance_bound_m(lane, start_m, forward, speed_mps, duration_s,
                                  config.speed.max_lateral_accel_mps2, car.max_accel_mps2,
                                  car.max_decel_mps2), 3)


def _lane_start(rng: np.random.Generator, lane: Lane, occupied: np.ndarray, resolution_m: float,
                origin: tuple[float, float]) -> tuple[tuple[float, float, float], float, bool]:
    """A clear start along `lane`: the pose, where along the lane, and which way."""
    for _ in range(START_TRIES):
        s = _uniform(rng, 0.0, lane.length_m)
        forward = bool(rng.random() < 0.5)
        x, y, heading, right, left = lane.at(s)
        lo, hi = -(right - START_WALL_M), left - START_WALL_M
        offset = _uniform(rng, lo, hi) if hi > lo else 0.5 * (lo + hi)
        error = math.radians(_uniform(rng, -HEADING_ERROR_DEG, HEADING_ERROR_DEG))
        pose = (x - offset * math.sin(heading), y + offset * math.cos(heading),
                heading + (0.0 if forward else math.pi) + error)
        if footprint_free(occupied, resolution_m, origin, pose, START_CLEAR_M):
            return pose, s, forward
    raise ConfigError(f"no clear start along the lane in {START_TRIES} draws")


def _corridor_start(rng: np.random.Generator, chart: PublishedMap) -> tuple[float, float, float]:
    """A clear start on a corridor cell of a map without a lane, heading along the corridor."""
    cells, grid = chart.corridors, chart.grid
    assert cells is not None
    for _ in range(START_TRIES):
        i = int(rng.integers(cells.x_m.size))
        axis = corridor_axis(cells, i)
        if axis is None:
            continue
        error = math.radians(_uniform(rng, -HEADING_ERROR_DEG, HEADING_ERROR_DEG))
        pose = (float(cells.x_m[i]), float(cells.y_m[i]),
                axis + (math.pi if rng.random() < 0.5 else 0.0) + error)
        if footprint_free(grid.occupied, grid.resolution_m, grid.origin, pose, START_CLEAR_M):
            return pose
    raise ConfigError(f"{chart.yaml}: no clear start on its corridors in {START_TRIES} draws")


def _duration(lane: Lane | None, speed: float) -> float:
    if lane is None:
        return DURATION_S[1]
    return min(DURATION_S[1], max(DURATION_S[0], lane.length_m / speed))


def _settings(rng: np.random.Generator) -> tuple[str, float, float]:
    side = "left" if rng.random() < 0.5 else "right"
    return side, _uniform(rng, *DESIRED_M), _uniform(rng, *SPEED_MPS)


def _world_case(index: int, world: DrawnWorld, path: Path, rng: np.random.Generator,
                config: Config) -> ProgressCase:
    drive = _settings(rng)
    speed = drive[2]
    pose, s, forward = _lane_start(rng, world.lane, world.occupied, world.resolution_m,
                                   world.origin)
    duration = _duration(world.lane, speed)
    bound = lane_bound_m(world.lane, s, forward, speed, duration, config)
    kind = f"progress_{world.kind}"
    header = scenario_header(rng, index, f"{kind} {drive[0]}", speed, duration)
    return progress_case(index, kind, path, pose, drive, bound, header, world.features)


def _map_case(index: int, chart: PublishedMap, rng: np.random.Generator,
              config: Config) -> ProgressCase:
    drive = _settings(rng)
    speed = drive[2]
    duration = _duration(chart.lane, speed)
    bound = math.nan
    if chart.lane is not None:
        grid = chart.grid
        pose, s, forward = _lane_start(rng, chart.lane, grid.occupied, grid.resolution_m,
                                       grid.origin)
        bound = lane_bound_m(chart.lane, s, forward, speed, duration, config)
    else:
        pose = _corridor_start(rng, chart)
    header = scenario_header(rng, index, f"progress {chart.yaml.stem} {drive[0]}", speed,
                             duration)
    return progress_case(index, MAP_KIND, chart.yaml, pose, drive, bound, header)


def _rng(seed: int, what: int, which: int) -> np.random.Generator:
    return np.random.default_rng([seed + SEED_OFFSET, what, which])


def draw_progress_cases(count: int, seed: int, config: Config, worlds: Path | None = None,
                        maps: Sequence[PublishedMap] = ()) -> list[ProgressCase]:
    """The first `count` progress cases of `seed`: on `maps` in turn if any are given, else on
    drawn worlds, written into the folder `worlds` (created if need be)."""
    if seed < 0:
        raise ConfigError(f"seed = {seed}: must be at least 0")
    if maps:
        return [_map_case(i, maps[i % len(maps)], _rng(seed, 1, i), config) for i in range(count)]
    if worlds is None:
        raise ConfigError("the progress family needs a folder to write its worlds into")
    cases: list[ProgressCase] = []
    drawn: tuple[int, DrawnWorld, Path] | None = None
    for i in range(count):
        w = i // RUNS_PER_WORLD
        if drawn is None or drawn[0] != w:
            drawn = (w, *_drawn_world(seed, w, worlds))
        cases.append(_world_case(i, drawn[1], drawn[2], _rng(seed, 1, i), config))
    return cases


def draw_progress_case(index: int, seed: int, config: Config, worlds: Path) -> ProgressCase:
    """The progress case `index` of `seed` on drawn worlds, alone (its world written into
    `worlds`): the same as `draw_progress_cases(index + 1, ...)[index]`."""
    world, path = _drawn_world(seed, index // RUNS_PER_WORLD, worlds)
    return _world_case(index, world, path, _rng(seed, 1, index), config)


def _drawn_world(seed: int, w: int, worlds: Path) -> tuple[DrawnWorld, Path]:
    """World `w` of `seed`, drawn and written into `worlds` (created if need be)."""
    worlds.mkdir(parents=True, exist_ok=True)
    kind = WORLD_KINDS[w % len(WORLD_KINDS)]
    world = draw_world(kind, _rng(seed, 0, w))
    return world, world.save((worlds / f"seed{seed}-world{w}-{kind}.yaml").resolve())
