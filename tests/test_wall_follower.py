"""The wall follower, stage by stage: slicing, the fit, the PID, the state law, the speed."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from synthetic_scans import beam_angles, cast, make_scan, wall, with_beams, world_scan

from drivers.types import Beam
from racecar.config import Config, FitMethod, FollowSide, parse_config
from racecar.control.command import StopReason
from racecar.control.footprints import gate_footprint
from racecar.control.geometry import ScanPoints, median, median_of_lowest, swept_mask
from racecar.control.pid import Pid
from racecar.control.steering_law import StateLaw
from racecar.control.wall_fit import fit_line, wall_angle
from racecar.control.wall_follower import FollowMode, WallFollower, no_wall_reason

STEERING = (-0.2634, 0.3135)  # what the MIT/F1TENTH servo limits give


def points_of(scan) -> ScanPoints:
    points = ScanPoints()
    points.update(scan)
    return points


def follower(preset: str = "best", **sections: dict) -> WallFollower:
    return WallFollower(parse_config({"preset": preset, **sections}), STEERING)


def without_the_window(**sections: dict) -> WallFollower:
    """best's follower with the window off: its own speed limits (with the window on, they
    are the window's, on the arc it hands on: tests/test_keep_going.py)."""
    return follower("custom", window={"enabled": False}, **sections)


# -- the fit -------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", list(FitMethod))
@pytest.mark.parametrize("left,distance,angle_deg", [
    (True, 0.5, 0.0), (True, 0.5, 10.0), (True, 1.2, -25.0), (False, 0.7, -15.0),
    (False, 0.3, 30.0),
])
def test_a_wall_at_known_distance_and_angle_is_measured(method, left, distance, angle_deg):
    side = "left" if left else "right"
    wf = WallFollower(dataclasses.replace(
        Config(), drive=dataclasses.replace(Config().drive, side=FollowSide(side)),
        wall_follow=dataclasses.replace(Config().wall_follow, fit=method, lookahead_m=0.0)),
        STEERING)
    est = wf.estimate(points_of(world_scan([wall(distance, math.radians(angle_deg), left)])))
    assert est is not None
    assert est.distance_m == pytest.approx(distance, abs=1e-5)
    assert est.angle_rad == pytest.approx(math.radians(angle_deg), abs=1e-5)
    assert est.ahead_m == est.distance_m  # no lookahead


def test_lookahead_predicts_the_distance_ahead_along_the_heading():
    # A left wall 0.5 m away turning 10 degrees to the left: 0.9 m ahead the car is
    # 0.5 + 0.9 sin(10 deg) from it, measured perpendicular to the wall.
    wf = follower("best")
    est = wf.estimate(points_of(world_scan([wall(0.5, math.radians(10.0))])))
    assert est is not None
    assert est.ahead_m == pytest.approx(0.5 + 0.9 * math.sin(math.radians(10.0)), abs=1e-5)


def test_fit_degenerate_cases_have_defined_outcomes():
    one = np.array([1.0])
    assert fit_line(np.stack((one, one)), FitMethod.OLS) is None  # fewer than two points
    same = np.array([1.0, 1.0, 1.0])
    assert fit_line(np.stack((same, same)), FitMethod.TLS) is None  # all at one place
    x, y = np.array([1.0, 1.0, 1.0]), np.array([-1.0, 0.0, 1.0])  # the line x = 1
    assert fit_line(np.stack((x, y)), FitMethod.OLS) is None  # vertical: y-on-x cannot represent it
    nx, ny, d = fit_line(np.stack((x, y)), FitMethod.TLS)
    assert (d, abs(wall_angle(nx, ny))) == pytest.approx((1.0, math.pi / 2))


# -- slicing -------------------------------------------------------------------------------------


