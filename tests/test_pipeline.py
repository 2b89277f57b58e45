"""The whole step, open loop and in a small closed loop like the seed's experiments.

The closed loop here is a plain kinematic bicycle (the seed-notes' model: first-order speed
with +3 / -6 m/s^2 limits, steering at 3.2 rad/s, one scan of actuation delay) and an analytic
ray cast: enough to show each preset's behaviour on the seed's own scenarios, not a substitute
for the simulator's figures.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pytest
from synthetic_scans import Circle, Segment, beam_angles, cast, make_scan, wall, world_scan

from drivers.types import Telemetry
from racecar.config import parse_config
from racecar.control.command import DriveCommand, StopReason
from racecar.control.pipeline import Pipeline
from racecar.sim.runner import run_scenario
from racecar.sim.scenario import parse_scenario
from racecar.sim.suite import run_job, suite_jobs

DT = 0.025  # one scan at 40 Hz


def pipeline(preset: str, **sections: dict) -> Pipeline:
    return Pipeline(parse_config({"preset": preset, **sections}))


# -- open loop -----------------------------------------------------------------------------------


@pytest.mark.parametrize("preset", ["seed", "best"])
def test_straight_mode_drives_at_constant_speed_with_zero_steering(preset):
    p = pipeline(preset, drive={"mode": "straight", "speed_mps": 1.5})
    cmd = p.step(world_scan([wall(0.5, 0.1), ((6.0, -5.0), (6.0, 5.0))]), None, 0.0)
    assert cmd == DriveCommand(1.5, 0.0)
    assert p.wall is None and p.verdict.reason is StopReason.NONE


@pytest.mark.parametrize("preset", ["seed", "best"])
def test_wall_following_reports_its_wall_and_verdict(preset):
    p = pipeline(preset)
    corridor = [wall(0.8, 0.0), wall(2.0, 0.0, left=False), ((20.0, -5.0), (20.0, 5.0))]
    cmd = p.step(world_scan(corridor), None, 0.0)
    assert cmd.speed_mps > 0 and cmd.steering_rad > 0  # too far from the left wall: steer left
    assert p.wall is not None and p.wall.distance_m == pytest.approx(0.8, abs=1e-5)
    assert p.desired.steering_rad == pytest.approx(cmd.steering_rad)
    assert p.verdict.stopping_distance_m > 0


def test_a_callers_speed_limit_caps_the_desired_speed():
    p = pipeline("best", drive={"mode": "straight", "speed_mps": 2.0})
    corridor = [wall(0.5, 0.0), wall(0.5, 0.0, left=False), ((20.0, -5.0), (20.0, 5.0))]
    assert p.step(world_scan(corridor), None, 0.0, speed_limit_mps=0.5) == DriveCommand(0.5, 0.0)
    assert p.desired == DriveCommand(0.5, 0.0)
    assert p.step(world_scan(corridor), None, 0.025, speed_limit_mps=3.0) == DriveCommand(2.0, 0.0)


@pytest.mark.parametrize("preset", ["seed", "best"])
def test_the_pipeline_is_deterministic(preset):
    rng = np.random.default_rng(7)
    angles = beam_angles()
    scans = [make_scan(angles, cast(angles, [wall(0.5 + 0.2 * rng.random(), 0.1 * rng.random())])
                       + rng.normal(0.0, 0.01, angles.size), i * DT, i) for i in range(40)]
    runs = []
    for _ in range(2):
        p = pipeline(preset)
        runs.append([p.step(scan, None, scan.host_time_s) for scan in scans])
    assert runs[0] == runs[1]


# -- closed loop ---------------------------------------------------------------------------------


@dataclass
class Car:
    """Rear-axle pose and speed of a kinematic bicycle, with the lidar 0.27 m ahead."""

    x: float
    y: float
    heading: float
    speed: float = 0.0
    steering: float = 0.0
    pending: list[DriveCommand] = field(default_factory=list)

    @property
    def lidar(self) -> tuple[float, float]:
        return (self.x + 0.27 * math.cos(self.heading), self.y + 0.27 * math.sin(self.heading))

    def local(self, segments: list[Segment], circles: list[Circle]) -> tuple[list, list]:
        """The world in the lidar's frame."""
        lx, ly = self.lidar
        c, s = math.cos(self.heading), math.sin(self.heading)

        def to_lidar(px: float, py: float) -> tuple[float, float]:
            return ((px - lx) * c + (py - ly) * s, -(px - lx) * s + (py - ly) * c)

        return ([(to_lidar(*a), to_lidar(*b)) for a, b in segments],
                [(to_lidar(*centre), radius) for centre, radius in circles])

    def corners(self) -> list[tuple[float, float]]:
        """The car's rectangle (bumper 0.21 m ahead of the lidar, 0.34 m behind, 0.14 m wide)."""
        lx, ly = self.lidar
        c, s = math.cos(self.heading), math.sin(self.heading)
        return [(lx + fx * c - fy * s, ly + fx * s + fy * c)
                for fx in (0.21, -0.34) for fy in (0.14, -0.14)]

    def advance(self, command: DriveCommand) -> None:
        self.pending.append(command)
        if len(self.pending) < 2:  # one scan of actuation delay
            return
        cmd = self.pending.pop(0)
        accel = -6.0 if cmd.brake else min(max((cmd.speed_mps - self.speed) / 0.1, -6.0), 3.0)
        self.speed += accel * DT
        if cmd.brake:  # braking never reverses the motor (protocols §2.7)
            self.speed = max(self.speed, 0.0)
        step = min(max(cmd.steering_rad - self.steering, -3.2 * DT), 3.2 * DT)
        self.steering += step
        self.heading += self.speed * math.tan(self.steering) / 0.325 * DT
        self.x += self.speed * math.cos(self.heading) * DT
        self.y += self.speed * math.sin(self.heading) * DT


