"""The progress instruments (issue 26): the drawn worlds have what they claim, the judge tells
a car that parked for good from one that kept going and a needless stop from a needed one,
the physics bound is the closed form where there is one, and `racecar sweep --families
progress` and `benchmarks/tracks.py` run and print their figures.

Every map here is drawn by the test or by the package (`racecar.sweep.worlds`); the published
maps stay out of the suite. The runs are a few seconds of simulated time each.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import benchmark_scripts
from racecar import cli
from racecar.config import parse_config
from racecar.errors import ConfigError
from racecar.sim.grid_map import load_map, save_map
from racecar.sim.runner import RunResult, Trace
from racecar.sim.vehicle import VehicleParams
from racecar.sim.world import World
from racecar.sweep import progress, worlds
from racecar.sweep.lanes import Lane, corridor_axis, find_maps, occupied_at
from racecar.sweep.progress import MAP_KIND, START_CLEAR_M, draw_progress_cases, progress_case
from racecar.sweep.progress_judge import (PARKED_FOR_GOOD_S, false_stop_times, judge_run,
                                          reason_key, run_progress_case, stuck_why)
from racecar.sweep.runner import draw_sweep_cases
from racecar.sweep.speed_profile import distance_bound_m

BEST = parse_config({"preset": "best"})
RES = 0.05


def free_run_m(world: worlds.DrawnWorld, x: float, y: float, angle: float,
               limit_m: float = 6.0) -> float:
    """How far from (x, y) along `angle` the cells stay free, to a cell."""
    steps = np.arange(0.0, limit_m, RES / 2)
    points = np.column_stack([x + steps * math.cos(angle), y + steps * math.sin(angle)])
    hit = occupied_at(world.occupied, world.resolution_m, world.origin, points)
    return float(steps[np.argmax(hit)]) if hit.any() else limit_m


def test_every_pocket_is_a_dead_end_too_narrow_to_turn_round_in() -> None:
    u_turn = worlds.u_turn_width_m(VehicleParams())
    assert 2.2 < u_turn < 2.25  # turning radius 0.92 m, the outer front corner's 1.16 m
    pockets = [(world, f) for k in range(6)
               for world in [worlds.draw_world("pocket", np.random.default_rng(k))]
               for f in world.features if f.name == "pocket"]
    assert len(pockets) >= 6
    for world, f in pockets:
        across = f.toward_rad + math.pi / 2
        for depth in (0.3, 0.8, 1.3):  # measured across, at three depths inside it
            x, y = f.x_m + depth * math.cos(f.toward_rad), f.y_m + depth * math.sin(f.toward_rad)
            width = free_run_m(world, x, y, across) + free_run_m(world, x, y, across + math.pi)
            assert width == pytest.approx(f.size_m, abs=2 * RES)
            assert 1.0 - 2 * RES <= width < u_turn - 0.3
        # A dead end: its back wall within 3 m, and the corridor behind its mouth.
        assert 1.5 - RES <= free_run_m(world, f.x_m, f.y_m, f.toward_rad) <= 3.0 + 2 * RES
        assert free_run_m(world, f.x_m, f.y_m, f.toward_rad + math.pi) >= 1.5 - RES


def test_every_track_is_a_closed_loop_1_8_to_3_m_wide_with_hairpins_of_1_to_3_m() -> None:
    hairpins = 0
    for k in range(6):
        world = worlds.draw_world("track", np.random.default_rng(k))
        lane = world.lane
        assert np.hypot(*(lane.points[0] - lane.points[-1])) < 0.15  # it closes
        for f in world.features:
            if f.name != "hairpin":
                continue
            hairpins += 1
            # From the centre toward the apex: wall (the divider's tip), free, wall.
            inner = free_run_m(world, f.x_m, f.y_m, f.toward_rad, 0.5)
            start = inner if occupied_at(world.occupied, RES, world.origin,
                                         np.array([f.x_m, f.y_m])) else 0.0
            tip = start
            while occupied_at(world.occupied, RES, world.origin, np.array(
                    [f.x_m + tip * math.cos(f.toward_rad), f.y_m + tip * math.sin(f.toward_rad)])):
                tip += RES / 2
            x0 = f.x_m + tip * math.cos(f.toward_rad)
            y0 = f.y_m + tip * math.sin(f.toward_rad)
            width = free_run_m(world, x0, y0, f.toward_rad)
            radius = tip + width / 2  # the measured centre line's radius
            assert 1.8 - 2 * RES <= width <= 3.0 + 2 * RES
            assert 1.0 - 2 * RES <= radius <= 3.0 + 2 * RES
            assert radius == pytest.approx(f.size_m, abs=2 * RES)
            assert tip >= 0.1 - RES  # a divider of at least 0.2 m between the legs
    assert hairpins >= 12


def test_corridor_worlds_have_doors_recesses_pillars_and_steps() -> None:
    names = [f.name for k in range(4)
             for f in worlds.draw_world("corridor", np.random.default_rng(k)).features]
    for name in ("door", "recess", "pillar", "step_in", "step_out", "corner"):
        assert name in names, name
    world = worlds.draw_world("corridor", np.random.default_rng(0))
    for f in world.features:
        if f.name == "door":  # through the wall, into a room at least 3 m deep
            assert free_run_m(world, f.x_m, f.y_m, f.toward_rad) >= 3.0 + worlds.WALL_M


def test_starts_are_clear_and_head_along_the_lane(tmp_path: Path) -> None:
    cases = draw_progress_cases(30, seed=3, config=BEST, worlds=tmp_path)
    assert {c.kind for c in cases} == {"progress_corridor", "progress_pocket", "progress_track"}
    assert {c.side for c in cases} == {"left", "right"}
    car = VehicleParams()
    for case in cases:
        grid = load_map(case.table["map"], tmp_path)
        x, y, heading_deg = case.table["car"]["pose"]
        pose = (x, y, math.radians(heading_deg))
        # The footprint's exact clearance to the map's walls (not the cells the drawing tested).
        clear = World([], [], outlines=grid.walls).clearance_m(pose, car.footprint_x_m,
                                                                car.half_width_m)
        assert clear >= START_CLEAR_M - RES, case.index
        # Along the lane, either way: within the drawn 5 degrees of its nearest stretch.
        world = worlds.draw_world(case.kind.removeprefix("progress_"), np.random.default_rng(
            [3 + progress.SEED_OFFSET, 0, case.index // progress.RUNS_PER_WORLD]))
        points = world.lane.points
        k = int(np.argmin(np.hypot(points[:, 0] - x, points[:, 1] - y)))
        d = points[(k + 1) % len(points)] - points[k - 1]
        off = math.remainder(pose[2] - math.atan2(d[1], d[0]), math.pi)
        assert abs(off) <= math.radians(progress.HEADING_ERROR_DEG + 1.0), case.index
        assert 1.0 <= case.speed_mps <= 5.0 and 0.5 <= case.desired_m <= 1.0
        assert 30.0 <= case.duration_s <= 60.0 and 0.0 < case.bound_m <= case.speed_mps * 60
    # The same (seed, index), the same case and world, whatever the count; another seed, not.
    image = Path(cases[6].table["map"]).with_suffix(".png")
    drawn = image.read_bytes()
    assert draw_progress_cases(7, seed=3, config=BEST, worlds=tmp_path)[6] == cases[6]
    assert image.read_bytes() == drawn
    assert draw_progress_cases(7, seed=4, config=BEST, worlds=tmp_path)[6] != cases[6]


def test_a_plain_map_s_starts_lie_in_its_corridors_heading_along_them(tmp_path: Path) -> None:
    # An L of corridors 2 m wide (no centre line beside it): along x, then up along y.
    cols, rows = round(14 / RES), round(14 / RES)
    cx = (np.arange(cols) + 0.5) * RES
    cy = 14 - (np.arange(rows) + 0.5) * RES
    X, Y = np.meshgrid(cx, cy)
    free = ((X > 1) & (X < 12) & (Y > 1) & (Y < 3)) | ((X > 10) & (X < 12) & (Y > 1) & (Y < 13))
    save_map(tmp_path / "ell.yaml", ~free, RES, (0.0, 0.0))
    (chart,), problems = find_maps(tmp_path)
    assert problems == [] and chart.lane is None and chart.corridors is not None
    cells = chart.corridors
    headings = {}
    for i in range(0, cells.x_m.size, 7):
        axis = corridor_axis(cells, i)
        if axis is not None:
            headings[(float(cells.x_m[i]), float(cells.y_m[i]))] = axis
    assert len(headings) >= 20
    along = 0
    for (x, y), axis in headings.items():
        if math.hypot(x - 11.0, y - 2.0) < 3.0:
            continue  # the corner, where the ridge bends
        leg = 0.0 if y < 3.0 else math.pi / 2  # the x leg, or the y leg
        assert abs(math.remainder(axis - leg, math.pi)) < math.radians(5), (x, y, axis)
        along += 1
    assert along >= 15
    cases = draw_progress_cases(6, seed=1, config=BEST, maps=[chart])
    for case in cases:
        x, y, _ = case.table["car"]["pose"]
        assert not chart.grid.is_occupied(x, y) and case.kind == MAP_KIND
        assert math.isnan(case.bound_m)  # no lane: no bound


def _grid(path: Path, width_m: float, height_m: float, free) -> Path:
    """A map `width_m` x `height_m` from (0, 0), free where `free(X, Y)` of the cell centres."""
    cols, rows = round(width_m / RES), round(height_m / RES)
    X, Y = np.meshgrid((np.arange(cols) + 0.5) * RES, height_m - (np.arange(rows) + 0.5) * RES)
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_map(path, ~free(X, Y), RES, (0.0, 0.0))


def _dead_end(folder: Path) -> Path:
    """A corridor 2 m wide and 9 m long, closed at both ends."""
    return _grid(folder / "dead_end.yaml", 10, 4,
                 lambda X, Y: (X > 0.5) & (X < 9.5) & (Y > 1) & (Y < 3))


def _box(folder: Path) -> Path:
    """A free box 0.85 m by 0.5 m: the car (0.55 m by 0.28 m) fits, and cannot move 1 m."""
    return _grid(folder / "box.yaml", 3, 3,
                 lambda X, Y: (X > 0.9) & (X < 1.75) & (Y > 1.25) & (Y < 1.75))


def _ring(path: Path) -> tuple[Path, Lane]:
    """A ring track 2.5 m wide round a 6 m island (the simulator's map tests' ring)."""
    def free(X, Y):
        r = np.hypot(X - 10, Y - 10)
        return (r >= 6.0) & (r <= 8.5)
    a = np.linspace(0, 2 * math.pi, 360, endpoint=False)
    return _grid(path, 20, 20, free), Lane(np.column_stack([10 + 7.25 * np.cos(a),
                                                            10 + 7.25 * np.sin(a)]),
                                           np.full(360, 1.25), np.full(360, 1.25))


def _write_centerline(path: Path, lane: Lane) -> None:
    rows = "\n".join(f"{x:.4f}, {y:.4f}, {r:.3f}, {le:.3f}"
                     for (x, y), r, le in zip(lane.points, lane.right_m, lane.left_m))
    path.write_text("# x_m, y_m, w_tr_right_m, w_tr_left_m\n" + rows + "\n")


def _case(path: Path, pose: tuple[float, float, float], drive: tuple[str, float, float],
          duration_s: float, bound_m: float = math.nan) -> progress.ProgressCase:
    header = {"name": f"0: {path.stem}", "duration_s": duration_s, "lidar": "UST-10LX", "seed": 1}
    return progress_case(0, MAP_KIND, path, pose, drive, bound_m, header)


def test_a_car_at_a_dead_end_is_parked_for_good_with_a_way_back_and_one_boxed_in_without(
        tmp_path: Path) -> None:
    # Following the left wall up a corridor closed at its far end: the gate stops the seed's
    # car there, for good (it has no recovery); best's backs out and drives on.
    dead_end = _case(_dead_end(tmp_path), (1.2, 2.0, 0.0), ("left", 0.8, 2.0), 15.0)
    recovered = run_progress_case(dead_end, {"preset": "best"})
    assert not recovered.collided and not recovered.parked_for_good
    assert not recovered.false_stop and not recovered.stuck
    parked = run_progress_case(dead_end, {"preset": "seed"})
    assert not parked.collided and parked.parked_for_good
    assert parked.still_s >= PARKED_FOR_GOOD_S and parked.parked_at_s <= 15.0 - PARKED_FOR_GOOD_S
    assert parked.parked_x_m > 9.5 - 2.5 and parked.travel_m < 9.0  # at the end, not before
    assert parked.end_reason == "front" and parked.stop_reasons.get("front", 0) >= 1  # cones
    assert not parked.stuck and not parked.false_stop  # the wall was in the way
    assert parked.way_on  # backing out the way it came was free
    assert parked.cruise_share < 0.35
    # A car in a box barely larger than itself never moves, and could not have.
    boxed = run_progress_case(_case(_box(tmp_path), (1.4, 1.5, 0.0), ("left", 0.5, 1.0), 12.0),
                              {"preset": "best"})
    assert not boxed.collided and boxed.parked_for_good and boxed.travel_m < 0.1
    assert not boxed.way_on and not boxed.false_stop


def test_a_car_on_a_ring_keeps_going_and_one_that_hits_the_end_wall_has_collided(
        tmp_path: Path) -> None:
    ring, lane = _ring(tmp_path / "ring.yaml")
    bound = distance_bound_m(lane, 0.0, True, 1.5, 12.0, 3.0, 3.0, 6.0)
    driving = run_progress_case(_case(ring, (10.0, 2.75, 0.0), ("left", 1.0, 1.5), 12.0, bound),
                                {"preset": "best"})
    assert not driving.collided and not driving.parked_for_good and driving.still_s == 0.0
    assert driving.cruise_share > 0.85 and driving.bound_share > 0.85
    assert math.isnan(driving.parked_x_m) and driving.parked_near == "" and not driving.way_on
    # The seed's gate at 4 m/s up the dead end: its flat stopping distance is too short.
    hit = run_progress_case(_case(_dead_end(tmp_path), (1.2, 2.0, 0.0), ("left", 0.8, 4.0),
                                  6.0), {"preset": "seed"})
    assert hit.collided and hit.preventable and hit.impact_speed_mps > 1.0
    assert not hit.parked_for_good and hit.min_clearance_m == 0.0 and hit.travel_m > 7.0


def _result(trace: Trace, travel_m: float) -> RunResult:
    """A finished run around `trace` (what judge_run reads of it)."""
    end = (float(trace.x_m[-1]), float(trace.y_m[-1]), float(trace.heading_rad[-1]))
    return RunResult(name="made", collided=False, impact_speed_mps=0.0,
                     min_clearance_m=float(trace.clearance_m.min()), end_distance_m=math.inf,
                     stopped=True, score=None, mean_abs_error_m=None,
                     safety_stops=int(np.count_nonzero(np.diff(trace.stop.astype(int)) == 1)),
                     sim_time_s=float(trace.time_s[-1]), wall_time_s=0.0, travel_m=travel_m,
                     desired_distance_m=0.8, scenario=None,  # type: ignore[arg-type]
                     trace=trace, end_pose=end, obstacle_centers=np.empty((0, 2)),
                     obstacles_present=np.empty(0, dtype=bool))


def _recovery_trace(end_reason: str) -> Trace:
    """20 s at 40 Hz: 1 m at 0.5 m/s up a hall, stopped for the wall across (`path`) for 2 s,
    0.6 m back at 0.3 m/s, then stopped for good with `end_reason`."""
    t = np.arange(0.0, 20.0, 0.025)
    speed = np.select([t < 2.0, t < 4.0, t < 6.0], [0.5, 0.0, -0.3], 0.0)
    x = 1.0 + np.concatenate([[0.0], np.cumsum(speed[:-1] * 0.025)])
    stop = ((t >= 2.0) & (t < 4.0)) | (t >= 6.0)
    reason = np.where((t >= 2.0) & (t < 4.0), "path", np.where(t >= 6.0, end_reason, ""))
    n = t.size
    return Trace(time_s=t, x_m=x, y_m=np.zeros(n), heading_rad=np.zeros(n), speed_mps=speed,
                 wall_distance_m=np.full(n, 0.8), clearance_m=np.full(n, 0.3),
                 command_speed_mps=np.where(stop, 0.0, speed), command_steering_rad=np.zeros(n),
                 stop=stop, reason=reason.astype(str))


def test_a_recovery_that_gives_up_is_stuck_and_says_why() -> None:
    # A hall 1.6 m wide, a wall across 0.2 m ahead of the bumper where the car first stopped.
    hall = World([((-5.0, -0.8), (2.4, -0.8)), ((-5.0, 0.8), (2.4, 0.8)),
                  ((2.4, -0.8), (2.4, 0.8))], [])
    asked = np.column_stack([np.full(800, 0.5), np.zeros(800)])
    case = _case(Path("hall.yaml"), (1.0, 0.0, 0.0), ("left", 0.8, 0.5), 20.0)
    why = "no admissible arc forward, 0.6 m backed of 0.6 m, 3 attempts"
    stuck = judge_run(case, _result(_recovery_trace(f"stuck: {why}"), 1.6), asked, hall, BEST,
                      0.01)
    assert stuck.stuck and stuck.stuck_why == why and stuck.end_reason.startswith("stuck")
    assert stuck.stop_reasons == {"path": 1, "stuck": 1}
    assert stuck.parked_for_good and stuck.still_s == pytest.approx(14.0, abs=0.05)
    assert stuck.parked_x_m == pytest.approx(1.4, abs=0.02)
    assert stuck.way_on  # backing on down the hall was free: the recovery gave up too soon
    assert not stuck.false_stop  # the wall across was within the stopping path at 0.5 m/s
    # The same run ending in another stop is parked, not stuck.
    other = judge_run(case, _result(_recovery_trace("no_wall: searched 3.00 m"), 1.6), asked,
                      hall, BEST, 0.01)
    assert not other.stuck and other.stuck_why == "" and other.parked_for_good
    assert other.stop_reasons == {"no_wall": 1, "path": 1}
    # Whatever follows the word: a key of its own, and the rest as the why.
    assert reason_key("stuck (2 attempts)") == "stuck"
    assert stuck_why("stuck (2 attempts)") == "(2 attempts)"
    assert stuck_why("stuck") == "" and stuck_why("path") is None


def _trace(pose: tuple[float, float, float], speed: float, steering: float) -> Trace:
    """Two scans: driving, then the gate's stop, at `pose`."""
    col = lambda a, b: np.array([a, b], dtype=float)  # noqa: E731
    return Trace(time_s=col(0.0, 0.025), x_m=col(pose[0], pose[0]), y_m=col(pose[1], pose[1]),
                 heading_rad=col(pose[2], pose[2]), speed_mps=col(speed, speed),
                 wall_distance_m=col(math.inf, math.inf), clearance_m=col(1.0, 1.0),
                 command_speed_mps=col(speed, 0.0), command_steering_rad=col(steering, steering),
                 stop=np.array([False, True]), reason=np.array(["", "path"]))