def test_a_corner_ahead_switches_slicing_to_join_the_front():
    side_wall = wall(0.5, 0.0)
    wf = follower("seed")
    angles = beam_angles()
    third = math.radians(270.0) / 3.0
    left = angles > angles[0] + 2 * third
    front = ~left & (angles >= angles[0] + third)
    far = wf.estimate(points_of(world_scan([side_wall, ((3.0, -5.0), (3.0, 5.0))])))
    # Seed: corner when median(front) < 2.0 x 0.5 m. A front wall 0.6 m ahead is a corner.
    near = wf.estimate(points_of(world_scan([side_wall, ((0.6, -5.0), (0.6, 5.0))])))
    assert far is not None and near is not None
    assert not far.corner and far.distance_m == pytest.approx(0.5, abs=1e-5)
    assert far.points == math.ceil(0.5 * np.count_nonzero(left))
    assert near.corner
    assert near.points == math.ceil(0.5 * np.count_nonzero(left | front))
    # The closest half now holds front points: the fitted wall is nearer and angled right.
    assert near.distance_m < 0.49 and near.angle_rad < -0.05


def test_a_hall_is_no_corner_but_a_wall_ahead_is():
    # A 1.5 m hall followed on the right at 0.9 m: the followed wall fills the front third's
    # right half within 1.3-2.6 m, the opposite wall its left half, so the whole third's median
    # is under 4.0 x 0.9 m and the seed's test (the whole front third) calls it a corner, which
    # joined the far wall into the fit (the sweep's false stops). best tests only the ranges
    # within corner_cone_deg of the heading: the hall ahead is open, a wall 3 m ahead is not.
    side = {"drive": {"side": "right", "desired_distance_m": 0.9}}
    hall = [wall(0.9, 0.0, left=False), wall(0.6, 0.0, left=True)]
    ahead = [*hall, ((3.0, -5.0), (3.0, 5.0))]
    best = follower("best", **side)
    whole = follower("custom", **side, wall_follow={"corner_cone_deg": 180.0})
    open_hall = best.estimate(points_of(world_scan(hall)))
    assert open_hall is not None and not open_hall.corner
    assert open_hall.distance_m == pytest.approx(0.9, abs=0.01)
    assert abs(open_hall.angle_rad) < 0.01
    assert whole.estimate(points_of(world_scan(hall))).corner
    corner = best.estimate(points_of(world_scan(ahead)))
    assert corner is not None and corner.corner


def test_a_bends_outer_wall_is_no_corner_but_the_followed_wall_turning_across_is():
    """Scenario: a right-wall follower, 0.8 m from its wall, 3.5 m/s, in a lane 1.5 m wide that
    turns right: the followed wall ends 1.5 m ahead and the bend's outer wall crosses the view
    2.4 m ahead (Hockenheim's and Austin's bends, Montreal's hairpin). Action: estimate and
    steer. Outcome: no corner (the outline breaks where the followed wall turns away), the
    wall is the followed one (0.8 m, parallel), and the wish is not full lock away from the
    turn; with the outline not checked (the seed's test) the bend reads as a corner and the
    wish is full lock left. Where the followed wall itself turns across the path (an inside
    corner), it is a corner as before."""
    side = {"drive": {"side": "right", "desired_distance_m": 0.8, "speed_mps": 3.5}}
    bend = [((-5.0, -0.8), (1.5, -0.8)), ((1.5, -0.8), (1.5, -6.0)),
            ((-5.0, 0.7), (2.4, 0.7)), ((2.4, 0.7), (2.4, -6.0))]
    inside = [((-5.0, -0.8), (2.4, -0.8)), ((2.4, -0.8), (2.4, 0.7)), ((-5.0, 0.7), (2.4, 0.7))]
    checked, unchecked = follower("best", **side), follower(
        "custom", **side, wall_follow={"corner_gap_m": 0.0})
    for wf in (checked, unchecked):
        wf.step(points_of(world_scan(bend)), 0.0, False, 3.5)
    points = points_of(world_scan(bend, time_s=0.025, seq=1))
    wish = checked.step(points, 0.025, False, 3.5)
    wall_seen = checked.last
    assert wall_seen is not None and not wall_seen.corner
    assert wall_seen.distance_m == pytest.approx(0.8, abs=0.02)
    assert abs(wall_seen.angle_rad) < 0.02
    assert wish.steering_rad < 0.05
    away = unchecked.step(points, 0.025, False, 3.5)
    assert unchecked.last is not None and unchecked.last.corner
    assert away.steering_rad == pytest.approx(STEERING[1])
    corner = checked.estimate(points_of(world_scan(inside)))
    assert corner is not None and corner.corner