def telemetry_of(car: Car, time_s: float) -> Telemetry:
    return Telemetry(erpm=4614.0 * car.speed, duty=0.0, input_voltage_v=11.1,
                     motor_current_a=0.0, input_current_a=0.0, fet_temp_c=30.0,
                     motor_temp_c=30.0, fault_code=0, tachometer=0, tachometer_abs=0,
                     host_time_s=time_s)


World = Callable[[Car], tuple[list[Segment], list[Circle]]]


def run(p: Pipeline, car: Car, world: World, seconds: float, noise_m: float = 0.01):
    """Step `car` once per scan, yielding each command; the noise is seeded, so runs repeat."""
    rng = np.random.default_rng(3)
    angles = beam_angles()
    for i in range(int(seconds / DT)):
        t = i * DT
        ranges = cast(angles, *car.local(*world(car)))
        scan = make_scan(angles, ranges + rng.normal(0.0, noise_m, angles.size), t, i)
        cmd = p.step(scan, telemetry_of(car, t), t)
        car.advance(cmd)
        yield cmd


def fixed(segments: list[Segment]) -> World:
    return lambda car: (segments, [])


def follow_score(preset: str, speed: float, side: str) -> tuple[float, float, int]:
    """Table I's side runs: 45 degrees toward a straight wall (y = 0), starting 1 m from it.

    Returns the report's score 1 / (1 + 0.5 mean |error|) over 12 m of travel, the nearest
    approach of the lidar to the wall and the number of gate stops.
    """
    sign = 1.0 if side == "left" else -1.0  # the car is on the wall's right for a left wall
    p = pipeline(preset, drive={"speed_mps": speed, "side": side})
    car = Car(x=0.0, y=-sign, heading=sign * math.radians(45.0))
    world = fixed([((-5.0, 0.0), (60.0, 0.0)), ((-5.0, -4.0 * sign), (60.0, -4.0 * sign)),
                   ((70.0, -10.0), (70.0, 10.0))])
    errors, nearest, stops = [], math.inf, 0
    for cmd in run(p, car, world, 12.0 / speed):
        distance = -sign * car.lidar[1]
        errors.append(abs(distance - 0.5))
        nearest = min(nearest, distance)
        stops += cmd.speed_mps == 0.0
    return 1.0 / (1.0 + 0.5 * float(np.mean(errors))), nearest, stops


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("speed", [0.5, 1.5])
def test_best_follows_a_wall_from_a_45_degree_start_better_than_the_seed(speed, side):
    best, best_nearest, best_stops = follow_score("best", speed, side)
    seed, _, _ = follow_score("seed", speed, side)
    assert best_stops == 0
    assert best_nearest > 0.45  # no overshoot toward the wall
    assert best > seed
    assert best > 0.97


