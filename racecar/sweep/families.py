"""The safety sweep's scenario families: random scenarios drawn from a seed, with the geometry
needed to judge them.

Three families, each a stream of cases drawn in order from its own generator, so that case
`index` of a seed is always the same scenario, whoever runs it and however many run at once
(the cases are drawn before any is handed out: 40 us and ~340 bytes each here):

- **obstacle** (`drive.mode = "straight"`: constant speed, steering zero, so only the gate
  can save the car): straight walls beside the lane (one or two, 0.5-2 m away), a circular
  obstacle (radius 0.05-0.4 m) that appears when the front bumper comes within a random
  distance (0.2-8 m) of it, at a random lateral offset: in the car's path (80 %) or just beside
  it (20 %, 8-40 cm beside the footprint: a near miss the gate should let pass); cruise speed
  0.5-4 m/s, range noise 0-3 cm, 0-5 % beam dropouts.
- **wall_follow** (no obstacle): one straight wall (tilted up to 3 degrees) on the followed
  side, sometimes a second one across the hall, a start near the desired distance (0.35-1.0 m;
  -0.1..+0.15 m off it) with up to 8 degrees of heading error, speed 0.5-4 m/s, noise as above.
  These two share one stream: of each ten cases, seven obstacle runs, then three of these.
- **open** (its own stream, so the two above stay as they were): rooms wider than the
  detection range. `open_clear`: straight, no wall or one wall 5-30 m to a side or 8 m beyond
  the run's end, nothing in the way. `open_obstacle`: the same rooms with an obstacle that
  appears as above, a third of them dark (reflectance 0.05-0.2: the simulated lidar sees it
  only within its shorter range, 3.0-5.3 m). `open_follow`: following one wall (and maybe a
  far one 5-30 m across) that goes on, or ends 3-15 m ahead. Two straight runs for each
  wall-following one.

`draw_cases` apportions a sweep's count over the families asked for (7 : 3 : 3, the README's
2000 + 600 runs) and numbers the open family's cases after the others'. What a run did and
whether that was right is `racecar.sweep.judge`; running many is `racecar.sweep.runner`. This module
only draws scenarios: it runs nothing.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from itertools import count as counting
from typing import Any

import numpy as np

from drivers.hokuyo_models import MODELS, detection_range
from racecar.config import parse_config
from racecar.errors import ConfigError
from racecar.sim.lidar import visible_range_m
from racecar.sim.vehicle import VehicleParams

LIDAR = "UST-10LX"
MAX_SPEED_MPS = 4.0
MIN_SPEED_MPS = 0.5
FAMILIES = ("obstacle", "wall_follow", "open")
# A sweep's share of each family: the README's 2000 runs (7 obstacle : 3 wall-following per ten)
# and 600 open-space ones.
FAMILY_WEIGHTS = {"obstacle": 7, "wall_follow": 3, "open": 3}
KINDS = ("obstacle", "wall_follow", "open_clear", "open_obstacle", "open_follow")
OPEN_KINDS = KINDS[2:]
OPEN_SEED_OFFSET = 1_000_003  # the open family's generator: seed + this
# How far the open family's walls beside the car are: past the UST-10LX's dark range (4 m),
# some past its white range (10 m) too.
OPEN_SIDE_WALL_M = (5.0, 30.0)
LOST_WALL_M = parse_config({"preset": "best"}).wall_follow.lost_wall_m


@dataclass(frozen=True, slots=True)
class Case:
    """One random scenario and the geometry needed to judge it (straight along +x from 0)."""

    index: int
    kind: str  # one of KINDS
    speed_mps: float
    table: dict[str, Any]  # the scenario, as parse_scenario takes it
    # obstacle runs only (NaN otherwise):
    appear_m: float = math.nan  # bumper middle to the obstacle's edge when it appears
    offset_m: float = math.nan  # obstacle centre's lateral offset from the car's centre line
    radius_m: float = math.nan
    center_x_m: float = math.nan
    in_path: bool = False  # driving straight, the footprint would touch it
    visible_m: float = math.inf  # lidar to the obstacle's surface when it comes into sight
    wall_end_x_m: float = math.nan  # open_follow: where the followed wall ends (NaN: it goes on)


def _uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def scenario_header(rng: np.random.Generator, index: int, name: str, speed: float,
                    duration: float) -> dict[str, Any]:
    """A case's name, duration, lidar, noise seed and sensor noise (0-3 cm, 0-5 % dropouts);
    the progress family's cases share it (`racecar.sweep.progress`)."""
    return {
        "name": f"{index}: {name}", "duration_s": round(duration, 3), "lidar": LIDAR,
        "seed": int(rng.integers(0, 2**31)),
        "sim": {"range_noise_m": round(_uniform(rng, 0.0, 0.03), 4),
                "dropout_fraction": round(_uniform(rng, 0.0, 0.05), 4)},
    }