def test_a_stop_is_false_only_where_nothing_was_in_the_way_of_the_path_asked() -> None:
    hall = World([((-5.0, -3.0), (30.0, -3.0)), ((-5.0, 3.0), (30.0, 3.0)),
                  ((6.0, -3.0), (6.0, 3.0))], [])  # a hall 6 m wide, a wall across at x = 6
    asked = np.array([[2.0, 0.0], [2.0, 0.0]])
    # At 2 m/s the gate's stop is 0.52 m: 4 m short of the wall across, nothing in the way.
    assert false_stop_times(_trace((1.0, 0.0, 0.0), 2.0, 0.0), asked, hall, BEST, 0.01) == [0.025]
    # 0.5 m from it (the bumper 0.29 m), the wall is in the way: a right stop.
    assert false_stop_times(_trace((5.5, 0.0, 0.0), 2.0, 0.0), asked, hall, BEST, 0.01) == []
    # In the open part, but asked for full lock toward the side wall 0.45 m away: in the way.
    lock = np.array([[2.0, -0.34], [2.0, -0.34]])
    assert false_stop_times(_trace((1.0, -2.55, 0.0), 2.0, -0.34), lock, hall, BEST, 0.01) == []
    # And the same stop with range noise of 30 cm: a reading could have called for it.
    assert false_stop_times(_trace((4.5, 0.0, 0.0), 2.0, 0.0), asked, hall, BEST, 0.3) == []
    assert false_stop_times(_trace((4.5, 0.0, 0.0), 2.0, 0.0), asked, hall, BEST, 0.01) == [0.025]