def test_the_side_away_from_the_wall_is_discarded():
    # A right wall nearer than the left one must not change the left wall's estimate.
    wf = follower("seed")
    est = wf.estimate(points_of(world_scan([wall(0.6, 0.0), wall(0.2, 0.0, left=False)])))
    assert est is not None and est.distance_m == pytest.approx(0.6, abs=1e-5)


def test_slicing_is_by_angle_not_by_index():
    # Beams dense on the right: the last third of the indices reaches round to +9 degrees and
    # so includes a box 0.45 m away at 10-30 degrees, nearer than the wall; the left third
    # by angle (45-135 degrees) does not. (The box is not a corner: the front's median range is
    # the far right wall's.)
    angles = np.concatenate((np.linspace(-3 * math.pi / 4, math.pi / 4, 900, endpoint=False),
                             np.linspace(math.pi / 4, 3 * math.pi / 4, 181)))
    a, b = math.radians(10.0), math.radians(30.0)
    box = ((0.45 * math.cos(a), 0.45 * math.sin(a)), (0.45 * math.cos(b), 0.45 * math.sin(b)))
    ranges = cast(angles, [wall(0.5, 0.0), wall(2.0, 0.0, left=False), box])
    est = follower("seed").estimate(points_of(make_scan(angles, ranges)))
    assert est is not None and not est.corner
    assert est.distance_m == pytest.approx(0.5, abs=1e-5)


@pytest.mark.parametrize("fov", [180.0, 240.0, 270.0])
def test_any_field_of_view_slices_into_thirds(fov):
    est = follower("seed").estimate(points_of(world_scan([wall(0.5, 0.0)], fov_deg=fov,
                                                         count=int(fov * 4) + 1)))
    assert est is not None and est.distance_m == pytest.approx(0.5, abs=1e-5)


def test_nan_and_invalid_ranges_are_ignored():
    scan = world_scan([wall(0.5, 0.0)])
    ranges = scan.ranges_m.copy()
    ranges[::7] = np.nan  # marked valid, but not a distance
    ranges[3::7] = 0.01  # garbage under invalid beams
    beams = scan.beams.copy()
    beams[3::7] = Beam.ERROR
    est = follower("seed").estimate(points_of(dataclasses.replace(scan, ranges_m=ranges,
                                                                  beams=beams)))
    assert est is not None and est.distance_m == pytest.approx(0.5, abs=1e-5)


@pytest.mark.parametrize("preset", ["seed", "best"])
def test_one_follower_fed_by_two_lidars_fits_each_scan_from_its_own_beams(preset):
    # Two ScanPoints, one per lidar (270 degrees in 1081 beams, 240 in 683), each with its own
    # angle array: the follower's slice masks must follow the scan it is given. Walls 0.5 m
    # left and 0.8 m right, turned 10 degrees: every fit is a fresh follower's.
    walls_ = [wall(0.5, math.radians(10.0)), wall(0.8, math.radians(10.0), left=False)]
    wide = points_of(world_scan(walls_))
    narrow = points_of(world_scan(walls_, fov_deg=240.0, count=683))
    shared = follower(preset)
    for points in (wide, narrow, wide, narrow):
        assert shared.estimate(points) == follower(preset).estimate(points)


def test_scan_points_rebuild_the_angle_caches_only_for_other_angles():
    # A driver may hand over each scan's angles as a new array: equal values keep the caches
    # (and every stage's masks), other values rebuild them as a fresh ScanPoints would.
    scan = world_scan([wall(0.5, 0.0)])
    points = points_of(scan)
    kept = points.angles
    points.update(dataclasses.replace(scan, angles_rad=scan.angles_rad.copy()))
    assert points.angles is kept
    turned = dataclasses.replace(scan, angles_rad=scan.angles_rad + 0.01)
    points.update(turned)
    assert points.angles is turned.angles_rad
    fresh = points_of(turned)
    for key in ("usable", "r", "x", "y"):
        np.testing.assert_array_equal(getattr(points, key), getattr(fresh, key))