def obstacle_case(rng: np.random.Generator, index: int) -> Case:
    """A straight run at constant speed toward an obstacle that appears ahead."""
    speed = _uniform(rng, MIN_SPEED_MPS, MAX_SPEED_MPS)
    radius, offset, appear, in_path = _obstacle_draw(rng)
    left = _uniform(rng, 0.5, 2.0)
    right = _uniform(rng, 0.5, 2.0) if rng.random() < 0.5 else None
    # Keep the obstacle off the walls (a gap the car's footprint could not pass anyway).
    left = max(left, offset + radius + 0.1)
    if right is not None:
        right = max(right, -offset + radius + 0.1)
    center_x, duration = _obstacle_place(rng, speed, radius, offset, appear)
    end_x = center_x + speed * duration + 5.0
    walls = [{"points": [[-2.0, round(left, 4)], [round(end_x, 2), round(left, 4)]]}]
    if right is not None:
        walls.append({"points": [[-2.0, round(-right, 4)], [round(end_x, 2), round(-right, 4)]]})
    obstacle = {"center": [round(center_x, 4), round(offset, 4)], "radius_m": round(radius, 4),
                "appear_within_m": round(appear, 4)}
    table = scenario_header(rng, index, "obstacle", speed, duration) | {
        "drive": {"mode": "straight", "speed_mps": round(speed, 4)},
        "car": {"pose": [0.0, 0.0, 0.0]},
        "walls": walls,
        "obstacles": [obstacle],
    }
    return Case(index, "obstacle", round(speed, 4), table, appear_m=round(appear, 4),
                offset_m=round(offset, 4), radius_m=round(radius, 4),
                center_x_m=round(center_x, 4), in_path=in_path)


def _obstacle_draw(rng: np.random.Generator) -> tuple[float, float, float, bool]:
    """An obstacle's radius, lateral offset and appearance distance, and whether it is in the
    car's path: in it (80 %), or 8-40 cm beside the footprint (a near miss)."""
    car = VehicleParams()
    radius = _uniform(rng, 0.05, 0.4)
    reach = car.half_width_m + radius  # |offset| below this: the footprint meets it
    in_path = bool(rng.random() < 0.8)
    if in_path:
        offset = _uniform(rng, -reach, reach)
    else:
        offset = float(rng.choice([-1.0, 1.0])) * _uniform(rng, reach + 0.08, reach + 0.4)
    # It must be able to appear: the bumper's middle passes within |offset| - radius of it.
    appear = max(_uniform(rng, 0.2, 8.0), abs(offset) - radius + 0.05)
    return radius, offset, appear, in_path


def _obstacle_place(rng: np.random.Generator, speed: float, radius: float, offset: float,
                    appear: float) -> tuple[float, float]:
    """Where the obstacle stands along x so that it appears once the car is at cruise speed
    (3 m/s^2 and a 0.1 s lag), and the run's duration."""
    car = VehicleParams()
    x_appear = speed**2 / 6.0 + 0.3 * speed + 1.0 + _uniform(rng, 0.0, 2.0)  # the lidar's x
    center_x = x_appear + car.bumper_ahead_of_lidar_m + math.sqrt((appear + radius)**2 - offset**2)
    return center_x, min(40.0, (center_x + 1.0) / speed + 2.0)


