"""Worlds from maps: a scenario naming a ROS map_server map drives in the occupancy grid.

Each world here is written twice by the test itself: as occupied blocks rasterised into a
map_server map (PGM and YAML), and as the same blocks' outlines written as segments. The
map's walls (the occupied cells' outline) must give the segment world's beams, runs and
collisions; the map's validation errors must each name the key in one line.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers.hokuyo_models import MODELS
from racecar.sim.grid_map import load_map, save_map
from racecar.sim.lidar import SimLidar
from racecar.sim.runner import run_scenario
from racecar.sim.scenario import parse_scenario
from racecar.sim.vehicle import VehicleParams
from racecar.sim.world import TILED_ABOVE, World, footprint_clearance, point_segment_distance

REPO = Path(__file__).resolve().parent.parent
BASE = tomllib.loads((REPO / "config.toml").read_text())
RES = 0.05  # m per cell: the F1TENTH tracks' and the benchmark's resolution

Box = tuple[float, float, float, float]  # x0, x1, y0, y1


def rectangle(box: Box) -> list[list[float]]:
    x0, x1, y0, y1 = box
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]


class MapWorld:
    """A world inside `bounds` (outside it: occupied, as a map's outside is), made of occupied
    `blocks` or, for the ring, annuli about a centre."""

    def __init__(self, name: str, bounds: Box, blocks: list[Box] = (),
                 ring: tuple[float, float, float, float] | None = None) -> None:
        self.name, self.bounds, self.blocks, self.ring = name, bounds, list(blocks), ring
        x0, x1, y0, y1 = bounds
        cols, rows = round((x1 - x0) / RES), round((y1 - y0) / RES)
        cx = x0 + (np.arange(cols) + 0.5) * RES
        cy = y1 - (np.arange(rows) + 0.5) * RES  # row 0 at the top
        X, Y = np.meshgrid(cx, cy)
        occ = np.zeros((rows, cols), dtype=bool)
        for bx0, bx1, by0, by1 in self.blocks:
            occ |= (X >= bx0) & (X <= bx1) & (Y >= by0) & (Y <= by1)
        if ring is not None:
            rx, ry, r_in, r_out = ring
            r = np.hypot(X - rx, Y - ry)
            occ |= (r < r_in) | (r > r_out)
        self.occupied = occ

    def walls(self) -> list[list[list[float]]]:
        """The same world as segments."""
        out = [rectangle(self.bounds)] + [rectangle(b) for b in self.blocks]
        if self.ring is not None:
            rx, ry, r_in, r_out = self.ring
            a = np.linspace(0.0, 2.0 * math.pi, 721)
            out += [np.column_stack([rx + r * np.cos(a), ry + r * np.sin(a)]).tolist()
                    for r in (r_in, r_out)]
        return out

    def save(self, folder: Path) -> Path:
        return save_map(folder / f"{self.name}.yaml", self.occupied, RES,
                        (self.bounds[0], self.bounds[2]))


CORRIDOR = MapWorld("corridor", (-1.0, 21.0, -1.5, 1.5),
                     [(-1.0, 21.0, 0.8, 1.5), (-1.0, 21.0, -1.5, -1.2)])
L_TURN = MapWorld("l_turn", (-1.0, 8.0, -1.2, 8.0), [(-1.0, 5.0, 0.8, 8.0), (7.0, 8.0, -1.2, 8.0)])
LOOP = MapWorld("loop", (0.0, 16.0, 0.0, 12.0),  # a corridor round a block with two rooms
                 [(3.0, 6.0, 3.0, 9.0), (6.0, 7.0, 4.0, 9.0), (7.0, 10.0, 3.0, 9.0),
                  (10.0, 11.0, 3.0, 8.0), (11.0, 13.0, 3.0, 9.0)])
RING = MapWorld("ring", (0.0, 20.0, 0.0, 20.0), ring=(10.0, 10.0, 6.0, 8.5))
# Each world with a run in it: start pose, wall-follow settings, duration.
RUNS: list[tuple[MapWorld, list[float], dict[str, Any], float]] = [
    (CORRIDOR, [0.0, 0.0, 10.0], {"side": "left", "desired_distance_m": 0.5, "speed_mps": 1.5}, 3.0),
    (L_TURN, [2.0, 0.0, 0.0], {"side": "left", "desired_distance_m": 0.6, "speed_mps": 1.0}, 6.0),
    (LOOP, [4.5, 1.8, 0.0], {"side": "left", "desired_distance_m": 1.2, "speed_mps": 1.5}, 4.0),
    (RING, [10.0, 2.75, 0.0], {"side": "left", "desired_distance_m": 1.0, "speed_mps": 1.0}, 3.5),
]


def scenario_table(world: MapWorld, pose: list[float], drive: dict[str, Any], duration_s: float,
                   on_map: bool) -> dict[str, Any]:
    table: dict[str, Any] = {
        "name": f"{world.name} ({'map' if on_map else 'segments'})", "duration_s": duration_s,
        "preset": "best", "car": {"pose": pose}, "drive": {"mode": "wall_follow", **drive}}
    if on_map:
        table["map"] = f"{world.name}.yaml"
    else:
        table["walls"] = [{"points": w} for w in world.walls()]
    return table


@pytest.fixture(scope="module")
def maps(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("maps")
    for world, *_ in RUNS:
        world.save(folder)
    return folder


def write_yaml(folder: Path, text: str, name: str = "m.yaml") -> Path:
    (folder / name).write_text(text)
    return folder / name


# --- reading the map by the map_server rules -------------------------------------------------

def test_the_image_is_read_by_the_map_server_rules(tmp_path: Path) -> None:
    from PIL import Image

    # Top row: black, mid grey (unknown), white; bottom row: the same, negated in the map below.
    pixels = np.array([[0, 128, 254], [0, 128, 254]], dtype=np.uint8)
    Image.fromarray(pixels, mode="L").save(tmp_path / "g.png")
    base = "image: g.png\nresolution: 0.5\norigin: [-1.0, 2.0, 0.0]\n"
    plain = load_map(write_yaml(tmp_path, base).name, tmp_path)
    # p = (255 - v) / 255: black occupied, grey unknown (also occupied here), white free.
    assert plain.occupied.tolist() == [[True, True, False]] * 2
    negated = load_map(write_yaml(tmp_path, base + "negate: 1\n", "n.yaml").name, tmp_path)
    assert negated.occupied.tolist() == [[False, True, True]] * 2  # p = v / 255
    # Thresholds move grey: p = 0.498 is free below free_thresh = 0.5.
    loose = load_map(write_yaml(tmp_path, base + "free_thresh: 0.5\noccupied_thresh: 0.9\n",
                                "t.yaml").name, tmp_path)
    assert loose.occupied.tolist() == [[True, False, False]] * 2
    # Row 0 is the top: the origin is the lower-left corner, so the top row spans y 2.5-3.0.
    assert plain.extent == (-1.0, 0.5, 2.0, 3.0)
    assert not plain.is_occupied(0.25, 2.75) and plain.is_occupied(-0.75, 2.75)
    assert plain.is_occupied(0.25, 3.25)  # outside the image: occupied
    # The hash is of the YAML and the image: another origin is another map.
    import hashlib
    data = (tmp_path / "m.yaml").read_bytes() + (tmp_path / "g.png").read_bytes()
    assert plain.sha256 == hashlib.sha256(data).hexdigest() != negated.sha256


def test_a_rectangular_room_is_outlined_exactly(maps: Path) -> None:
    grid = load_map("corridor.yaml", maps)
    # One loop: the free corridor's outline, the four corners of y in [-1.2, 0.8].
    assert len(grid.walls) == 1
    corners = {(round(x, 6), round(y, 6)) for x, y in grid.walls[0]}
    assert corners == {(-1.0, -1.2), (21.0, -1.2), (21.0, 0.8), (-1.0, 0.8)}


def test_bad_maps_exit_2_with_one_line_naming_the_key(tmp_path: Path, capsys: Any) -> None:
    from racecar.cli import main

    CORRIDOR.save(tmp_path)
    text = (tmp_path / "corridor.yaml").read_text()
    cases = {
        "missing image": (text.replace("corridor.pgm", "gone.pgm"), [0.0, 0.0, 0.0],
                          "image: gone.pgm: no such file"),
        "bad key": (text + "orign: [0, 0, 0]\n", [0.0, 0.0, 0.0], "orign: unknown key"),
        "bad value": (text.replace("resolution: 0.05", "resolution: -1"), [0.0, 0.0, 0.0],
                      "resolution = -1"),
        "yaw": (text.replace(", 0.0]", ", 0.5]"), [0.0, 0.0, 0.0], "origin: yaw = 0.5"),
        "raw mode": (text + "mode: raw\n", [0.0, 0.0, 0.0], "mode = 'raw'"),
        "pose in a wall": (text, [0.0, 1.0, 0.0], "car.pose = [0.0, 1.0, 0.0]: the lidar is in"),
    }
    for name, (yaml_text, pose, named) in cases.items():
        (tmp_path / "bad.yaml").write_text(yaml_text)
        scenario = tmp_path / "s.toml"
        scenario.write_text(f'name = "x"\nduration_s = 1.0\nmap = "bad.yaml"\n[car]\npose = {pose}\n')
        assert main(["sim", str(scenario)]) == 2, name
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and named in err, (name, err)
        assert "map" in err or "car.pose" in err


# --- the map's walls against the same world as segments --------------------------------------

@pytest.mark.parametrize("model", sorted(MODELS))
def test_the_casters_agree_within_a_cell_on_every_beam(maps: Path, model: str) -> None:
    lidar = SimLidar(MODELS[model], 0.0, 0.0, np.random.default_rng(0))
    for world, pose, _, _ in RUNS:
        on_map = World([], [], outlines=load_map(f"{world.name}.yaml", maps).walls)
        on_segments = World(world.walls(), [])
        for dx in (0.0, 3.0):  # along the start and on down the road
            p = (pose[0] + dx, pose[1], math.radians(pose[2]))
            a, b = lidar.true_ranges(p, on_map), lidar.true_ranges(p, on_segments)
            # Closed worlds: a beam without a range reaches beyond the lidar's white range.
            assert np.isfinite(a).mean() > 0.3 and np.isfinite(b).mean() > 0.3
            if world.ring is None:  # cell-aligned: the same surfaces, to rounding
                seen = np.isfinite(a) & np.isfinite(b)
                assert (np.minimum(a, b)[~seen] >= lidar.ranges.white_m - RES).all()
                assert np.abs(a[seen] - b[seen]).max() <= RES, (world.name, model, dx)
            else:  # the ring's cells are a staircase: each hit within a cell of the other world
                for ranges, other in ((a, on_segments), (b, on_map)):
                    seen = np.isfinite(ranges)
                    angles = lidar.angles_rad[seen] + p[2]
                    hits = np.column_stack([p[0] + ranges[seen] * np.cos(angles),
                                            p[1] + ranges[seen] * np.sin(angles)])
                    gap = point_segment_distance(hits[:, None], other.segments[None, :, :2],
                                                 other.segments[None, :, 2:]).min(axis=1)
                    assert gap.max() <= RES, (model, dx, gap.max())


@pytest.mark.parametrize("world,pose,drive,duration_s", RUNS, ids=[r[0].name for r in RUNS])
def test_the_same_run_scores_the_same_on_the_map(maps: Path, world: MapWorld, pose: list[float],
                                                 drive: dict[str, Any], duration_s: float) -> None:
    on_map = run_scenario(parse_scenario(scenario_table(world, pose, drive, duration_s, True),
                                         maps), BASE)
    on_segments = run_scenario(parse_scenario(scenario_table(world, pose, drive, duration_s,
                                                             False), maps), BASE)
    assert on_map.score is not None and on_segments.score is not None
    assert on_map.score < 0.999  # the run is not trivially perfect
    assert abs(on_map.score - on_segments.score) <= 0.005
    assert not on_map.collided and not on_segments.collided
    assert on_map.travel_m == pytest.approx(on_segments.travel_m, abs=0.05)
    assert on_map.as_dict()["map"] == f"{world.name}.yaml"
    assert on_segments.as_dict()["map"] is None


def test_the_footprint_meets_mapped_walls_where_it_meets_the_segments(maps: Path) -> None:
    car = VehicleParams()
    for world, pose, _, _ in RUNS:
        on_map = World([], [], outlines=load_map(f"{world.name}.yaml", maps).walls)
        on_segments = World(world.walls(), [])
        x, y, heading = pose
        for turn in np.linspace(-90.0, 90.0, 7):  # the car turned toward and away from walls
            p = (x, y, math.radians(heading + turn))
            a = on_map.clearance_m(p, car.footprint_x_m, car.half_width_m)
            b = on_segments.clearance_m(p, car.footprint_x_m, car.half_width_m)
            assert a == pytest.approx(b, abs=1e-9 if world.ring is None else RES)


def test_a_large_worlds_tiled_clearance_is_the_clearance_to_every_segment(tmp_path: Path) -> None:
    # A ring track big enough to be tiled; a large hall round it puts poses in open space
    # too, beyond the tiles' radius from every wall, where the cut must not apply.
    track = load_map("big.yaml", MapWorld("big", (0.0, 50.0, 0.0, 50.0),
                                          ring=(25.0, 25.0, 18.0, 22.0)).save(tmp_path).parent)
    ring = World([], [], outlines=track.walls)
    assert len(ring.segments) > TILED_ABOVE
    hall = World([rectangle((-40.0, 90.0, -40.0, 90.0))], [], outlines=track.walls)
    rng = np.random.default_rng(3)
    car = VehicleParams()
    none, absent = np.empty((10, 0, 2)), np.empty((10, 0), dtype=bool)
    # Poses on the track and 9-14 m from its walls, in the infield and out in the hall, where
    # the tile under a pose may hold walls farther than one it leaves out.
    for world, radii in ((ring, (19.0, 21.0)), (hall, (4.0, 9.0)), (hall, (31.0, 36.0))):
        for _ in range(150):
            r, a = rng.uniform(*radii), rng.uniform(-math.pi, math.pi)
            start = np.array([25.0 + r * math.cos(a), 25.0 + r * math.sin(a),
                              rng.uniform(-math.pi, math.pi)])
            path = start + np.cumsum(rng.normal(0.0, 0.02, (10, 3)), axis=0)  # one interval
            tiled = world.clearances(path, car.footprint_x_m, car.half_width_m, none, absent)
            every = footprint_clearance(path, car.footprint_x_m, car.half_width_m,
                                        world.segments, none, world.radii, absent)
            np.testing.assert_array_equal(tiled, every)


def test_a_car_placed_against_a_mapped_wall_has_collided(maps: Path) -> None:
    # The lidar in a free cell, the rear bumper 0.34 m behind it across the corridor's side.
    table = {"name": "parked in the wall", "duration_s": 1.0, "map": "corridor.yaml",
             "car": {"pose": [0.0, 0.6, 90.0]}, "drive": {"mode": "straight", "speed_mps": 1.0}}
    assert run_scenario(parse_scenario(table, maps), BASE).collided
    table["car"] = {"pose": [0.0, 0.3, 90.0]}  # 0.5 m from it, 0.29 m from the bumper: free
    assert not run_scenario(parse_scenario(table, maps), BASE).collided


# --- figures, the run file, HIL --------------------------------------------------------------

def test_a_recorded_map_run_names_its_map_and_the_report_draws_it(maps: Path,
                                                                  tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from racecar.report import drawing, reading
    from racecar.sim import plots

    world, pose, drive, _ = RUNS[2]  # the loop, 1 s of it
    table = scenario_table(world, pose, drive, 1.0, True)
    result = run_scenario(parse_scenario(table, maps), BASE, record_dir=tmp_path)
    assert plots.plot_run(result, tmp_path / "sim.png").stat().st_size > 0
    (recorded,) = tmp_path.glob("*.mcap")
    run = reading.read_run(recorded)
    assert run.map == {"path": str((maps / "loop.yaml").resolve()),
                       "sha256": load_map("loop.yaml", maps).sha256}
    fig, ax = plt.subplots()
    assert drawing._draw_map(ax, run) == " on loop.yaml" and ax.images  # drawn under the path
    run.map = {**run.map, "sha256": "0" * 64}  # another grid under the same name
    fig2, ax2 = plt.subplots()
    assert "changed since the run" in drawing._draw_map(ax2, run) and not ax2.images
    plt.close(fig)
    plt.close(fig2)


def test_hil_drives_a_map_scenario_as_lock_step_does(maps: Path) -> None:
    import asyncio

    from racecar.config import parse_config
    from racecar.sim import hil
    from racecar.sim.scenario import merge_tables

    world, pose, drive, _ = RUNS[0]  # the corridor, 1.5 s
    scenario = parse_scenario(scenario_table(world, pose, drive, 1.5, True), maps)
    # As in test_sim_hil: this VM's stalls must not make the daemon hold the car.
    base = merge_tables(BASE, {"daemon": {"stale_scan_periods": 8.0}})
    lock = run_scenario(scenario, base)
    table = merge_tables(base, scenario.config_overrides)
    real = asyncio.run(asyncio.wait_for(hil.Hil(scenario, parse_config(table), table).run(), 60))
    assert real.as_dict()["map"] == lock.as_dict()["map"] == "corridor.yaml"
    assert not real.collided and real.travel_m > 1.0  # the daemon drove it down the corridor
    assert real.score is not None and lock.score is not None
    assert abs(real.score - lock.score) <= 0.02