def test_a_stop_braking_from_a_faster_speed_the_gate_measured_is_not_false() -> None:
    """Scenario: the car brakes from 2.6 to 2.0 m/s over 0.1 s (the telemetry's timeout) in
    the hall, the window having asked for 2.0 m/s, and the gate stops it 1 m short of the wall
    across. Outcome: not a false stop. From 2.0 m/s the stopping path (0.52 m) ends 0.18 m
    short of the wall, but the gate may judge by the VESC's measured speed, up to 0.1 s old,
    and from 2.6 m/s the path reaches the wall; the same stop with the car at 2.0 m/s all the
    while is false."""
    hall = World([((-5.0, -3.0), (30.0, -3.0)), ((-5.0, 3.0), (30.0, 3.0)),
                  ((6.0, -3.0), (6.0, 3.0))], [])
    n = 5
    col = lambda *v: np.array(v, dtype=float)  # noqa: E731

    def braking(speeds: np.ndarray) -> Trace:
        return Trace(time_s=0.025 * np.arange(n), x_m=np.full(n, 5.0), y_m=np.zeros(n),
                     heading_rad=np.zeros(n), speed_mps=speeds,
                     wall_distance_m=np.full(n, math.inf), clearance_m=np.ones(n),
                     command_speed_mps=col(2.0, 2.0, 2.0, 2.0, 0.0),
                     command_steering_rad=np.zeros(n), stop=np.arange(n) == n - 1,
                     reason=np.array(["", "", "", "", "path"]))

    asked = np.tile([2.0, 0.0], (n, 1))
    assert false_stop_times(braking(col(2.6, 2.45, 2.3, 2.15, 2.0)), asked, hall, BEST,
                            0.01) == []
    assert false_stop_times(braking(np.full(n, 2.0)), asked, hall, BEST, 0.01) == [0.1]