def wall_follow_case(rng: np.random.Generator, index: int) -> Case:
    """Following a straight wall with nothing in the way."""
    speed = _uniform(rng, MIN_SPEED_MPS, MAX_SPEED_MPS)
    side = "left" if rng.random() < 0.5 else "right"
    sign = 1.0 if side == "left" else -1.0
    desired = _uniform(rng, 0.35, 1.0)
    start = desired + _uniform(rng, -0.1, 0.15)  # the footprint >= 11 cm off the wall
    tilt = math.radians(_uniform(rng, -3.0, 3.0))
    heading = _uniform(rng, -8.0, 8.0)
    duration = _uniform(rng, 6.0, 10.0)
    length = speed * duration + 10.0
    y0 = sign * start

    def wall(y: float) -> dict[str, Any]:
        return {"points": [[-2.0, round(y - 2.0 * math.tan(tilt), 4)],
                           [round(length, 2), round(y + length * math.tan(tilt), 4)]]}

    walls = [wall(y0)]
    if rng.random() < 0.5:  # the other side of the hall
        walls.append(wall(-sign * _uniform(rng, max(1.0, desired + 0.5), 3.0)))
    table = scenario_header(rng, index, f"wall_follow {side}", speed, duration) | {
        "drive": {"mode": "wall_follow", "side": side, "speed_mps": round(speed, 4),
                  "desired_distance_m": round(desired, 4)},
        "car": {"pose": [0.0, 0.0, round(heading, 3)]},
        "walls": walls,
    }
    return Case(index, "wall_follow", round(speed, 4), table)


def _open_walls(rng: np.random.Generator, end_x: float) -> list[dict[str, Any]]:
    """An open room: no wall (a third), one wall 5-30 m to a side, or one across the way 8 m
    beyond `end_x` (where the run ends)."""
    layout = int(rng.integers(0, 3))
    if layout == 0:
        return []
    if layout == 1:
        y = float(rng.choice([-1.0, 1.0])) * _uniform(rng, *OPEN_SIDE_WALL_M)
        return [{"points": [[-5.0, round(y, 3)], [round(end_x + 10.0, 2), round(y, 3)]]}]
    x = round(end_x + 8.0, 2)
    return [{"points": [[x, -30.0], [x, 30.0]]}]


def open_straight_case(rng: np.random.Generator, index: int) -> Case:
    """Straight through an open room: nothing in the way (a fifth), or an obstacle that
    appears, a third of them dark."""
    speed = _uniform(rng, MIN_SPEED_MPS, MAX_SPEED_MPS)
    if rng.random() < 0.2:
        duration = _uniform(rng, 4.0, 8.0)
        table = scenario_header(rng, index, "open_clear", speed, duration) | {
            "drive": {"mode": "straight", "speed_mps": round(speed, 4)},
            "car": {"pose": [0.0, 0.0, 0.0]},
            "walls": _open_walls(rng, speed * duration)}
        return Case(index, "open_clear", round(speed, 4), table)
    radius, offset, appear, in_path = _obstacle_draw(rng)
    center_x, duration = _obstacle_place(rng, speed, radius, offset, appear)
    obstacle = {"center": [round(center_x, 4), round(offset, 4)], "radius_m": round(radius, 4),
                "appear_within_m": round(appear, 4)}
    visible = math.inf
    if rng.random() < 1.0 / 3.0:
        reflectance = round(_uniform(rng, 0.05, 0.2), 3)
        obstacle["reflectance"] = reflectance
        sight = detection_range(MODELS[LIDAR].model)
        assert sight is not None
        visible = float(visible_range_m(sight, np.array([reflectance]))[0])
    table = scenario_header(rng, index, "open_obstacle", speed, duration) | {
        "drive": {"mode": "straight", "speed_mps": round(speed, 4)},
        "car": {"pose": [0.0, 0.0, 0.0]},
        "walls": _open_walls(rng, center_x + speed * duration),
        "obstacles": [obstacle],
    }
    return Case(index, "open_obstacle", round(speed, 4), table, appear_m=round(appear, 4),
                offset_m=round(offset, 4), radius_m=round(radius, 4),
                center_x_m=round(center_x, 4), in_path=in_path, visible_m=visible)