@pytest.mark.parametrize("size", [1, 2, 3, 10, 11, 1081])
def test_median_of_lowest_is_the_median_of_the_sorted_lowest_fraction(size):
    values = np.round(np.random.default_rng(size).uniform(0.0, 5.0, size), 1)  # with ties
    before = values.copy()
    assert median(values) == np.median(values)
    for fraction in (0.01, 0.25, 0.5, 0.8, 1.0):
        lowest = np.sort(values)[:max(1, math.ceil(fraction * size))]
        assert median_of_lowest(values, fraction) == np.median(lowest)
    np.testing.assert_array_equal(values, before)  # the caller's array is left as it was


def test_the_seed_stops_at_once_when_no_wall_is_fitted_never_a_crash():
    wf = follower("seed")
    angles = beam_angles()
    open_space = make_scan(angles, np.full(angles.size, np.inf))  # every beam: no echo
    blinded = with_beams(open_space, slice(None), Beam.ERROR)
    for scan in (open_space, blinded, make_scan(np.empty(0), np.empty(0))):
        cmd = wf.step(points_of(scan), 0.0, held=False)
        assert (cmd.speed_mps, cmd.brake, cmd.reason) == (0.0, True, StopReason.NO_WALL)
        assert wf.mode is FollowMode.LOST and wf.last is None


def test_a_lost_wall_is_searched_for_straight_ahead_for_lost_wall_m_then_a_stop():
    # Following a left wall 0.5 m away at 1 m/s; then the wall is gone (every beam no echo).
    wf = follower("best", drive={"speed_mps": 1.0})
    with_wall = points_of(world_scan([wall(0.5, 0.0)]))
    angles = beam_angles()
    gone = points_of(make_scan(angles, np.full(angles.size, np.inf)))
    assert wf.step(with_wall, 0.0, held=False).speed_mps > 0.0
    period, t, cmds = 0.025, 0.0, []
    while t < 20.0:
        t += period
        cmds.append(wf.step(gone, t, held=False))
        if cmds[-1].brake:
            break
    searching, stop = cmds[:-1], cmds[-1]
    # Heading held at the search speed, 0.5 m/s, until 3 m had been searched: 6 s of scans.
    assert all((c.speed_mps, c.steering_rad, c.brake) == (0.5, 0.0, False) for c in searching)
    assert len(searching) == pytest.approx(3.0 / (0.5 * period), abs=1)
    assert wf.searched_m == pytest.approx(3.0, abs=0.5 * period)
    assert (stop.speed_mps, stop.reason) == (0.0, no_wall_reason(wf.searched_m))
    assert stop.reason.startswith("no_wall: searched 3.0")
    # It stays stopped while no wall is seen, and follows again once one is.
    assert wf.step(gone, t + period, held=False).brake
    assert wf.step(with_wall, t + 2 * period, held=False).speed_mps > 0.0
    assert wf.searched_m is None


def test_while_the_gate_holds_the_car_the_search_does_not_advance():
    wf = follower("best")
    angles = beam_angles()
    gone = points_of(make_scan(angles, np.full(angles.size, np.inf)))
    for i in range(400):  # 10 s of scans, every one held by the gate
        assert not wf.step(gone, i * 0.025, held=True).brake
    assert wf.searched_m == 0.0


def test_beams_with_no_echo_or_too_near_are_never_wall_points():
    # A left wall 0.5 m away along which every other beam has no echo or is too near: the fit
    # uses only the beams with a range and measures the same wall.
    scan = world_scan([wall(0.5, 0.0)])
    marked = with_beams(with_beams(scan, np.arange(scan.beams.size) % 3 == 1, Beam.NO_ECHO),
                        np.arange(scan.beams.size) % 3 == 2, Beam.TOO_NEAR)
    est = follower("best").estimate(points_of(marked))
    assert est is not None and est.distance_m == pytest.approx(0.5, abs=1e-5)
    assert est.points < np.count_nonzero(scan.valid)


# -- the PID -------------------------------------------------------------------------------------


