"""The simulator's model against hand-worked physics and geometry.

Vehicle: braking distance, speed and steering response, delay. Lidar: ranges to a known wall and
circle, the pair enumeration against a brute-force B x S cast, the Scan's format, noise and
dropouts, determinism, what each beam says (no echo, too near, error) and the reflectance rule.
World: footprint clearance, the followed wall's distance, obstacles that walk and appear.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.hokuyo_models import MODELS, detection_range
from drivers.types import Beam
from racecar.control.command import DriveCommand
from racecar.sim.lidar import SimLidar, visible_range_m
from racecar.sim.vehicle import Vehicle, VehicleParams, VehicleState
from racecar.sim.world import ObstacleSpec, World, footprint_clearance

DT = 0.001
P = VehicleParams()
X_SPAN, HALF_W = P.footprint_x_m, P.half_width_m


def cruising(speed: float, params: VehicleParams = P) -> Vehicle:
    """A car already at `speed` on a straight line, its cruise command in effect."""
    car = Vehicle(params, VehicleState(0.0, 0.0, 0.0, speed_mps=speed))
    car.command(DriveCommand(speed, 0.0), -params.actuation_delay_s)
    return car


def drive(car: Vehicle, duration_s: float) -> None:
    car.advance(car.time_s + duration_s, DT)


@pytest.mark.parametrize("speed", [0.5, 1.5, 4.0])
@pytest.mark.parametrize("stop", [DriveCommand(0.0, 0.0, brake=True), DriveCommand(0.0, 0.0)])
def test_braking_from_known_speed_stops_where_the_model_predicts(speed: float,
                                                                 stop: DriveCommand) -> None:
    car = cruising(speed)
    drive(car, 0.2)
    x0 = car.state.x_m
    assert car.state.speed_mps == pytest.approx(speed)
    car.command(stop, car.time_s)
    drive(car, 0.03 + speed / 6.0 + 0.5)
    # By hand: the delay at full speed, then v^2 / 2a at the friction-limited 6 m/s^2.
    expected = speed * 0.03 + speed**2 / (2 * 6.0)
    assert P.stopping_distance_m(speed) == pytest.approx(expected)
    assert car.state.x_m - x0 == pytest.approx(expected, abs=speed * DT)
    assert car.state.speed_mps == 0.0  # braking stops at rest, never reverses


def test_speed_follows_first_order_response_under_the_acceleration_limit() -> None:
    car = Vehicle(P, VehicleState(0.0, 0.0, 0.0))
    car.command(DriveCommand(2.0, 0.0), 0.0)
    drive(car, 0.03)  # the actuation delay: nothing moves yet
    assert car.state.speed_mps == 0.0
    drive(car, 0.1)  # (2 - v) / 0.1 s > 3 m/s^2 throughout, so the limit rules
    assert car.state.speed_mps == pytest.approx(0.3, abs=1e-9)
    # The limit holds until the gap is 3 m/s^2 x 0.1 s = 0.3 m/s (at 1.7 / 3 s), then the gap
    # closes exponentially with the 0.1 s time constant.
    drive(car, 1.7 / 3.0 - 0.1 + 0.2)
    assert car.state.speed_mps == pytest.approx(2.0 - 0.3 * math.exp(-2.0), abs=1e-9)
    drive(car, 3.0)
    assert car.state.speed_mps == pytest.approx(2.0, abs=1e-6)


def test_steering_slews_at_its_rate_and_stops_at_its_limit() -> None:
    car = cruising(1.0)
    car.command(DriveCommand(1.0, 1.0), car.time_s - P.actuation_delay_s)
    drive(car, 0.05)
    assert car.state.steering_rad == pytest.approx(3.2 * 0.05)
    drive(car, 0.5)
    assert car.state.steering_rad == pytest.approx(0.34)
    # On a steady arc the car turns at v tan(delta) / L, on a circle of that radius.
    h0, x0, y0 = car.state.heading_rad, car.state.x_m, car.state.y_m
    drive(car, 0.1)
    assert car.state.heading_rad - h0 == pytest.approx(0.1 * math.tan(0.34) / 0.325, rel=1e-9)
    radius = math.hypot(0.325 / math.tan(0.34), 0.27)  # of the lidar, 0.27 m ahead of the axle
    chord = 2 * radius * math.sin(0.5 * 0.1 * math.tan(0.34) / 0.325)
    assert math.hypot(car.state.x_m - x0, car.state.y_m - y0) == pytest.approx(chord, rel=1e-5)


def test_reversing_brakes_to_rest_before_driving_off() -> None:
    car = cruising(1.2)
    car.command(DriveCommand(-0.5, 0.0), car.time_s - P.actuation_delay_s)
    drive(car, 0.1)
    assert car.state.speed_mps == pytest.approx(1.2 - 0.6)
    drive(car, 0.1 + 0.05)  # at rest after 0.2 s, then 3 m/s^2 backwards for 0.05 s
    assert car.state.speed_mps == pytest.approx(-0.15)


def lidar(model: str = "UST-10LX", noise: float = 0.0, dropout: float = 0.0,
          seed: int = 0, detection_range_m: float = 0.0) -> SimLidar:
    return SimLidar(MODELS[model], noise, dropout, np.random.default_rng(seed), detection_range_m)


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (2.0, -0.5, 0.3)])
def test_rays_hit_a_known_wall_at_the_right_range(pose: tuple[float, float, float]) -> None:
    sensor = lidar()
    world = World([[(-50.0, 1.0), (50.0, 1.0)]], [])
    ranges = sensor.true_ranges(pose, world)
    world_angle = sensor.angles_rad + pose[2]
    up = np.sin(world_angle) > 0.05
    np.testing.assert_allclose(ranges[up], (1.0 - pose[1]) / np.sin(world_angle[up]), rtol=1e-9)
    assert np.isinf(ranges[np.sin(world_angle) < 0.0]).all()  # beams pointing away miss


def test_rays_hit_a_circle_at_the_right_range() -> None:
    sensor = lidar()
    world = World([], [ObstacleSpec((3.0, 0.0), 0.2)])
    move(world, 0.0, (0.0, 0.0))
    ranges = sensor.true_ranges((0.0, 0.0, 0.0), world)
    ahead = int(np.argmin(np.abs(sensor.angles_rad)))
    assert ranges[ahead] == pytest.approx(2.8)
    # A beam at angle a meets the circle at 3 cos a - sqrt(0.04 - 9 sin^2 a).
    a = sensor.angles_rad
    grazing = np.abs(3.0 * np.sin(a)) < 0.2
    expected = 3.0 * np.cos(a[grazing]) - np.sqrt(0.04 - 9.0 * np.sin(a[grazing]) ** 2)
    np.testing.assert_allclose(ranges[grazing], expected, rtol=1e-9)
    assert np.isinf(ranges[~grazing]).all()


def brute_force(sensor: SimLidar, segs: np.ndarray) -> np.ndarray:
    """Every beam against every segment, B x S: the slow, obvious cast."""
    d = np.stack([np.cos(sensor.angles_rad), np.sin(sensor.angles_rad)], axis=1)
    a, e = segs[:, :2], segs[:, 2:] - segs[:, :2]
    den = np.outer(d[:, 0], e[:, 1]) - np.outer(d[:, 1], e[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (a[:, 0] * e[:, 1] - a[:, 1] * e[:, 0]) / den
        u = (np.outer(d[:, 1], a[:, 0]) - np.outer(d[:, 0], a[:, 1])) / den
    return np.where((t > 0) & (u >= 0) & (u <= 1), t, np.inf).min(axis=1)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_pair_enumeration_matches_a_brute_force_cast(model: str) -> None:
    sensor = lidar(model)
    rng = np.random.default_rng(5)
    for _ in range(100):
        segs = rng.uniform(-5.0, 5.0, (20, 4))
        world = World([[(s[0], s[1]), (s[2], s[3])] for s in segs], [])
        np.testing.assert_array_equal(sensor.true_ranges((0.0, 0.0, 0.0), world),
                                      brute_force(sensor, segs))


def test_scan_has_the_drivers_format_noise_dropouts_and_range_limits() -> None:
    params = MODELS["URG-04LX"]  # 5.6 m maximum output, 4 m guaranteed on white
    sensor = lidar("URG-04LX", noise=0.01, dropout=0.2, seed=3)
    world = World([[(-50.0, 1.0), (50.0, 1.0)]], [])
    truth = sensor.true_ranges((0.0, 0.0, 0.0), world)
    scans = [sensor.scan((0.0, 0.0, 0.0), world, 0.025 * k) for k in range(200)]
    first = scans[0]
    assert first.ranges_m.dtype == np.float32 and first.angles_rad.dtype == np.float64
    assert first.beams.dtype == np.uint8 and first.ranges_m.shape == (params.step_count,)
    assert first.angles_rad[0] == pytest.approx(-(384 - 44) * 2 * math.pi / 1024)
    assert [s.seq for s in scans[:3]] == [0, 1, 2] and scans[1].sensor_time_s == 0.025
    in_range = truth < 3.9
    beams = np.stack([s.beams for s in scans])
    valid = beams == Beam.RANGE
    assert valid[:, in_range].mean() == pytest.approx(0.8, abs=0.02)  # 20 % dropouts
    # Beyond the white wall's 4 m (and beyond DMAX, and where the beam misses): no echo, or
    # a dropout's error code, never a range.
    unseen = beams[:, truth > 4.1]
    assert set(np.unique(unseen).tolist()) == {Beam.NO_ECHO, Beam.ERROR}
    assert (unseen == Beam.ERROR).mean() == pytest.approx(0.2, abs=0.02)
    errors = np.stack([s.ranges_m for s in scans])[:, in_range] - truth[in_range]
    assert errors[valid[:, in_range]].std() == pytest.approx(0.01, rel=0.05)


def test_scans_are_identical_for_a_seed_and_differ_across_seeds() -> None:
    world = World([[(-5.0, 1.0), (5.0, 1.0), (5.0, -1.0)]], [])
    a, b, c = (lidar(noise=0.01, dropout=0.1, seed=s).scan((0, 0, 0.2), world, 0.0)
               for s in (7, 7, 8))
    np.testing.assert_array_equal(a.ranges_m, b.ranges_m)
    np.testing.assert_array_equal(a.valid, b.valid)
    assert not np.array_equal(a.ranges_m, c.ranges_m)


def ahead(sensor: SimLidar) -> int:
    return int(np.argmin(np.abs(sensor.angles_rad)))


def test_beams_say_no_echo_for_nothing_and_too_near_for_a_covered_window() -> None:
    sensor = lidar()
    empty = sensor.scan((0.0, 0.0, 0.0), World([], []), 0.0)
    assert (empty.beams == Beam.NO_ECHO).all()
    # A wall 10 mm ahead, inside the UST-10LX's 20 mm DMIN, across the whole front.
    covered = sensor.scan((0.0, 0.0, 0.0), World([[(0.01, -1.0), (0.01, 1.0)]], []), 0.0)
    front = np.abs(sensor.angles_rad) < math.radians(45.0)
    assert (covered.beams[front] == Beam.TOO_NEAR).all()
    assert (covered.ranges_m[covered.beams != Beam.RANGE] == 0.0).all()


@pytest.mark.parametrize("model", sorted(MODELS))
def test_scans_carry_the_models_dark_range_or_the_configured_one(model: str) -> None:
    ranges = detection_range(MODELS[model].model)
    assert ranges is not None
    world = World([], [])
    assert lidar(model).scan((0.0, 0.0, 0.0), world, 0.0).detection_range_m == ranges.dark_m
    assert lidar(model, detection_range_m=2.5).scan((0, 0, 0), world, 0.0).detection_range_m == 2.5


def test_visible_range_runs_from_the_dark_figure_to_the_white_one() -> None:
    ranges = detection_range("UST-10LX")
    assert ranges is not None
    seen = visible_range_m(ranges, np.array([0.0, 0.05, 0.1, 0.3, 0.5, 0.9, 1.0]))
    np.testing.assert_allclose(seen[[2, 5, 6]], [4.0, 10.0, 10.0])  # the datasheet; no more
    assert seen[0] == 0.0 and seen[1] < 4.0
    assert (np.diff(seen) >= 0.0).all() and 4.0 < seen[3] < seen[4] < 10.0


@pytest.mark.parametrize(("reflectance", "distance", "expected"), [
    (0.1, 3.8, Beam.RANGE), (0.1, 4.3, Beam.NO_ECHO),  # dark: 4 m on the UST-10LX
    (0.9, 9.8, Beam.RANGE), (0.9, 10.3, Beam.NO_ECHO),  # white: 10 m
])
def test_an_obstacle_is_seen_only_within_its_reflectances_range(reflectance: float,
                                                                 distance: float,
                                                                 expected: Beam) -> None:
    sensor = lidar()
    world = World([], [ObstacleSpec((distance + 0.2, 0.0), 0.2, reflectance=reflectance)])
    move(world, 0.0, (0.0, 0.0))
    assert sensor.scan((0.0, 0.0, 0.0), world, 0.0).beams[ahead(sensor)] == expected


def test_a_dark_obstacle_out_of_range_hides_the_white_wall_behind_it() -> None:
    sensor = lidar()
    world = World([[(6.0, -5.0), (6.0, 5.0)]], [ObstacleSpec((5.0, 0.0), 0.3, reflectance=0.05)])
    move(world, 0.0, (0.0, 0.0))
    beams = sensor.scan((0.0, 0.0, 0.0), world, 0.0).beams
    assert beams[ahead(sensor)] == Beam.NO_ECHO  # the obstacle takes the beam and returns nothing
    assert beams[ahead(sensor) + 40] == Beam.RANGE  # 10 degrees left the wall is seen
    dark_wall = World([[(6.0, -5.0), (6.0, 5.0)]], [], wall_reflectances=[0.1])
    assert sensor.scan((0.0, 0.0, 0.0), dark_wall, 0.0).beams[ahead(sensor)] == Beam.NO_ECHO


WALL = [[(-10.0, 1.0), (10.0, 1.0)]]


def move(world: World, time_s: float, front: tuple[float, float]) -> None:
    """Advance the world by one sample, the car's front bumper at `front`."""
    world.advance(np.array([time_s]), np.array([front]))