def test_the_bound_is_the_closed_form_on_a_circle() -> None:
    # From rest at 3 m/s^2 to v = min(cruise, sqrt(a_lat r)), then v: v T - v^2 / 2a.
    a = np.linspace(0.0, 2 * math.pi, 720, endpoint=False)
    for radius, cruise in ((1.0, 2.0), (3.0, 2.0), (5.0, 5.0)):
        lane = Lane(np.column_stack([radius * np.cos(a), radius * np.sin(a)]),
                    np.ones(720), np.ones(720))
        v = min(cruise, math.sqrt(3.0 * radius))
        bound = distance_bound_m(lane, 0.0, True, cruise, 30.0, 3.0, 3.0, 6.0)
        assert bound == pytest.approx(v * 30.0 - v * v / 6.0, rel=2e-3), (radius, cruise)


def test_the_sweep_runs_the_progress_family_alone_and_prints_its_figures(tmp_path: Path,
                                                                        capsys) -> None:
    rows = tmp_path / "rows.jsonl"
    code = cli.main(["sweep", "--family", "progress", "--count", "2", "--seed", "2",
                     "--workers", "1", "--out", str(rows), "--json"])
    summary = json.loads(capsys.readouterr().out)
    figures = summary["families"]["progress"]
    assert summary["runs"] == figures["runs"] == 2
    for key in ("collisions", "parked_for_good", "stuck", "share_of_cruise_distance",
                "share_of_bound", "parked_for_good_indices", "parked_by_reason", "parked_near",
                "stops_by_reason", "by_kind", "cruise_share", "bound_share", "false_stops"):
        assert key in figures, key
    lines = [json.loads(line) for line in rows.read_text().splitlines()]
    assert [r["index"] for r in lines] == [0, 1] and {r["family"] for r in lines} == {"progress"}
    for r in lines:
        assert r["cruise_share"] == pytest.approx(
            r["travel_m"] / (r["speed_mps"] * r["duration_s"]), abs=1e-3)
        assert Path(r["scenario"]["map"]).is_file()  # the drawn world, beside the rows
        for key in ("parked_for_good", "still_s", "end_reason", "stuck", "stop_reasons",
                    "false_stop", "bound_share", "collided", "preventable"):
            assert key in r, key
    assert code == (1 if figures["parked_for_good"] or figures["false_stops"] else 0)
    assert figures["parked_with_a_way_on"] <= figures["parked_for_good"]
    assert set(figures["by_kind"]) == {"progress_corridor"}  # runs 0-4: the first world
    with pytest.raises(ConfigError, match="progress runs alone"):
        draw_sweep_cases(2, 1, ["obstacle", "progress"], BEST, tmp_path)