def corner_run(preset: str, speed: float, concave: bool) -> tuple[float, float, int]:
    """Table I's corners: a left wall (y = 0) that meets a wall ahead at x = 10 (concave: the
    car must turn right) or turns away left there (convex), in a 3 m corridor.

    Returns the score over 16 m of travel, the nearest approach of the lidar to the wall and
    the number of gate stops.
    """
    if concave:
        world = fixed([((-5.0, 0.0), (10.0, 0.0)), ((10.0, 0.0), (10.0, -20.0)),
                       ((-5.0, -3.0), (7.0, -3.0)), ((7.0, -3.0), (7.0, -20.0))])
    else:
        world = fixed([((-5.0, 0.0), (10.0, 0.0)), ((10.0, 0.0), (10.0, 20.0)),
                       ((-5.0, -3.0), (13.0, -3.0)), ((13.0, -3.0), (13.0, 20.0))])

    def to_wall(car: Car) -> float:
        x, y = car.lidar
        if concave:
            return min(-y, 10.0 - x)
        return -y if x <= 10.0 else x - 10.0 if y >= 0.0 else math.hypot(x - 10.0, y)

    p = pipeline(preset, drive={"speed_mps": speed})
    errors, nearest, stops = [], math.inf, 0
    car = Car(x=-0.27, y=-0.5, heading=0.0)
    for cmd in run(p, car, world, 16.0 / speed):
        errors.append(abs(to_wall(car) - 0.5))
        nearest = min(nearest, to_wall(car))
        stops += cmd.speed_mps == 0.0
    return 1.0 / (1.0 + 0.5 * float(np.mean(errors))), nearest, stops


@pytest.mark.parametrize("concave", [True, False], ids=["concave", "convex"])
@pytest.mark.parametrize("speed", [0.5, 1.5])
def test_best_turns_both_corners_without_a_stop(speed, concave):
    score, nearest, stops = corner_run("best", speed, concave)
    assert stops == 0 and nearest > 0.25 and score > 0.96


def test_the_seed_stops_for_good_at_a_concave_corner():
    # Its corner is seen only 1 m ahead, too late for the 1.2 m turning radius: the front cone
    # stops it short of the corner, and with the command's speed in the inequality nothing
    # ever releases it.
    p = pipeline("seed", drive={"speed_mps": 1.5})
    world = fixed([((-5.0, 0.0), (10.0, 0.0)), ((10.0, 0.0), (10.0, -20.0)),
                   ((-5.0, -3.0), (7.0, -3.0)), ((7.0, -3.0), (7.0, -20.0))])
    stopped = [cmd.reason == StopReason.FRONT
               for cmd in run(p, Car(x=-0.27, y=-0.5, heading=0.0), world, 12.0)]
    first = stopped.index(True)
    assert all(stopped[first:]) and len(stopped) - first > 200


def approach(preset: str, speed: float, angle_deg: float) -> tuple[float, float]:
    """Table II: straight at a wall (x = 3.5 m) from 3.5 m, at `angle_deg` off perpendicular.

    Returns the least clearance of the car's rectangle to the wall, and the final speed.
    """
    p = pipeline(preset, drive={"mode": "straight", "speed_mps": speed})
    car = Car(x=-0.27, y=0.0, heading=math.radians(angle_deg))
    clearance = math.inf
    seconds = 3.0 + 1.2 * 3.5 / math.cos(math.radians(angle_deg)) / speed
    for _ in run(p, car, fixed([((3.5, -40.0), (3.5, 40.0))]), seconds, noise_m=0.0):
        clearance = min(clearance, min(3.5 - x for x, _ in car.corners()))
    return clearance, car.speed


@pytest.mark.parametrize("speed", [0.5, 1.0, 1.5, 2.5, 3.5, 4.0])
def test_head_on_the_best_gate_stops_before_the_wall_and_the_seed_does_not_at_speed(speed):
    best, best_final = approach("best", speed, 0.0)
    seed, _ = approach("seed", speed, 0.0)
    assert best > 0.0 and best_final == 0.0
    if speed >= 3.5:
        assert seed < 0.0  # the flat 0.85 m above 1.5 m/s is not physics


@pytest.mark.parametrize("angle", [-80.0, -45.0, 45.0, 80.0])
@pytest.mark.parametrize("speed", [1.0, 2.5, 4.0])
def test_at_an_angle_no_corner_of_the_car_reaches_the_wall(speed, angle):
    clearance, final = approach("best", speed, angle)
    assert clearance > 0.0 and final == 0.0


@pytest.mark.parametrize("speed,distance", [
    (0.5, 1.0), (1.0, 1.0), (1.5, 1.0), (2.5, 1.0), (3.5, 1.5)])