@pytest.mark.parametrize(("heading_deg", "expected"), [
    (0.0, 1.0 - 0.14),  # the side of the car
    (90.0, 1.0 - 0.21),  # the front bumper
    (-90.0, 1.0 - 0.34),  # the rear bumper
    (45.0, 1.0 - (0.21 + 0.14) * math.sqrt(0.5)),  # the front-left corner
])
def test_footprint_clearance_to_a_known_wall(heading_deg: float, expected: float) -> None:
    world = World(WALL, [])
    pose = (0.0, 0.0, math.radians(heading_deg))
    assert world.clearance_m(pose, X_SPAN, HALF_W) == pytest.approx(expected)


def test_footprint_clearance_is_zero_when_a_wall_crosses_the_car() -> None:
    world = World([[(0.0, -1.0), (0.0, 1.0)]], [])  # straight through the lidar
    assert world.clearance_m((0.0, 0.0, 0.0), X_SPAN, HALF_W) == 0.0
    world = World([[(0.0, 0.5), (0.3, -0.5)]], [])  # across a corner, both ends outside
    assert world.clearance_m((0.0, 0.0, 0.0), X_SPAN, HALF_W) == 0.0


def test_footprint_clearance_to_circles_ahead_and_at_a_corner() -> None:
    world = World([], [ObstacleSpec((1.0, 0.0), 0.2), ObstacleSpec((0.21 + 0.3, 0.14 + 0.4), 0.1)])
    move(world, 0.0, (0.0, 0.0))
    assert world.clearance_m((0.0, 0.0, 0.0), X_SPAN, HALF_W) == pytest.approx(0.4)  # corner
    world = World([], [ObstacleSpec((1.0, 0.0), 0.2)])
    move(world, 0.0, (0.0, 0.0))
    assert world.clearance_m((0.0, 0.0, 0.0), X_SPAN, HALF_W) == pytest.approx(1.0 - 0.21 - 0.2)


