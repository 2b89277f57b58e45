"""Scenario files: the issue's example loads as written; every kind of bad key is a ConfigError
that names the key; config sections merge over config.toml; the built-in demo loads; a wall's
or an obstacle's reflectance reaches the simulated lidar."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest

from drivers.hokuyo_models import MODELS
from drivers.types import Beam
from racecar.config import DriveMode, FollowSide
from racecar.errors import ConfigError
from racecar.sim.runner import Simulation
from racecar.sim.scenario import (
    LidarModel,
    builtin_scenario,
    load_scenario,
    merge_tables,
    parse_scenario,
)

ISSUE_EXAMPLE = """
name = "left wall, fast"
duration_s = 8.0
lidar = "UST-10LX"            # UST-10LX | UTM-30LX | URG-04LX
seed = 1                      # random seed for sensor noise

[drive]                       # overrides of config.toml for this run
mode = "wall_follow"          # or "straight"
speed_mps = 1.5
side = "left"
desired_distance_m = 0.5

[car]
pose = [0.0, 0.0, 45.0]       # x m, y m, heading in degrees, counter-clockwise from +x

[[walls]]
points = [[-2.0, 1.0], [40.0, 1.0]]   # a polyline, metres

[[obstacles]]
center = [6.0, 0.0]
radius_m = 0.2
appear_within_m = 1.0         # optional: absent until the car's front is this close
path = [[6.0, 1.0], [6.0, 0.0]]   # optional: moves along this path ...
speed_mps = 1.2               # ... at this speed, once it has appeared
"""


def example() -> dict[str, Any]:
    return tomllib.loads(ISSUE_EXAMPLE)


def test_the_issues_example_loads_in_si_units(tmp_path: Path) -> None:
    path = tmp_path / "fast.toml"
    path.write_text(ISSUE_EXAMPLE)
    sc = load_scenario(path)
    assert (sc.name, sc.duration_s, sc.lidar, sc.seed) == ("left wall, fast", 8.0, "UST-10LX", 1)
    assert sc.pose == (0.0, 0.0, pytest.approx(math.pi / 4))
    assert sc.walls == (((-2.0, 1.0), (40.0, 1.0)),)
    (ob,) = sc.obstacles
    assert (ob.center, ob.radius_m, ob.appear_within_m, ob.speed_mps) == ((6.0, 0.0), 0.2, 1.0, 1.2)
    assert ob.path == ((6.0, 1.0), (6.0, 0.0))
    config = sc.config()
    assert config.drive.mode is DriveMode.WALL_FOLLOW and config.drive.speed_mps == 1.5


def test_config_sections_merge_over_the_config_table_key_by_key() -> None:
    table = example()
    table["safety"] = {"front_min_distance_m": 0.3}
    table["car"]["front_m"] = 0.25  # [car] holds the pose and the config's car keys alike
    base = {"drive": {"side": "right", "speed_mps": 0.7}, "pid": {"kd": 0.05}, "preset": "custom"}
    config = parse_scenario(table).config(base)
    assert config.drive.side is FollowSide.LEFT  # the scenario wins ...
    assert config.pid.kd == 0.05  # ... and what it does not set comes from the base
    assert config.safety.front_min_distance_m == 0.3 and config.car.front_m == 0.25
    assert merge_tables({"a": {"x": 1, "y": 2}}, {"a": {"y": 3}}) == {"a": {"x": 1, "y": 3}}


def test_vehicle_and_sim_sections_override_the_model() -> None:
    table = example()
    table["vehicle"] = {"max_decel_mps2": 4.0, "actuation_delay_s": 0.05}
    table["sim"] = {"range_noise_m": 0.0, "dropout_fraction": 0.1}
    sc = parse_scenario(table)
    assert sc.vehicle.max_decel_mps2 == 4.0 and sc.vehicle.actuation_delay_s == 0.05
    assert sc.vehicle.wheelbase_m == 0.325  # the rest keep their defaults
    assert sc.sim.range_noise_m == 0.0 and sc.sim.dropout_fraction == 0.1


def key_pattern(key: str) -> str:
    """A message that starts with the dotted key, then its value or the complaint."""
    return rf"^{re.escape(key)}[ :]"


def edit(path: tuple[str | int, ...], value: Any) -> dict[str, Any]:
    """The example with the key at `path` set to `value`."""
    table: Any = example()
    node = table
    for step in path[:-1]:
        node = node[step]
    node[path[-1]] = value
    return table


@pytest.mark.parametrize(("path", "value", "named"), [
    (("colour",), "red", "colour"),  # unknown top-level key
    (("drive", "speeed_mps"), 1.0, "drive.speeed_mps"),  # unknown key in a config section
    (("vehicle",), {"wheelbase": 0.3}, "vehicle.wheelbase"),
    (("sim",), {"noise": 0.3}, "sim.noise"),
    (("walls", 0, "colour"), "red", "walls[0].colour"),
    (("obstacles", 0, "radius"), 0.2, "obstacles[0].radius"),
    (("car", "pose_deg"), [0, 0, 0], "car.pose_deg"),
])
def test_unknown_keys_name_the_key(path: tuple[Any, ...], value: Any, named: str) -> None:
    with pytest.raises(ConfigError, match=key_pattern(named)):
        parse_scenario(edit(path, value))


@pytest.mark.parametrize(("path", "value", "named"), [
    (("duration_s",), "8 s", "duration_s"),
    (("seed",), 1.5, "seed"),
    (("lidar",), "UST-20LX", "lidar"),
    (("drive", "mode"), "race", "drive.mode"),
    (("car", "pose"), [0.0, "north", 0.0], "car.pose[1]"),
    (("walls", 0, "points"), [[0.0, 1.0], [1.0]], "walls[0].points[1]"),
    (("obstacles", 0, "center"), [1.0, 2.0, 3.0], "obstacles[0].center"),
    (("obstacles", 0, "appear_within_m"), True, "obstacles[0].appear_within_m"),
    (("walls", 0, "reflectance"), "dark", "walls[0].reflectance"),
    (("walls",), {"points": []}, "walls"),
])
def test_wrong_types_name_the_key(path: tuple[Any, ...], value: Any, named: str) -> None:
    with pytest.raises(ConfigError, match=key_pattern(named)):
        parse_scenario(edit(path, value))


@pytest.mark.parametrize(("path", "value", "named"), [
    (("duration_s",), 0.0, "duration_s"),
    (("drive", "speed_mps"), 9.0, "drive.speed_mps"),
    (("obstacles", 0, "radius_m"), -0.2, "obstacles[0].radius_m"),
    (("obstacles", 0, "reflectance"), 1.5, "obstacles[0].reflectance"),
    (("walls", 0, "reflectance"), 0.0, "walls[0].reflectance"),
    (("vehicle",), {"max_steering_rad": 2.0}, "vehicle.max_steering_rad"),
    (("sim",), {"dropout_fraction": 1.5}, "sim.dropout_fraction"),
    (("car", "pose"), [0.0, 0.0], "car.pose"),
    (("walls", 0, "points"), [[0.0, 1.0]], "walls[0].points"),
])
def test_out_of_range_values_name_the_key(path: tuple[Any, ...], value: Any, named: str) -> None:
    with pytest.raises(ConfigError, match=key_pattern(named)):
        parse_scenario(edit(path, value))


def test_missing_required_keys_and_file_errors_name_them(tmp_path: Path) -> None:
    table = example()
    del table["name"]
    with pytest.raises(ConfigError, match="^name: required"):
        parse_scenario(table)
    table = example()
    del table["obstacles"][0]["center"]
    with pytest.raises(ConfigError, match=r"^obstacles\[0\].center: required"):
        parse_scenario(table)
    bad = tmp_path / "bad.toml"
    bad.write_text(ISSUE_EXAMPLE.replace("speed_mps = 1.5", "speed_mps = 15.0"))
    with pytest.raises(ConfigError, match=rf"^{bad}: drive.speed_mps = 15.0"):
        load_scenario(bad)
    with pytest.raises(ConfigError, match="no such file"):
        load_scenario(tmp_path / "missing.toml")
    (tmp_path / "broken.toml").write_text("name = ")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(tmp_path / "broken.toml")


def test_the_built_in_demo_is_shipped_and_valid() -> None:
    demo = builtin_scenario()
    assert demo.walls and demo.obstacles and demo.duration_s <= 10.0
    assert demo.config().drive.mode is DriveMode.WALL_FOLLOW


@pytest.mark.parametrize("name", ["demo", "left_wall_fast", "convex_corner_urg"])
def test_every_shipped_scenario_loads(name: str) -> None:
    sc = builtin_scenario(name)
    assert sc.name and sc.walls and sc.config() is not None


def test_every_lidar_model_can_be_chosen_and_no_other() -> None:
    assert {m.value for m in LidarModel} == set(MODELS)
    for model in MODELS:
        assert parse_scenario(edit(("lidar",), model)).lidar == model


def ahead_beam(reflectance: float | None, distance_m: float) -> Beam:
    """What the lidar's forward beam says at the start of a scenario with one wall across the
    way `distance_m` ahead, of `reflectance` (None: the key left out)."""
    wall: dict[str, Any] = {"points": [[distance_m, -5.0], [distance_m, 5.0]]}
    if reflectance is not None:
        wall["reflectance"] = reflectance
    sc = parse_scenario({"name": "wall ahead", "duration_s": 1.0, "walls": [wall],
                         "sim": {"range_noise_m": 0.0}})
    sim = Simulation(sc, sc.config())
    scan = sim.lidar.scan(sc.pose, sim.world, 0.0)
    return Beam(scan.beams[int(abs(scan.angles_rad).argmin())])


@pytest.mark.parametrize(("reflectance", "distance_m", "expected"), [
    (None, 9.5, Beam.RANGE), (None, 10.5, Beam.NO_ECHO),  # white by default: 10 m on a UST-10LX
    (0.1, 3.5, Beam.RANGE), (0.1, 4.5, Beam.NO_ECHO),  # dark: 4 m
])
def test_a_walls_reflectance_decides_how_far_the_lidar_sees_it(reflectance: float | None,
                                                               distance_m: float,
                                                               expected: Beam) -> None:
    assert ahead_beam(reflectance, distance_m) == expected


def test_an_obstacles_reflectance_is_read() -> None:
    table = example()
    table["obstacles"][0]["reflectance"] = 0.1
    (ob,) = parse_scenario(table).obstacles
    assert ob.reflectance == 0.1
    assert parse_scenario(example()).obstacles[0].reflectance == 0.9