def test_seed_pid_steps_worked_by_hand():
    pid = Pid(parse_config({"preset": "seed"}).pid, -1.0, 1.0)
    # dt is the assumed 0.025 s whatever the timestamps say.
    # 1: I = 0.1 x 0.025 = 0.0025; u = 0.8 x 0.1 + 0.2 x 0.0025 + 0 (no previous error)
    assert pid.update(0.1, 0.6, 0.0) == pytest.approx(0.0805)
    # 2: I = 0.0075; D = (0.2 - 0.1) / 0.025 = 4; u = 0.16 + 0.0015 + 0.12
    assert pid.update(0.2, 0.7, 5.0) == pytest.approx(0.2815)
    # 3: no output limit in the seed: e = 3 gives far more than any servo can do.
    assert pid.update(3.0, 3.5, 6.0) > 2.0


def test_best_pid_steps_worked_by_hand():
    pid = Pid(parse_config({"preset": "best"}).pid, -1.0, 1.0)  # kp 1.5, ki 0.1, kd 0.03, tau 0.05
    # 1: first sample: no dt yet, so no integral and no derivative.
    assert pid.update(0.1, 0.6, 10.0) == pytest.approx(0.15)
    # 2: dt 0.05: I = 0.01; rate = (0.7 - 0.6) / 0.05 = 2; filter 0.05 / (0.05 + 0.05) -> D = 1
    assert pid.update(0.2, 0.7, 10.05) == pytest.approx(0.3 + 0.001 + 0.03)
    # 3: rate 16, D = 1 + 0.5 x 15 = 8.5: u = 1.5 + 0.006 + 0.255, limited to 1.0
    assert pid.update(1.0, 1.5, 10.10) == pytest.approx(1.0)
    assert pid.derivative == pytest.approx(8.5)
    # 4: a gap over max_dt_s (0.2 s): the derivative restarts and nothing is integrated.
    integral = pid.integral
    assert pid.update(0.0, 0.5, 11.0) == pytest.approx(0.1 * integral)
    assert (pid.integral, pid.derivative) == (integral, 0.0)


def test_best_pid_integral_is_clamped():
    pid = Pid(parse_config({"preset": "best"}).pid, -0.3, 0.3)
    for i in range(400):
        pid.update(1.0, 1.5, i * 0.025)
    assert pid.integral == pytest.approx(0.5)  # 400 x 0.025 s x 1 m would be 10 m s


@pytest.mark.parametrize("side,measured,sign", [
    ("left", 0.8, 1), ("left", 0.3, -1), ("right", 0.8, -1), ("right", 0.3, 1)])
def test_steering_sign_left_positive_toward_the_wall_when_too_far(side, measured, sign):
    wf = follower("seed", drive={"side": side})
    cmd = wf.step(points_of(world_scan([wall(measured, 0.0, left=side == "left")])), 0.0, False)
    assert math.copysign(1.0, cmd.steering_rad) == sign
    # One seed step: u = kp e + ki (e x 0.025 s), steering = u for a left wall, -u for a right.
    side_sign = 1.0 if side == "left" else -1.0
    assert cmd.steering_rad == pytest.approx(side_sign * (0.8 + 0.2 * 0.025) * (measured - 0.5),
                                             rel=1e-4)


def test_best_resets_the_pid_after_a_hold():
    drifting = [points_of(world_scan([wall(0.5 + 0.01 * i, 0.0)], time_s=0.025 * i))
                for i in range(10)]
    wf = follower("best")
    for i, pts in enumerate(drifting[:8]):
        wf.step(pts, 0.025 * i, held=i == 7)
    resumed = wf.step(drifting[8], 0.2, held=False)
    fresh = follower("best").step(drifting[8], 0.2, held=False)
    assert wf.mode is FollowMode.FOLLOW
    assert resumed == fresh


# -- speed ---------------------------------------------------------------------------------------


def test_seed_speed_is_the_configured_speed():
    cmd = follower("seed", drive={"speed_mps": 2.0}).step(
        points_of(world_scan([wall(0.5, 0.0), ((0.9, -3.0), (0.9, 3.0))])), 0.0, False)
    assert cmd.speed_mps == 2.0