def test_followed_wall_distance_counts_only_the_followed_side() -> None:
    world = World([[(-10.0, 0.6), (10.0, 0.6)], [(-10.0, -2.0), (10.0, -2.0)]], [])
    assert world.wall_distance_m((0.0, 0.0, 0.0), +1.0) == pytest.approx(0.6)
    assert world.wall_distance_m((0.0, 0.0, 0.0), -1.0) == pytest.approx(2.0)
    # A wall ahead that crosses the centre line counts only from where it enters the side.
    world = World([[(1.0, -5.0), (1.0, 5.0)]], [])
    assert world.wall_distance_m((0.0, 0.0, 0.0), +1.0) == pytest.approx(1.0)
    world = World([[(1.0, -5.0), (1.0, -0.5)]], [])  # entirely on the right
    assert world.wall_distance_m((0.0, 0.0, 0.0), +1.0) == math.inf


def test_obstacle_appears_when_the_front_comes_within_its_distance() -> None:
    world = World([], [ObstacleSpec((5.0, 0.0), 0.2, appear_within_m=1.0)])
    move(world, 0.0, (3.0, 0.0))
    assert not world.present[0]  # 1.8 m from its edge
    assert np.isinf(lidar().true_ranges((2.8, 0.0, 0.0), world)).all()  # absent: not seen
    _, present = world.advance(np.array([0.1, 0.2, 0.3]), np.array([[3.5, 0.0], [3.85, 0.0],
                                                                   [3.0, 0.0]]))
    assert present[:, 0].tolist() == [False, True, True]  # in at 0.95 m, and it stays
    assert np.isfinite(lidar().true_ranges((2.8, 0.0, 0.0), world)).any()