def test_a_person_stepping_in_is_missed_wherever_braking_can_stop(speed, distance):
    """Table III: at constant speed, a person (0.15 m radius) appears `distance` ahead.

    The cases are those where the seed-notes' physics floor (25 + 30 ms, 6 m/s^2) is under
    `distance`; below it no controller can stop by braking.
    """
    p = pipeline("best", drive={"mode": "straight", "speed_mps": speed})
    car = Car(x=-12.0, y=0.0, heading=0.0)
    person: list[Circle] = []

    def world(car: Car) -> tuple[list[Segment], list[Circle]]:
        bumper = car.lidar[0] + 0.21
        if not person and car.speed >= speed - 0.01 and bumper >= 0.0:
            person.append(((bumper + distance + 0.15, 0.0), 0.15))
        return [((-20.0, 2.0), (40.0, 2.0)), ((-20.0, -2.0), (40.0, -2.0))], person

    clearance = math.inf
    for _ in run(p, car, world, 12.0 / speed + 3.0, noise_m=0.0):
        if person:
            (px, _), radius = person[0]
            clearance = min(clearance, px - radius - (car.lidar[0] + 0.21))
    assert person and clearance > 0.0 and car.speed == 0.0


# -- the simulator's own runs of the seed's experiments, for best ---------------------------------


def suite_run(name: str):
    """One row of `racecar sim --suite seed` for best (first trial), as the suite runs it."""
    (job,) = [j for j in suite_jobs(1) if j.preset == "best" and j.scenario["name"] == name]
    return run_job(job, {}).result


def test_best_drives_round_the_convex_corner_at_a_quarter_metre_without_a_stop():
    # Table I's convex corner (0.25 m desired): at full lock the inner side swept over the
    # corner, the gate stopped the car 5 m in and never released it (score 0.9855 of a parked
    # car). With the turn capped it drives on to the end and never stops (17 m for the PID in
    # the run's 34 s; 16.2 m for the state law, whose car heads back at the wall after the
    # corner more steeply and is slowed there by the speed adaptation: 0.475 m/s on average).
    r = suite_run("Left Convex Slow")
    assert r.safety_stops == 0 and not r.collided
    assert r.travel_m > 16.0
    assert r.min_clearance_m > 0.05
    assert r.score > 0.96


def test_best_turns_the_concave_corner_without_a_stop_and_scores_the_target():
    r = suite_run("Left Concave Slow")
    assert r.safety_stops == 0 and r.travel_m > 16.0
    assert r.score >= 0.98


def test_best_follows_a_narrow_hall_without_a_false_stop():
    # The safety sweep's case 18 (of 2000): a 2.5 m hall, the right wall followed at 0.91 m at
    # 3.3 m/s. The whole front third's median (both walls) read as a corner, the fit mixed the
    # two walls, the car turned ~80 degrees away and the gate stopped it at 1.93 s. With the
    # corner tested within corner_cone_deg of the heading it drives the hall with no stop.
    table = {
        "name": "sweep 18: wall_follow right", "duration_s": 9.131, "lidar": "UST-10LX",
        "seed": 477829856, "sim": {"range_noise_m": 0.0289, "dropout_fraction": 0.027},
        "drive": {"mode": "wall_follow", "side": "right", "speed_mps": 3.2708,
                  "desired_distance_m": 0.9098},
        "car": {"pose": [0.0, 0.0, -3.398]},
        "walls": [{"points": [[-2.0, -1.0142], [39.87, -0.5678]]},
                  {"points": [[-2.0, 1.5081], [39.87, 1.9545]]}],
    }
    r = run_scenario(parse_scenario(table), {"preset": "best"})
    assert r.safety_stops == 0 and not r.collided
    assert r.travel_m > 25.0
    assert r.mean_abs_error_m < 0.1


@pytest.mark.parametrize("name", ["wall 4 m/s +0 deg", "wall 3.5 m/s +0 deg",
                                  "wall 0.5 m/s +80 deg", "wall 0.5 m/s +0 deg",
                                  "wall 1 m/s -80 deg"])
def test_best_stops_at_least_a_tenth_and_at_most_half_a_metre_from_the_wall(name):
    # Table II's targets. At 4 m/s head-on the gate assumed the commanded 4 m/s while the car,
    # still accelerating, made ~2.9: it stopped 1.04 m short. With 0.04 m cushions it ended
    # 0.056 m off the wall at 80 degrees and 0.076 m head-on at 0.5 m/s.
    r = suite_run(name)
    assert not r.collided and r.stopped and r.safety_stops == 1
    assert 0.10 <= r.min_clearance_m and r.end_distance_m <= 0.5