def test_without_the_window_the_follower_slows_for_an_obstacle_ahead():
    # Free way 1.0 m ahead: v = sqrt(2 x 3.0 x (1.0 - 0.21 - 0.5)).
    cmd = without_the_window(drive={"speed_mps": 3.0}).step(
        points_of(world_scan([wall(0.5, 0.0), ((1.0, -0.1), (1.0, 0.1))])), 0.0, False)
    assert cmd.speed_mps == pytest.approx(math.sqrt(2 * 3.0 * 0.29), rel=1e-6)


def test_with_the_window_the_follower_leaves_the_speed_to_it():
    cmd = follower("best", drive={"speed_mps": 3.0}).step(
        points_of(world_scan([wall(0.5, 0.0), ((1.0, -0.1), (1.0, 0.1))])), 0.0, False)
    assert cmd.speed_mps == 3.0


def test_without_the_window_the_follower_slows_for_a_full_lock_turn():
    # The wall 2 m away saturates the steering at +0.3135 rad: v = sqrt(3.0 x 0.325 / tan 0.3135).
    cmd = without_the_window(drive={"speed_mps": 3.0}).step(
        points_of(world_scan([wall(2.0, 0.0)])), 0.0, False)
    assert cmd.steering_rad == pytest.approx(0.3135)
    assert cmd.speed_mps == pytest.approx(math.sqrt(3.0 * 0.325 / math.tan(0.3135)), rel=1e-6)


def test_without_the_window_the_speed_never_goes_below_the_minimum():
    cmd = without_the_window(drive={"speed_mps": 3.0}).step(
        points_of(world_scan([wall(0.5, 0.0), ((0.4, -0.1), (0.4, 0.1))])), 0.0, False)
    assert cmd.speed_mps == 0.3


# -- the turn limit ------------------------------------------------------------------------------


def turn_scan(corner_y: float | None, left: bool = True):
    """A wall 2 m away on the left (full lock left; or on the right) and, if given, one return
    straight to that side at `corner_y`: the outside corner of a wall beside the car."""
    angles = beam_angles()
    ranges = cast(angles, [wall(2.0, 0.0, left)])
    if corner_y is not None:
        beside = math.pi / 2 if left else -math.pi / 2
        ranges[np.argmin(np.abs(angles - beside))] = corner_y
    return points_of(make_scan(angles, ranges))


def test_best_caps_the_turn_so_the_inner_side_clears_a_corner_beside_it():
    assert follower("best").step(turn_scan(None), 0.0, False).steering_rad == pytest.approx(0.3135)
    # A point 0.26 m left of the lidar, 0.27 m ahead of the rear axle; the inner side keeps
    # w = 0.14 + 0.09 (gate's cushion) + 0.02 = 0.25 m: curvature <= 2 (0.26 - w) /
    # (0.27^2 + 0.26^2 - w^2). The wall 2 m away is farther than the 1.0 m tightest radius left
    # and bounds nothing.
    k = 2.0 * 0.01 / (0.27**2 + 0.26**2 - 0.25**2)
    capped = follower("best").step(turn_scan(0.26), 0.0, False).steering_rad
    assert capped == pytest.approx(math.atan(0.325 * k), rel=1e-6)
    # The gate's box, swept a quarter turn at that steering, misses the point; at full lock
    # the gate would have had to stop the car for it.
    box = gate_footprint(parse_config({}))
    corner = (np.array([0.0]), np.array([0.26]))
    assert not swept_mask(*corner, box, capped, 1.6)[0]
    assert swept_mask(*corner, box, 0.3135, 1.6)[0]
    # The seed has no such cap (nor an output limit): it asks for 0.8 x 1.5 m of error.
    assert follower("seed").step(turn_scan(0.26), 0.0, False).steering_rad > 1.1


def test_the_turn_limit_toward_the_right_mirrors_the_left():
    left = follower("best").step(turn_scan(0.26), 0.0, False).steering_rad
    right = follower("best", drive={"side": "right"}).step(turn_scan(0.26, left=False), 0.0,
                                                          False).steering_rad
    assert 0.0 < left < STEERING[1] and right == pytest.approx(-left, rel=1e-9)


def test_the_turn_limit_never_forces_a_turn_away():
    # A point within w but outside the gate's strip (0.24 m: 0.23 < 0.24 < 0.25) forbids
    # turning toward it, no more.
    assert follower("best").step(turn_scan(0.24), 0.0, False).steering_rad == 0.0


