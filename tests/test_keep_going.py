"""Keep going: the follower's wish shaped into an arc the car can drive (the dynamic window),
and a stop that does not go away recovered from (creep, back up and turn, or `stuck`).

Each scenario is a place where the car used to park itself for good: a wall that steps into
its path, the tip of a thin wall it follows round, a passage that narrows to nothing, a
pocket too small to turn in. The action: follow the wall with the `best` preset, in
lock-step. The outcome measured: no collision, and the car drives on (it is moving at the end
of the run, and it got past the place), or, where nothing is left to do, a stop that says why.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from synthetic_scans import world_scan

from racecar.config import Config, parse_config
from racecar.control.arcs import arc_clearance_m
from racecar.control.command import DriveCommand, StopReason
from racecar.control.footprints import gate_footprint
from racecar.control.gate import Gate
from racecar.control.geometry import ScanPoints, swept_mask
from racecar.control.odometry import Odometry
from racecar.control.pipeline import Pipeline
from racecar.control.recovery import Phase
from racecar.control.window import Window
from racecar.sim.runner import LockStep, RunResult
from racecar.sim.scenario import parse_scenario
from racecar.sweep.progress import draw_progress_case
from racecar.sweep.progress_judge import run_progress_case
from racecar.sweep.runner import config_table

REPO = Path(__file__).resolve().parent.parent
BASE = tomllib.loads((REPO / "config.toml").read_text())
STEERING = (-0.2634, 0.3135)


@dataclass
class Drive:
    """A lock-step run, with what the recovery did on the way."""

    result: RunResult
    phases: list[str] = field(default_factory=list)  # each phase entered, in order
    reasons: set[str] = field(default_factory=set)  # every stop reason the gate gave
    last_moving_s: float = 0.0

    @property
    def drove_to_the_end(self) -> bool:
        return self.last_moving_s >= self.result.sim_time_s - 0.5


def drive(walls: list[list[list[float]]], pose: list[float], side: str, speed_mps: float,
          distance_m: float, duration_s: float, preset: str = "best",
          **extra: Any) -> Drive:
    table = {"name": "keep going", "duration_s": duration_s, "lidar": "UST-10LX", "seed": 3,
             "preset": preset,
             "drive": {"mode": "wall_follow", "side": side, "speed_mps": speed_mps,
                       "desired_distance_m": distance_m},
             "car": {"pose": pose}, "walls": [{"points": w} for w in walls], **extra}
    scenario = parse_scenario(table)
    run = LockStep(scenario, scenario.config(BASE))
    pipeline, out = run.pipeline, Drive(result=None)  # type: ignore[arg-type]
    step = pipeline.step

    def watched(scan, telemetry, now_s, *args, **kwargs):
        command = step(scan, telemetry, now_s, *args, **kwargs)
        if pipeline.recovery is not None:
            phase = pipeline.recovery.phase.value
            if not out.phases or out.phases[-1] != phase:
                out.phases.append(phase)
        if command.brake and command.reason is not None:
            out.reasons.add(str(getattr(command.reason, "value", command.reason)))
        if abs(run.vehicle.state.speed_mps) > 0.05:
            out.last_moving_s = now_s
        return command

    pipeline.step = watched  # type: ignore[method-assign]
    out.result = run.run()
    return out


# --- the window -----------------------------------------------------------------------------


def test_an_arcs_clearance_is_where_its_swept_footprint_first_meets_a_point():
    """Scenario: 300 random clouds of points and arcs. Outcome: the clearance the window
    computes for an arc is the distance at which the gate's swept-footprint test first
    finds a point (to 1 cm), and infinity where it finds none within the limit."""
    rng = np.random.default_rng(7)
    box = gate_footprint(Config())
    arcs = np.linspace(*STEERING, 9)
    for _ in range(300):
        x, y = rng.uniform(-1.0, 3.0, 12), rng.uniform(-2.0, 2.0, 12)
        clear = arc_clearance_m(x, y, box, arcs, 2.5)
        for steering, c in zip(arcs, clear):
            if c >= 2.5:
                assert not swept_mask(x, y, box, steering, 2.49).any()
                continue
            if c > 0.01:  # (0: a point inside the box already)
                assert not swept_mask(x, y, box, steering, c - 0.01).any()
            assert swept_mask(x, y, box, steering, c + 0.01).any()


def test_a_mode_change_alone_never_moves_the_steering_faster_than_the_servo():
    """Scenario: the follower's wish jumps from -0.16 rad to full lock the other way within
    one scan (its corner state switching off, as in the issue's dynamic simulator). Outcome:
    the window's steering moves at most the servo's slew per scan until it gets there."""
    config = parse_config({"preset": "best"})
    window = Window(config, STEERING)
    points = ScanPoints()
    points.update(world_scan([((-5.0, 3.0), (30.0, 3.0)), ((-5.0, -3.0), (30.0, -3.0))]))
    period = 0.025
    step_max = config.safety.steering_rate_radps * period
    steering = [window.shape(DriveCommand(1.0, -0.16), points, 0.0).steering_rad]
    for n in range(1, 30):
        steering.append(window.shape(DriveCommand(1.0, 0.3135), points, n * period).steering_rad)
    moves = np.abs(np.diff(steering))
    assert moves.max() <= step_max + 1e-9
    assert steering[-1] == pytest.approx(0.3135)


def test_the_speed_is_for_the_arc_the_window_hands_on_not_the_wishs():
    """Scenario: at 3 m/s, the wish is full lock left in an open hall; then the same wish in a
    3 m wide lane with a wall 1.2 m ahead across its left half (a follower of the right wall
    taking a bend's outer wall for an inside corner, as on Montreal). Outcome: where the window
    hands on a gentler arc, the speed is that arc's turn limit, not full lock's 1.73 m/s;
    where the wish's own full lock passes, its turn limit holds: sqrt(3 x 0.325 / tan 0.3135)."""
    config = parse_config({"preset": "best"})
    full_lock = math.sqrt(config.speed.max_lateral_accel_mps2 * config.car.wheelbase_m
                          / math.tan(STEERING[1]))
    hall = ScanPoints()
    hall.update(world_scan([((-5.0, 5.0), (30.0, 5.0)), ((-5.0, -5.0), (30.0, -5.0))]))
    passed = Window(config, STEERING).shape(DriveCommand(3.0, STEERING[1]), hall, 0.0)
    assert passed.steering_rad == pytest.approx(STEERING[1])
    assert passed.speed_mps == pytest.approx(full_lock)
    blocked = ScanPoints()
    lane = [((-5.0, 1.5), (30.0, 1.5)), ((-5.0, -1.5), (30.0, -1.5))]
    blocked.update(world_scan(lane + [((1.2, 0.2), (1.2, 1.5))]))
    shaped = Window(config, STEERING).shape(DriveCommand(3.0, STEERING[1]), blocked, 0.0)
    assert shaped.steering_rad < 0.5 * STEERING[1]
    turn = math.sqrt(config.speed.max_lateral_accel_mps2 * config.car.wheelbase_m
                     / max(abs(math.tan(shaped.steering_rad)), 1e-9))
    assert shaped.speed_mps <= turn + 1e-9
    assert shaped.speed_mps > full_lock


def test_a_car_speeding_up_toward_a_wall_asks_only_for_what_the_arcs_clearance_allows():
    """Scenario: the follower wishes 3 m/s straight on (with the window on, it leaves the free
    way ahead to the window); the car is at 0.2 m/s, a wall across the path 1.5 m ahead.
    Outcome: the wish's arc is clear for what 0.2 m/s needs, but the window hands on only the
    speed whose horizon fits in the arc's clearance; with the wall 6 m ahead, all of 3 m/s."""
    config = parse_config({"preset": "best"})
    window = Window(config, STEERING)
    lane = [((-5.0, 1.5), (30.0, 1.5)), ((-5.0, -1.5), (30.0, -1.5))]
    for ahead_m, expected in ((1.5, None), (6.0, 3.0)):
        points = ScanPoints()
        points.update(world_scan(lane + [((ahead_m, -1.5), (ahead_m, 1.5))]))
        shaped = Window(config, STEERING).shape(DriveCommand(3.0, 0.0), points, 0.0, 0.2)
        clear = arc_clearance_m(points.x, points.y, window.box, np.array([0.0]), 3.0)[0]
        assert shaped.steering_rad == 0.0
        assert shaped.speed_mps == pytest.approx(expected or float(window.speeds_for(clear)))
    assert 0.3 < float(window.speeds_for(1.5 - 0.21 - 0.13)) < 3.0  # the first one's: slower


def test_the_seed_has_neither_the_window_nor_the_recovery():
    pipeline = Pipeline(parse_config({"preset": "seed"}))
    assert pipeline.recovery is None
    assert not parse_config({"preset": "seed"}).window.enabled


def test_the_odometry_turns_the_wheels_no_faster_than_the_servo():
    """Scenario: backing up at 0.4 m/s, the steering command flips from full lock right to
    full lock left (a many-point turn's next leg), steps 25 ms apart for 0.5 s. Outcome: the
    odometry's heading is the servo's (slewing at 3.2 rad/s), to 1 mrad, where taking the
    wheels to be at the command at once is off by more than 0.05 rad."""
    wheelbase, rate, speed = 0.325, 3.2, -0.4
    t = np.linspace(0.0, 0.5, 50001)
    wheels = np.minimum(STEERING[0] + rate * t, STEERING[1])
    heading = float(np.sum(speed * np.tan(wheels[:-1]) / wheelbase * np.diff(t)))
    slewed, instant = Odometry(wheelbase, 0.27, rate), Odometry(wheelbase, 0.27)
    for odometry in (slewed, instant):
        odometry.update(0.0, speed, STEERING[0])
        for n in range(1, 21):
            odometry.update(n * 0.025, speed, STEERING[1])
    assert slewed.pose[2] == pytest.approx(heading, abs=1e-3)
    assert abs(instant.pose[2] - heading) > 0.05


# --- backing up through the gate -------------------------------------------------------------


def points_of(segments) -> ScanPoints:
    points = ScanPoints()
    points.update(world_scan(segments))
    return points


def test_the_gate_judges_a_backward_command_on_what_is_behind_the_car():
    """Scenario: the car in an open hall, asked to back up at 0.4 m/s. Outcome: with nothing
    remembered behind it, the command passes; with a wall remembered 0.45 m behind the lidar
    (the cushioned rear is 0.43 m behind it, and it stops within 4 cm), the gate stops it with
    reason `rear`; the seed's cones look forward only and judge nothing backward."""
    config = parse_config({"preset": "best"})
    open_hall = points_of([((-5.0, 3.0), (30.0, 3.0)), ((-5.0, -3.0), (30.0, -3.0))])
    back = DriveCommand(-0.4, 0.0)
    assert Gate(config, STEERING).check(back, open_hall, None, 0.0) == back
    wall_behind = (np.full(41, -0.45), np.linspace(-1.0, 1.0, 41))
    stop = Gate(config, STEERING).check(back, open_hall, None, 0.0, wall_behind)
    assert stop.brake and stop.reason == StopReason.REAR
    seed = Gate(parse_config({"preset": "seed"}), STEERING)
    assert seed.check(back, open_hall, None, 0.0, wall_behind) == back


def test_teleop_backing_up_with_its_nose_swinging_into_a_post_is_stopped():
    """Scenario: a person's teleop command backs the car up at 1 m/s steered left, with a post
    beside its front right bumper. Backing with the wheels turned swings the nose the other
    way, by about 9 cm over the stopping distance. Outcome: the gate stops it (`rear`); the
    same command with the post gone passes, and backing straight past the post passes."""
    hall = [((-5.0, 3.0), (30.0, 3.0)), ((-5.0, -3.0), (30.0, -3.0))]
    post = [((0.2, -0.29), 0.04)]
    back = DriveCommand(-1.0, 0.3)
    command = Pipeline(parse_config({"preset": "best"})).step(world_scan(hall, post), None,
                                                              0.0, desired=back)
    assert command.brake and command.reason == StopReason.REAR
    assert Pipeline(parse_config({"preset": "best"})).step(world_scan(hall), None, 0.0,
                                                             desired=back) == back
    straight = DriveCommand(-1.0, 0.0)
    assert Pipeline(parse_config({"preset": "best"})).step(world_scan(hall, post), None, 0.0,
                                                             desired=straight) == straight


def test_a_car_boxed_in_stops_stuck_says_why_and_drives_when_the_way_opens():
    """Scenario: the car at rest, boxed in: a wall 0.27 m ahead of the lidar (6 cm from the
    bumper, inside the gate's cushion) and the sides 0.3 m away, having driven nowhere (no
    ground behind it is known). Action: follow the right wall for 3 s, then the wall ahead is
    taken away. Outcome: after `wait_s` the recovery finds no arc forward and no room behind:
    a braking stop whose reason starts `stuck`, saying why; once the way has been open for
    `wait_s`, the car drives again."""
    config = parse_config({"preset": "best", "drive": {"side": "right", "speed_mps": 1.0,
                                                       "desired_distance_m": 0.3}})
    pipeline = Pipeline(config)
    sides = [((-3.0, 0.3), (3.0, 0.3)), ((-3.0, -0.3), (3.0, -0.3))]
    boxed = sides + [((0.27, -1.0), (0.27, 1.0))]
    period = 0.025
    commands = [pipeline.step(world_scan(boxed, time_s=n * period), None, n * period)
                for n in range(120)]
    last = commands[-1]
    assert last.brake and str(last.reason).startswith("stuck: ")
    assert pipeline.recovery is not None and pipeline.recovery.phase is Phase.STUCK
    assert all(c.speed_mps >= 0.0 for c in commands)  # it never backed onto unknown ground
    opened = [((-3.0, 0.3), (30.0, 0.3)), ((-3.0, -0.3), (30.0, -0.3))]
    after = [pipeline.step(world_scan(opened, time_s=(120 + n) * period), None,
                           (120 + n) * period) for n in range(80)]
    assert after[-1].speed_mps > 0.0 and not after[-1].brake


# --- the places the car used to park ----------------------------------------------------------


class NothingBehind:
    """What the car remembers behind it, for the recovery: nothing there, all ground known."""

    def behind(self) -> tuple[np.ndarray, np.ndarray]:
        return np.empty(0), np.empty(0)

    def known_free(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.ones(np.shape(x), dtype=bool)


def test_a_car_boxed_in_by_the_windows_margin_alone_takes_a_leg_forwards():
    """Scenario: the car has driven nothing (so it may not back up), a wall along its right
    side 0.25 m from the lidar: inside the window's noise margin (0.26 m), outside the gate's
    cushions (0.23 m), the gate holding the car. Action: the recovery, once the hold has
    lasted `wait_s`. Outcome: a leg forwards at creep speed, turning away from the wall,
    where it used to end `stuck: blocked ahead and behind` (the progress family's pocket runs:
    a leg backwards, judged with the gate's box, had ended with a wall in that margin)."""
    config = parse_config({"preset": "best"})
    pipeline = Pipeline(config)
    recovery = pipeline.recovery
    assert recovery is not None
    points = ScanPoints()
    points.update(world_scan([((-0.3, -0.25), (6.0, -0.25))]))
    odometry = Odometry(config.car.wheelbase_m, config.car.rear_axle_m)
    wish = DriveCommand(1.0, 0.0)
    command = None
    for i in range(int(config.recovery.wait_s / 0.025) + 3):
        command = recovery.step(wish, points, True, True, odometry, NothingBehind(), i * 0.025)
    assert recovery.phase is Phase.TURN, recovery.reason
    assert command is not None and not command.brake
    assert command.speed_mps == config.recovery.creep_speed_mps
    assert command.steering_rad > 0.0  # away from the wall, to the left


def test_a_wall_that_steps_into_the_path_is_turned_at_in_time():
    """Scenario: the followed right wall, 0.5 m away, steps 0.7 m into the car's path 6 m
    ahead, at 1.5 m/s (the MIT basement's corridor). Outcome: no collision; the car is past
    the step and driving at the end."""
    walls = [[[-2.0, -0.5], [6.0, -0.5], [6.0, 0.2], [30.0, 0.2]],
             [[-2.0, 2.2], [30.0, 2.2]]]
    run = drive(walls, [0.0, 0.0, 0.0], "right", 1.5, 0.5, 10.0)
    assert not run.result.collided
    assert run.drove_to_the_end
    assert run.result.end_pose[0] > 9.0


def test_past_the_tip_of_a_thin_wall_the_car_never_parks():
    """Scenario: the car follows a thin dividing wall on its left, 0.7 m away, at 2 m/s, in
    lanes 2 m wide; the wall ends 2.5 m short of the end of the hall (Berlin's hairpin, where
    the car turned round the tip too tight and parked facing it). Outcome: no collision; past
    the tip, whichever way the follower takes, the car is still driving at the end."""
    walls = [[[-2.0, 0.0], [10.0, 0.0]],
             [[-2.0, -2.0], [12.5, -2.0], [12.5, 2.0], [-2.0, 2.0]]]
    run = drive(walls, [0.0, -1.0, 0.0], "left", 2.0, 0.7, 20.0)
    assert not run.result.collided
    assert run.result.trace.x_m.max() > 10.5  # past the tip
    assert run.drove_to_the_end


def test_a_bend_toward_the_followed_wall_is_driven_round_without_a_stop():
    """Scenario: a lane 3 m wide turns right through 90 degrees; the car follows the right
    (inner) wall at 0.8 m, at 3.5 m/s. The bend's outer wall, ahead, used to read as an inside
    corner joined to the followed wall, the wish was full lock left, away from the turn, and
    the gate stopped the car in the bend (it then backed up and drove off the wrong way).
    Outcome: no collision, no stop, the car round the bend and down the lane at the end."""
    inner = [[-20.0, 0.0], [0.0, 0.0], [0.0, -30.0]]
    outer = [[-20.0, 3.0], [3.0, 3.0], [3.0, -30.0]]
    run = drive([inner, outer], [-18.0, 0.8, 0.0], "right", 3.5, 0.8, 12.0)
    assert not run.result.collided
    assert not run.reasons and run.phases == [Phase.DRIVE.value]
    assert run.result.end_pose[1] < -15.0
    assert run.drove_to_the_end


def hairpin(outer_m: float) -> list[list[list[float]]]:
    """A thin dividing wall along y = 0 ending at the origin, and round its tip a wall
    `outer_m` away: two lanes `outer_m` wide joined by a half circle (Montreal's last hairpin,
    rounder)."""
    turn = [[outer_m * math.cos(a), outer_m * math.sin(a)]
            for a in np.linspace(0.5 * math.pi, -0.5 * math.pi, 37)]
    return [[[-20.0, 0.0], [0.0, 0.0]], [[-20.0, outer_m], *turn, [-20.0, -outer_m]]]


@pytest.mark.parametrize("outer_m,side,distance_m", [(2.0, "left", 0.8), (2.2, "right", 1.0)])
def test_a_hairpin_round_a_thin_walls_tip_is_driven_at_the_turns_speed(outer_m, side,
                                                                        distance_m):
    """Scenario: at 3.5 m/s, the car follows the outer wall (left) or the dividing wall
    (right) into a hairpin round the dividing wall's tip, a half turn on about the car's
    tightest circle. The outer wall is straight ahead all the way round: the follower, which
    slowed for the free way straight ahead, crawled round at the speed floor (0.3 m/s, 3.8
    to 5.2 s past the tip); the window judges the arc the car takes. Outcome: no stop, never
    slower than 1 m/s round the tip, and 8 m back down the other lane within 10 s."""
    y0 = outer_m - distance_m if side == "left" else distance_m
    run = drive(hairpin(outer_m), [-15.0, y0, 0.0], side, 3.5, distance_m, 10.0)
    trace = run.result.trace
    assert not run.result.collided
    assert not run.reasons and run.phases == [Phase.DRIVE.value]
    assert trace.speed_mps[trace.x_m > -1.5].min() >= 1.0
    assert ((trace.y_m < 0.0) & (trace.x_m < -8.0)).any()


def test_a_pocket_too_small_to_turn_in_is_backed_out_of():
    """Scenario: a dead-end corridor 1.4 m wide, narrower than the car's U-turn (about 2.3 m
    with its cushions), followed on the right at 0.5 m at 1.5 m/s. Outcome: the gate stops
    the car at the end; the recovery backs up and turns it round in legs, every one through
    the gate; no collision; the car drives out."""
    walls = [[[-20.0, -0.7], [6.0, -0.7], [6.0, 0.7], [-20.0, 0.7]]]
    run = drive(walls, [0.0, 0.0, 0.0], "right", 1.5, 0.5, 30.0)
    assert not run.result.collided
    assert Phase.BACK.value in run.phases
    assert run.drove_to_the_end
    assert math.cos(run.result.end_pose[2]) < 0.0  # turned round, heading out


def test_a_car_backing_out_of_a_recess_is_not_sent_back_in_by_its_own_reverse_speed(tmp_path):
    """Scenario: the progress family's run 622 (seed 1): following the left wall at 1.75 m/s,
    0.95 m, the car turns into a dead-end recess beside a corridor and is stopped; it backs
    up. The window had judged the follower's wish by the car's speed, 0.4 m/s backwards as
    if forwards: looking that far it found an arc into the recess open, the recovery took it
    for the way on, and after four tries the car stopped `stuck` (15 m driven in 40 s).
    Outcome: the window plans forward from a car still backing up as from one at rest; no
    collision, no stuck stop, and the car drives on out of the recess (38 m)."""
    config = parse_config(BASE)
    outcome = run_progress_case(draw_progress_case(622, 1, config, tmp_path), config_table(config))
    assert not outcome.collided
    assert not outcome.stuck and not outcome.parked_for_good
    assert outcome.travel_m > 30.0


def test_a_passage_that_narrows_is_driven_through():
    """Scenario: a passage 2.4 m wide narrows to 0.9 m over 9 m and goes on 0.9 m wide, the
    car following the right wall at 0.6 m (more than half the narrow part) at 2 m/s.
    Outcome: no collision, no stop; the car is through and driving at the end."""
    walls = [[[-3.0, -1.2], [6.0, -0.45], [20.0, -0.45]],
             [[-3.0, 1.2], [6.0, 0.45], [20.0, 0.45]]]
    run = drive(walls, [0.0, 0.0, 0.0], "right", 2.0, 0.6, 10.0)
    assert not run.result.collided
    assert run.drove_to_the_end
    assert run.result.end_pose[0] > 15.0


def test_the_seed_parks_in_the_pocket_where_best_backs_out():
    """The same pocket with the seed's controller: it stops at the end and stays."""
    walls = [[[-3.0, -0.7], [6.0, -0.7], [6.0, 0.7], [-3.0, 0.7]]]
    run = drive(walls, [0.0, 0.0, 0.0], "right", 1.5, 0.5, 12.0, preset="seed")
    assert not run.result.collided
    assert not run.drove_to_the_end


# --- the at-rest false stop -----------------------------------------------------------------


def starts_beside_a_wall(name: str, seed: int, noise_m: float, dropouts: float, speed_mps: float,
                         desired_m: float, heading_deg: float, wall: list[list[float]]) -> RunResult:
    """A sweep's wall-following run from rest beside its wall, for 3 s with noise seed `seed`."""
    table = {"name": name, "duration_s": 3.0, "lidar": "UST-10LX", "seed": seed,
             "sim": {"range_noise_m": noise_m, "dropout_fraction": dropouts},
             "drive": {"mode": "wall_follow", "side": "left", "speed_mps": speed_mps,
                       "desired_distance_m": desired_m},
             "car": {"pose": [0.0, 0.0, heading_deg]}, "walls": [{"points": wall}]}
    scenario = parse_scenario(table)
    return LockStep(scenario, scenario.config(BASE)).run()


@pytest.mark.parametrize("seed", [1891467495, 1, 2, 3, 4, 5])
def test_a_car_at_rest_turned_toward_a_near_wall_drives_off_without_a_hold(seed: int):
    """Scenario: `racecar sweep --count 600 --seed 977`, run 407: the car at rest 0.3 m from
    a wall on its left, turned 6 degrees toward it, 2.7 cm of range noise, asked to follow
    it at 0.38 m. Outcome: it drives off with no stop at all (it used to be held by one
    noisy point in the at-rest test), for the run's own noise seed and five others."""
    result = starts_beside_a_wall("407", seed, 0.0271, 0.0167, 2.4611, 0.3823, 6.162,
                                  [[-2.0, 0.3597], [30.8, -0.5442]])
    assert not result.collided
    assert result.safety_stops == 0
    assert result.travel_m > 3.0


@pytest.mark.parametrize("seed", [994875740, 1, 2, 3, 4, 5])
def test_a_car_leaving_a_near_wall_is_not_stopped_by_the_noise_of_the_next_scans(seed: int):
    """Scenario: `racecar sweep --count 20000 --seed 1`, run 14357: the car at rest 0.3 m
    from a wall on its left, turned 10 degrees toward it, 2.6 cm of range noise, asked to
    follow it at 0.38 m: it starts off turning away at full lock. Outcome: no stop at all
    (it used to be stopped for 0.3 s as it left: one later scan's noisy point deeper than
    the box it started with, then one scan that put the wall just outside the cushions and
    ended its leaving), for the run's own noise seed and five others."""
    result = starts_beside_a_wall("14357", seed, 0.0261, 0.0304, 3.27, 0.384, 6.835,
                                  [[-2.0, 0.4073], [40.48, -1.7857]])
    assert not result.collided
    assert result.safety_stops == 0
    assert result.travel_m > 3.0


# --- on the car: the daemon in the loop -------------------------------------------------------


def test_in_hil_the_daemon_backs_out_of_a_dead_end_pocket_and_drives_on():
    """Scenario: `racecar sim --hil`: the real daemon, through emulated devices on pseudo-
    terminals, in real time, follows the right wall of a dead-end pocket 1.4 m wide at 1 m/s,
    3 m from its end. Outcome: the gate stops it at the end; the daemon's recovery backs up
    and turns it round in legs, each reverse command a negative duty through the VESC link;
    no collision; at the end it is heading out and driving."""
    import asyncio

    from racecar.sim import hil
    from racecar.sim.scenario import merge_tables

    table = {"name": "pocket, HIL", "duration_s": 22.0, "seed": 3,
             "drive": {"mode": "wall_follow", "side": "right", "speed_mps": 1.0,
                       "desired_distance_m": 0.5},
             "car": {"pose": [3.0, 0.0, 0.0]},
             "walls": [{"points": [[-3.0, -0.7], [6.0, -0.7], [6.0, 0.7], [-3.0, 0.7]]}]}
    scenario = parse_scenario(table)
    # As in test_sim_hil: this VM's stalls must not make the supervisor hold the car.
    config_table = merge_tables(merge_tables(BASE, {"daemon": {"stale_scan_periods": 8.0}}),
                                scenario.config_overrides)
    run = hil.Hil(scenario, parse_config(config_table), config_table)
    result = asyncio.run(asyncio.wait_for(run.run(), 90))
    assert not result.collided
    assert (result.trace.command_speed_mps < 0.0).any()  # it backed up
    assert math.cos(result.end_pose[2]) < 0.0  # turned round, heading out
    assert abs(result.trace.speed_mps[-5:]).max() > 0.1  # driving on