def test_the_sweep_drives_on_the_maps_of_a_folder_and_names_those_it_cannot_use(
        tmp_path: Path, capsys) -> None:
    folder = tmp_path / "maps"
    ring, lane = _ring(folder / "a_ring.yaml")
    _write_centerline(folder / "a_ring_centerline.csv", lane)
    (folder / "b_lost.yaml").write_text("image: b_lost.png\nresolution: 0.05\n"
                                        "origin: [0.0, 0.0, 0.0]\n")
    rows = tmp_path / "rows.jsonl"
    code = cli.main(["sweep", "--families", "progress", "--maps", str(folder), "--count", "1",
                     "--seed", "5", "--workers", "1", "--out", str(rows)])
    out, err = capsys.readouterr()
    assert "b_lost.yaml: skipped:" in err and "a_ring" not in err
    assert "progress_map" in out  # the progress table's row
    (line,) = [json.loads(r) for r in rows.read_text().splitlines()]
    assert line["kind"] == MAP_KIND and Path(line["scenario"]["map"]) == ring.resolve()
    assert 1.0 <= line["speed_mps"] <= 5.0 and line["bound_m"] > 0  # the centre line's bound
    assert not line["collided"] and code == (1 if line["parked_for_good"] else 0)
    x, y, _ = line["scenario"]["car"]["pose"]
    assert 6.0 + 0.5 <= math.hypot(x - 10, y - 10) <= 8.5 - 0.5  # on the track, off its walls