# -- the state law (racecar.control.steering_law) --------------------------------------------------------


def state_law(desired_m: float = 0.5, delay_s: float = 0.0):
    """best's state law; with no delay to predict over unless given one."""
    config = parse_config({"preset": "custom", "drive": {"desired_distance_m": desired_m},
                           "steering": {"delay_s": delay_s}})
    return StateLaw(config.steering, STEERING, config.car.wheelbase_m, config.car.rear_axle_m,
                    config.pid.max_dt_s, config.car.front_m, gate_footprint(config).half_width_m)


def test_state_law_steps_worked_by_hand():
    law = state_law()  # wheelbase 0.325, lidar 0.27 ahead of the axle, l = max(0.3, v / 3)
    turn_out = 0.9 * math.tan(0.2634) / 0.325  # 90 % of the tightest curvature away (right)
    # On the line and parallel: straight on.
    assert law.update(0.5, 0.0, 0.5, 1.5, 0.0) == 0.0
    # 2 cm too far, parallel, at 1.5 m/s: l = 0.5, psi_d = -0.02 / 0.5 (the line's part),
    # kappa = 2 / 0.5 x 0.04 = 0.16, steering atan(0.325 x 0.16) toward the wall.
    assert law.update(0.52, 0.0, 0.5, 1.5, 1.0) == pytest.approx(math.atan(0.325 * 0.16))
    # 1 m too far: the approach is capped at 55 degrees, and the steering at the servo's limit.
    assert law.update(1.5, 0.0, 0.5, 1.5, 2.0) == pytest.approx(0.3135)
    # On the turn-out curve (rear axle 0.3 m out, heading at the wall at acos(1 - 0.3 kappa_c)):
    # turning out at exactly kappa_c, all of it the fed-forward rate of psi_d.
    psi = math.acos(1.0 - turn_out * 0.3)
    lidar = 0.5 + 0.3 - 0.27 * math.sin(psi)
    assert law.update(lidar, -psi, 0.5, 0.5, 3.0) == pytest.approx(-math.atan(0.325 * turn_out))


def test_state_law_turns_out_gently_where_the_cushion_leaves_little_room():
    # A wall followed at 0.25 m: the gate's corridor is 0.14 + 0.4 x (0.25 - 0.14) = 0.184 m,
    # 0.066 m of room; the bumper, 0.48 m ahead of the axle, dips ~0.48^2 kappa / 2 turning out,
    # so the turn out is planned at 0.066 / 0.48^2 (half the room), not 90 % of the tightest.
    law = state_law(0.25)
    gentle = 0.066 / 0.48 ** 2
    psi = math.acos(1.0 - gentle * 0.3)
    lidar = 0.25 + 0.3 - 0.27 * math.sin(psi)
    assert law.update(lidar, -psi, 0.25, 0.5, 0.0) == pytest.approx(-math.atan(0.325 * gentle))


@pytest.mark.parametrize("speed", [0.5, 1.0, 1.5, 3.0, 4.0])
def test_state_law_places_the_poles_at_v_over_l_and_twice_that(speed):
    # The car beside a straight wall, linearised about the line: state (e rear axle, psi away),
    # e' = v sin psi, psi' = -v tan(u) / wheelbase; the lidar reads e + 0.27 sin psi.
    law = state_law()

    def rates(state):
        e, psi = state
        law.reset()
        u = law.update(0.5 + e + 0.27 * math.sin(psi), psi, 0.5, speed, 0.0)
        return np.array([speed * math.sin(psi), -speed * math.tan(u) / 0.325])

    h = 1e-6
    jacobian = np.column_stack([(rates(np.eye(2)[i] * h) - rates(-np.eye(2)[i] * h)) / (2 * h)
                                for i in range(2)])
    poles = sorted(np.linalg.eigvals(jacobian).real)
    lookahead = max(0.3, speed / 3.0)
    assert poles == pytest.approx([-2.0 * speed / lookahead, -speed / lookahead], rel=1e-4)
    assert np.allclose(np.linalg.eigvals(jacobian).imag, 0.0)  # real poles: no overshoot


