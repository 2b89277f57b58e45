"""Scenario files: what one simulated run is, read from TOML and validated like `config.toml`.

This module owns the scenario format and its validation, with the config's own machinery
(`racecar.config.parse_section`), so that a bad scenario key is a `ConfigError` naming the key
exactly as a bad config key is. It does not run anything (`racecar.sim.runner` does) and never
edits the config: the sections a scenario sets over `config.toml` are merged into a copy of the
config's table at run time and validated with `parse_config`.

Format (degrees only here, radians everywhere after loading)::

    name = "left wall, fast"      # required
    duration_s = 8.0              # required
    lidar = "UST-10LX"            # UST-10LX | UTM-30LX | URG-04LX
    seed = 1                      # random seed for sensor noise and dropouts
    map = "maps/floor2.yaml"      # optional: a ROS map_server map, relative to this file
                                  # (racecar.sim.grid_map); walls and obstacles add to it

    [car]
    pose = [0.0, 0.0, 45.0]       # lidar x m, y m, heading deg counter-clockwise from +x
    # any other key here overrides config.toml's [car] (the controller's idea of the car)

    [[walls]]
    points = [[-2.0, 1.0], [40.0, 1.0]]
    reflectance = 0.9             # optional: diffuse, 0.01 to 1 (0.9, white paper, by default)

    [[obstacles]]
    center = [6.0, 0.0]
    radius_m = 0.2
    reflectance = 0.1             # optional: a dark coat, a black tyre: seen only when near
    appear_within_m = 1.0         # optional: absent until the front bumper is this near its edge
    path = [[6.0, 1.0], [6.0, 0.0]]   # optional: walks this polyline ...
    speed_mps = 1.2               # ... at this speed, once it is present

    [vehicle]                     # the simulated car (racecar.sim.vehicle.VehicleParams)
    duty_per_mps = 0.072          # the true car's actuation, named as in [actuation]
                                  # (also speed_to_erpm_gain, steering_to_servo_gain, _offset);
                                  # absent, what the config believes is true
    [sim]                         # the simulated sensor and timing (SimParams below)
    [drive]                       # and any other config.toml section: overrides for this run
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from racecar.config import Config, load_file, param, parse_config, parse_section
from racecar.errors import ConfigError
from racecar.sim.grid_map import GridMap, load_map
from racecar.sim.vehicle import VehicleParams
from racecar.sim.world import DEFAULT_REFLECTANCE, ObstacleSpec


class LidarModel(str, enum.Enum):
    """A Hokuyo model by its name: one per entry of `drivers.hokuyo_models.MODELS`."""

    UST_10LX = "UST-10LX"  # 270 deg, 1081 steps, 40 Hz, 30 m
    UTM_30LX = "UTM-30LX"  # 270 deg, 1081 steps, 40 Hz, 60 m
    URG_04LX = "URG-04LX"  # 240 deg, 682 steps, 10 Hz, 5.6 m


DEMO = "demo"  # the built-in scenario `racecar sim` runs without an argument


@dataclass(frozen=True, slots=True)
class SimParams:
    """The simulated sensor and the timing of the lock-step loop (the `[sim]` section)."""

    range_noise_m: float = param(
        0.01, lo=0.0, hi=1.0,
        doc="standard deviation of Gaussian range noise; seed-notes' model (the UST-10LX's "
            "datasheet gives +-40 mm accuracy)")
    dropout_fraction: float = param(
        0.0, lo=0.0, hi=1.0, doc="fraction of beams returned invalid at random")
    processing_delay_s: float = param(
        0.002, lo=0.0, hi=1.0,
        doc="from a scan's arrival to the pipeline's command: the step itself is well under "
            "a millisecond, the rest is the daemon's event loop")
    physics_step_s: float = param(
        0.001, lo=1e-5, hi=0.05,
        doc="longest integration step: 4 mm of travel at 4 m/s, the resolution of impacts")


@dataclass(frozen=True, slots=True)
class _Header:
    name: str = param("", doc="shown in tables and plot titles")
    duration_s: float = param(10.0, lo=0.01, hi=3600.0, doc="simulated time")
    lidar: LidarModel = param(LidarModel.UST_10LX, doc="the Hokuyo model")
    seed: int = param(1, lo=0, hi=2**63 - 1, doc="random seed for noise and dropouts")
    map: str = param("", doc="a map_server map YAML, relative to the scenario file")


@dataclass(frozen=True, slots=True)
class _Pose:
    pose: tuple[float, ...] = param((0.0, 0.0, 0.0), lo=-1e4, hi=1e4,
                                    doc="lidar x m, y m, heading deg")


# How far the simulated lidar sees a surface of a reflectance: `racecar.sim.lidar`'s model.
_REFLECTANCE_DOC = "diffuse reflectance: how far the lidar sees it (0.9 white, 0.1 dark)"


@dataclass(frozen=True, slots=True)
class _Wall:
    points: tuple[tuple[float, ...], ...] = param((), lo=-1e4, hi=1e4, doc="polyline, m")
    reflectance: float = param(DEFAULT_REFLECTANCE, lo=0.01, hi=1.0, doc=_REFLECTANCE_DOC)


@dataclass(frozen=True, slots=True)
class _Obstacle:
    center: tuple[float, ...] = param((), lo=-1e4, hi=1e4, doc="x m, y m")
    radius_m: float = param(0.2, lo=0.001, hi=100.0, doc="circle radius")
    appear_within_m: float = param(math.inf, lo=0.0, hi=1e4,
                                   doc="absent until the front bumper is this near its edge")
    path: tuple[tuple[float, ...], ...] = param((), lo=-1e4, hi=1e4, doc="walked polyline, m")
    speed_mps: float = param(0.0, lo=0.0, hi=20.0, doc="walking speed once present")
    reflectance: float = param(DEFAULT_REFLECTANCE, lo=0.01, hi=1.0, doc=_REFLECTANCE_DOC)


# Top-level keys a scenario owns; every other top-level key belongs to config.toml.
_HEADER_KEYS = frozenset(("name", "duration_s", "lidar", "seed", "map"))
_OWN_SECTIONS = frozenset(("walls", "obstacles", "vehicle", "sim"))


@dataclass(frozen=True, slots=True)
class Scenario:
    """One validated scenario, in SI units (the pose's heading in radians)."""

    name: str
    duration_s: float
    lidar: str
    seed: int
    pose: tuple[float, float, float]
    walls: tuple[tuple[tuple[float, float], ...], ...]
    obstacles: tuple[ObstacleSpec, ...]
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    sim: SimParams = field(default_factory=SimParams)
    config_overrides: Mapping[str, Any] = field(default_factory=dict)
    wall_reflectances: tuple[float, ...] = ()  # one per wall; empty: all DEFAULT_REFLECTANCE
    map: GridMap | None = None  # its outline joins the walls (racecar.sim.world's outlines)

    def config(self, base: Mapping[str, Any] | None = None) -> Config:
        """The run's `Config`: `base` (config.toml's table), this scenario's sections over it."""
        return parse_config(self.table(base))

    def table(self, base: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The run's config table: this scenario's sections over `base`. A base that drives
        with a controller (`drive.mode = "controller"`, `--controller`) keeps it in the
        follower's seat (the scenario's side, speed and distance apply), but a straight run
        stays straight: those runs (Tables II and III, the sweep's obstacle runs) measure the
        gate alone, whoever drives the others."""
        table = merge_tables(base or {}, self.config_overrides)
        drive = (base or {}).get("drive")
        own = self.config_overrides.get("drive", {}).get("mode")
        if (isinstance(drive, Mapping) and drive.get("mode") == "controller"
                and own != "straight"):
            table["drive"] = {**table["drive"], "mode": "controller"}
        return table


def with_controller(table: Mapping[str, Any], spec: str | None) -> dict[str, Any]:
    """`table` driving with controller `spec` (`--controller`; a file's path made absolute, so
    a daemon or a worker started elsewhere finds it); `table` itself for None."""
    if not spec:
        return dict(table)
    module, sep, name = spec.rpartition(":")
    if sep and module.endswith(".py"):
        spec = f"{Path(module).expanduser().resolve()}:{name}"
    return merge_tables(table, {"drive": {"mode": "controller", "controller": spec}})


def merge_tables(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """`over` merged into a copy of `base`, key by key inside tables."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge_tables(out[key], value)
        else:
            out[key] = value
    return out


def _point(key: str, p: tuple[float, ...]) -> tuple[float, float]:
    if len(p) != 2:
        raise ConfigError(f"{key} = {list(p)!r}: must be a pair [x, y]")
    return (p[0], p[1])


def _polyline(key: str, points: tuple[tuple[float, ...], ...]) -> tuple[tuple[float, float], ...]:
    if len(points) < 2:
        raise ConfigError(f"{key}: needs at least 2 points")
    return tuple(_point(f"{key}[{i}]", p) for i, p in enumerate(points))


def _table_list(table: Mapping[str, Any], key: str) -> list[Mapping[str, Any]]:
    items = table.get(key, [])
    if not isinstance(items, list) or not all(isinstance(t, Mapping) for t in items):
        raise ConfigError(f"{key}: must be an array of tables ([[{key}]])")
    return items


def parse_scenario(table: Mapping[str, Any], base: Path = Path(".")) -> Scenario:
    """Validate a parsed scenario document; `base` is the folder `map` is relative to.
    Raises ConfigError naming the bad key."""
    header = parse_section(_Header, {k: v for k, v in table.items() if k in _HEADER_KEYS})
    if not header.name:
        raise ConfigError("name: required")
    if not isinstance(table.get("car", {}), Mapping):
        raise ConfigError("car: must be a table")
    car = dict(table.get("car", {}))  # the pose is the scenario's; the rest, config.toml's [car]
    pose = parse_section(_Pose, {"pose": car.pop("pose")} if "pose" in car else {}, "car").pose
    if len(pose) != 3:
        raise ConfigError(f"car.pose = {list(pose)!r}: must be [x m, y m, heading deg]")
    wall_specs = [parse_section(_Wall, w, f"walls[{i}]")
                  for i, w in enumerate(_table_list(table, "walls"))]
    walls = tuple(_polyline(f"walls[{i}].points", w.points) for i, w in enumerate(wall_specs))
    obstacles = []
    for i, t in enumerate(_table_list(table, "obstacles")):
        where = f"obstacles[{i}]"
        if "center" not in t:
            raise ConfigError(f"{where}.center: required")
        ob = parse_section(_Obstacle, t, where)
        center = _point(f"{where}.center", ob.center)
        path = _polyline(f"{where}.path", ob.path) if ob.path else ()
        obstacles.append(ObstacleSpec(center, ob.radius_m, ob.appear_within_m, path, ob.speed_mps,
                                      ob.reflectance))
    overrides = {k: v for k, v in table.items()
                 if k not in _HEADER_KEYS and k not in _OWN_SECTIONS and k != "car"}
    if car:
        overrides["car"] = car
    parse_config(overrides)  # fail now, naming the key, rather than at run time
    grid = load_map(header.map, base) if header.map else None
    if grid is not None and grid.is_occupied(pose[0], pose[1]):
        raise ConfigError(f"car.pose = {list(pose)!r}: the lidar is in an occupied or unknown "
                          f"cell of map {header.map}")
    return Scenario(
        name=header.name, duration_s=header.duration_s, lidar=header.lidar.value, seed=header.seed,
        pose=(pose[0], pose[1], math.radians(pose[2])), walls=walls, obstacles=tuple(obstacles),
        vehicle=parse_section(VehicleParams, table.get("vehicle", {}), "vehicle"),
        sim=parse_section(SimParams, table.get("sim", {}), "sim"),
        config_overrides=overrides, wall_reflectances=tuple(w.reflectance for w in wall_specs),
        map=grid)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; every failure is a ConfigError naming the file and key."""
    return load_file(path, lambda table: parse_scenario(table, Path(path).parent))


def builtin_scenario(name: str = DEMO) -> Scenario:
    """A scenario shipped in `racecar/sim/scenarios/` (package data), by file stem."""
    ref = resources.files("racecar.sim").joinpath("scenarios", f"{name}.toml")
    with resources.as_file(ref) as path:
        return load_scenario(path)