def test_the_track_benchmark_drives_a_folder_of_tracks_and_skips_what_it_cannot(
        tmp_path: Path, capsys) -> None:
    tracks = benchmark_scripts.load("tracks")
    folder = tmp_path / "tracks"
    ring, lane = _ring(folder / "Ring" / "Ring_map.yaml")
    _write_centerline(folder / "Ring" / "Ring_centerline.csv", lane)
    (folder / "Lost").mkdir()  # a YAML naming an image that is not there
    (folder / "Lost" / "Lost_map.yaml").write_text(
        "image: Lost_map.png\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\n")
    _write_centerline(folder / "Lost" / "Lost_centerline.csv", lane)
    _ring(folder / "Bare" / "Bare_map.yaml")  # a map without a centre line
    _ring(folder / "Zed" / "Zed_map.yaml")  # a second track, past --limit 1
    _write_centerline(folder / "Zed" / "Zed_centerline.csv", lane)
    summary, rows = tmp_path / "summary.md", tmp_path / "rows.jsonl"
    code = tracks.main([str(folder), "--sides", "left", "--desired", "0.8", "--speeds", "1.5",
                        "--duration", "12", "--workers", "1", "--limit", "1",
                        "--markdown", str(summary), "--out", str(rows)])
    out, err = capsys.readouterr()
    assert "Lost_map.yaml: skipped: map:" in err and "Lost_map.png: no such file" in err
    assert "Bare_map.yaml: skipped: no Bare_centerline.csv" in err
    # A line a run: collided, parked for good, stuck, the share of the cruise distance.
    (line,) = [x for x in out.splitlines() if x.startswith("Ring left 0.8 m 1.5 m/s: ")]
    assert "collided no, parked for good no, stuck -, 0.9" in line
    result = json.loads(out.strip().splitlines()[-1])
    assert result["runs"] == 1 and set(result["tracks"]) == {"Ring"}  # Zed: past the limit
    assert result["collisions"] == result["parked_for_good"] == result["stuck"] == 0
    assert code == 0
    assert 0.85 < result["share_of_cruise_distance"] <= result["share_of_bound"] + 0.02
    assert result["tracks"]["Ring"]["bound_of_cruise"]["1.5"] == pytest.approx(
        (1.5 * 12 - 1.5**2 / 6) / 18, abs=0.01)
    # The docs page's measured section: the commit, the verdicts, a table by distance and
    # speed, and the one by track that the run printed (a row per track and the total).
    text = summary.read_text()
    lines = text.splitlines()
    assert lines[0].startswith("Measured at commit `") and "1 tracks, 1 runs" in lines[0]
    assert lines[2].startswith("1 runs: 0 collided, 0 parked for good")
    (speed_row,) = [x for x in lines if x.startswith("| 0.8 | 1.5 | 1 | 0 | 0 | 0 | 0 | 0.9")]
    assert speed_row.split(" | ")[-2] == "1"  # the one run drove 0.90 or more of cruise
    by_track = lines[lines.index("By track, every wall, distance and speed together:") + 2:]
    assert by_track[0].startswith("| track | runs | collided | parked for good |")
    assert by_track[2].startswith("| Ring | 1 | 0 | 0 | 0 | 0 | 0 | 0.9")
    assert by_track[3].startswith("| **total** | 1 |") and "\n".join(by_track[:4]) in out
    # --rows reports that run again from its rows, running nothing: the same page.
    again = tmp_path / "again.md"
    assert tracks.main([str(folder), "--rows", str(rows), "--markdown", str(again)]) == 0
    assert again.read_text() == text
    # --tracks picks by name, and a name that is not there is an error.
    assert tracks.main([str(folder), "--tracks", "Nowhere", "--workers", "1"]) == 2
    assert "--tracks: no usable track Nowhere" in capsys.readouterr().err