def test_the_trim_integrates_only_near_the_line_and_leaks():
    law = state_law()
    for i in range(200):  # 5 s, 10 cm out: the approach, never stored
        law.update(0.6, 0.0, 0.5, 1.0, 0.025 * i)
    assert law.integral == 0.0
    for i in range(200):  # 5 s, 1 cm out but turned 5 degrees: still an approach
        law.update(0.51, math.radians(5.0), 0.5, 1.0, 5.0 + 0.025 * i)
    assert law.integral == 0.0
    for i in range(40):  # 1 s, 1 cm out, parallel: a bias, integrated (less 1 s of leak)
        law.update(0.51, 0.0, 0.5, 1.0, 10.0 + 0.025 * i)
    held = law.integral
    assert 0.009 < held < 0.01
    for i in range(400):  # 10 s on the line: what it held leaks away with trim_leak_s (10 s)
        law.update(0.5, 0.0, 0.5, 1.0, 11.0 + 0.025 * i)
    assert law.integral == pytest.approx(held * math.exp(-10.0 / 10.0), rel=0.01)


def test_the_state_law_steers_the_state_it_predicts_for_when_the_command_acts():
    # Heading 20 degrees at the wall, rear axle 0.15 m out, at 1.5 m/s: too steep to land, it
    # turns out at full lock (-0.2634 rad). delay_s (0.05 s) later the car has gone 0.075 m
    # along that arc; the next scan's answer is the one for the state it will then be in,
    # less than full lock (the state as measured would still ask for full lock).
    delayed, undelayed = state_law(delay_s=0.05), state_law()
    psi = -math.radians(20.0)
    lidar = 0.5 + 0.15 + 0.27 * math.sin(psi)
    assert delayed.update(lidar, psi, 0.5, 1.5, 0.0) == pytest.approx(-0.2634)
    turned = psi + 0.075 * math.tan(0.2634) / 0.325
    rear = 0.15 + 0.075 * math.sin(0.5 * (psi + turned))
    expected = undelayed.update(0.5 + rear + 0.27 * math.sin(turned), turned, 0.5, 1.5, 0.0)
    assert -0.25 < expected < 0.0
    assert state_law().update(lidar, psi, 0.5, 1.5, 0.0) == pytest.approx(-0.2634)
    assert delayed.update(lidar, psi, 0.5, 1.5, 0.025) == pytest.approx(expected, abs=1e-9)


def test_the_state_law_can_land_while_its_tightest_turn_out_reaches_the_line_parallel():
    law = state_law()  # tightest out: tan(0.2634) / 0.325 = 0.829 / m (the nose allows 1.17)
    tightest = math.tan(0.2634) / 0.325
    psi = math.radians(45.0)
    needed = (1.0 - math.cos(psi)) / tightest  # 0.353 m of rear-axle error to turn out in
    lidar = 0.5 + 0.27 * math.sin(-psi)  # the lidar's distance with the rear axle on the line
    assert law.can_land(lidar + needed + 0.01, -psi, 0.5)
    assert not law.can_land(lidar + needed - 0.01, -psi, 0.5)
    assert law.can_land(0.45, 0.0, 0.5) and law.can_land(0.45, 0.2, 0.5)  # never reaches it


def test_the_follower_keeps_its_speed_toward_the_followed_wall_while_the_law_can_land():
    # Heading 45 degrees at a left wall 0.8 m away (the wall crosses the heading 1.13 m ahead):
    # a car that can still turn out onto the line keeps 1.5 m/s; one 0.58 m away cannot, and
    # slows for the wall ahead as for any obstacle (to ~1.0 m/s); so does the PID, which plans no
    # landing.
    def speed(distance_m: float, law: str = "state") -> float:
        scan = points_of(world_scan([wall(distance_m, -math.radians(45.0)),
                                     wall(2.0, 0.0, left=False)]))
        return without_the_window(drive={"speed_mps": 1.5}, steering={"law": law}).step(
            scan, 0.0, False).speed_mps

    assert speed(0.8) == 1.5
    assert speed(0.58) < 1.2
    assert speed(0.8, "pid") < 1.2