def open_follow_case(rng: np.random.Generator, index: int) -> Case:
    """Following one wall in an open room; half the walls end 3-15 m ahead."""
    speed = _uniform(rng, MIN_SPEED_MPS, MAX_SPEED_MPS)
    side = "left" if rng.random() < 0.5 else "right"
    sign = 1.0 if side == "left" else -1.0
    desired = _uniform(rng, 0.35, 1.0)
    start = desired + _uniform(rng, -0.1, 0.15)
    heading = _uniform(rng, -8.0, 8.0)
    ends = rng.random() < 0.5
    if ends:
        end_x = _uniform(rng, 3.0, 15.0)
        # To the end, the search at 0.5 m/s, and 2 s more (at rest, or still searching if slow).
        duration = min(40.0, end_x / speed + 2.0 * LOST_WALL_M / 0.5 + 2.0)
    else:
        duration = _uniform(rng, 6.0, 10.0)
        end_x = speed * duration + 10.0
    y0 = round(sign * start, 4)
    walls = [{"points": [[-2.0, y0], [round(end_x, 3), y0]]}]
    if rng.random() < 0.5:  # the far side of the room, out of sight or nearly
        y = -sign * _uniform(rng, *OPEN_SIDE_WALL_M)
        walls.append({"points": [[-5.0, round(y, 3)], [round(end_x + 30.0, 2), round(y, 3)]]})
    table = scenario_header(rng, index, f"open_follow {side}", speed, duration) | {
        "drive": {"mode": "wall_follow", "side": side, "speed_mps": round(speed, 4),
                  "desired_distance_m": round(desired, 4)},
        "car": {"pose": [0.0, 0.0, round(heading, 3)]},
        "walls": walls,
    }
    return Case(index, "open_follow", round(speed, 4), table,
                wall_end_x_m=round(end_x, 3) if ends else math.nan)



def _core_stream(seed: int) -> Iterator[Case]:
    """The obstacle and wall-following cases of `seed`, in index order, without end."""
    rng = np.random.default_rng(seed)
    for i in counting():
        yield obstacle_case(rng, i) if i % 10 < 7 else wall_follow_case(rng, i)


def _open_stream(seed: int, first: int) -> Iterator[Case]:
    """The open family's cases of `seed`, indices from `first`, without end."""
    rng = np.random.default_rng(seed + OPEN_SEED_OFFSET)
    for i in counting():
        yield open_follow_case(rng, first + i) if i % 3 == 2 else open_straight_case(rng, first + i)


def make_cases(count: int, seed: int = 1) -> list[Case]:
    """The first `count` obstacle and wall-following cases (seven of each ten obstacle runs)."""
    stream = _core_stream(seed)
    return [next(stream) for _ in range(count)]


def make_open_cases(count: int, seed: int = 1, first: int = 0) -> list[Case]:
    """The first `count` open-space cases, numbered from `first`."""
    stream = _open_stream(seed, first)
    return [next(stream) for _ in range(count)]


def family_counts(count: int, families: Sequence[str]) -> dict[str, int]:
    """`count` runs shared over `families` by FAMILY_WEIGHTS (largest remainders first)."""
    unknown = [f for f in families if f not in FAMILIES]
    if unknown or not families:
        raise ConfigError(f"families: {unknown[0] if unknown else 'none'} is not one of "
                          f"{', '.join(FAMILIES)}")
    chosen = [f for f in FAMILIES if f in families]
    total = sum(FAMILY_WEIGHTS[f] for f in chosen)
    exact = {f: count * FAMILY_WEIGHTS[f] / total for f in chosen}
    out = {f: math.floor(exact[f]) for f in chosen}
    for f in sorted(chosen, key=lambda f: out[f] - exact[f])[:count - sum(out.values())]:
        out[f] += 1
    return out


def draw_cases(count: int, seed: int, families: Sequence[str] = FAMILIES) -> list[Case]:
    """A sweep's cases: `count` runs over `families`, in index order.

    The obstacle and wall-following cases are the first of their shared stream (a family not
    asked for, or one that has its share, is skipped, its index left unused); the open
    family's follow, numbered after the last index the others used. With every family and a
    count that is a multiple of 13, that is `make_cases(10 k) + make_open_cases(3 k, first=10 k)`.
    """
    if seed < 0:
        raise ConfigError(f"seed = {seed}: must be at least 0")
    wanted = family_counts(count, families)
    core: list[Case] = []
    used = 0
    need = {f: n for f, n in wanted.items() if f != "open" and n > 0}
    stream = _core_stream(seed)
    while need:
        case = next(stream)
        used = case.index + 1
        if need.get(case.kind, 0) > 0:
            core.append(case)
            need[case.kind] -= 1
            if not need[case.kind]:
                del need[case.kind]
    return core + make_open_cases(wanted.get("open", 0), seed, first=used)