def test_obstacle_walks_its_path_at_its_speed_then_stands() -> None:
    spec = ObstacleSpec((6.0, 0.0), 0.2, appear_within_m=2.0, path=((6.0, 1.0), (6.0, 0.0)),
                        speed_mps=1.25)
    world = World([], [spec])
    move(world, 0.0, (0.0, 0.0))
    times = np.array([1.0, 1.4, 5.0])  # appears at t = 1 s at the path's start
    centers, _ = world.advance(times, np.array([[4.0, 0.0]] * 3))
    np.testing.assert_allclose(centers[:, 0], [[6.0, 1.0], [6.0, 0.5], [6.0, 0.0]])
    np.testing.assert_allclose(world.centers[0], [6.0, 0.0])


def test_batched_clearance_with_its_broad_phase_matches_pose_by_pose_exact_distances() -> None:
    rng = np.random.default_rng(11)
    segs = rng.uniform(-3.0, 3.0, (60, 4))
    poses = np.column_stack([rng.uniform(-0.3, 0.3, 25), rng.uniform(-0.3, 0.3, 25),
                             rng.uniform(-math.pi, math.pi, 25)])
    world = World([[(s[0], s[1]), (s[2], s[3])] for s in segs], [])
    batched = footprint_clearance(poses, X_SPAN, HALF_W, world.segments, np.empty((25, 0, 2)),
                                  world.radii, np.empty((25, 0), dtype=bool))
    one_by_one = [world.clearance_m(tuple(p), X_SPAN, HALF_W) for p in poses]
    np.testing.assert_allclose(batched, one_by_one)
    # ... and both are the least of the exact distances to every single segment.
    for pose, clearance in zip(poses, batched):
        each = [World([[(s[0], s[1]), (s[2], s[3])]], []).clearance_m(tuple(pose), X_SPAN, HALF_W)
                for s in segs]
        assert clearance == pytest.approx(min(each))


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_followed_wall_distance_matches_densely_sampled_walls(side: float) -> None:
    rng = np.random.default_rng(side > 0)
    for _ in range(20):
        segs = rng.uniform(-3.0, 3.0, (8, 4))
        pose = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi))
        world = World([[(s[0], s[1]), (s[2], s[3])] for s in segs], [])
        t = np.linspace(0.0, 1.0, 20001)[:, None, None]
        points = (segs[None, :, :2] + t * (segs[None, :, 2:] - segs[None, :, :2])).reshape(-1, 2)
        rel = points - pose[:2]
        lateral = side * (rel[:, 1] * math.cos(pose[2]) - rel[:, 0] * math.sin(pose[2]))
        expected = np.hypot(*rel[lateral >= 0.0].T).min() if (lateral >= 0).any() else math.inf
        assert world.wall_distance_m(pose, side) == pytest.approx(expected, abs=1e-3)
