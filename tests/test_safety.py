"""The gate: stopping distances, the seed's cones, the swept footprint, the latch, bad inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from synthetic_scans import beam_angles, make_scan, wall, with_beams, world_scan

from drivers.types import Beam, Scan, Telemetry
from racecar.config import parse_config
from racecar.control.command import DriveCommand, StopReason
from racecar.control.footprints import gate_footprint
from racecar.control.gate import TOO_NEAR_RANGE_M, Gate
from racecar.control.geometry import Footprint, ScanPoints, swept_mask
from racecar.control.stopping import speed_for_stopping_m, stopping_distance_m

STEERING = (-0.2634, 0.3135)
HEAD_ON = ((0.0, -5.0), (0.0, 5.0))  # shifted to x = D by `ahead`
FAR_WALL = ((20.0, -30.0), (20.0, 30.0))  # keeps the seed's front cone from being empty


def ahead(distance_m: float, half_width_m: float = 5.0):
    return ((distance_m, -half_width_m), (distance_m, half_width_m))


def gate(preset: str = "best", **sections: dict) -> Gate:
    return Gate(parse_config({"preset": preset, **sections}), STEERING)


def points_of(scan: Scan) -> ScanPoints:
    points = ScanPoints()
    points.update(scan)
    return points


def telemetry(speed_mps: float, time_s: float) -> Telemetry:
    return Telemetry(erpm=4614.0 * speed_mps, duty=0.0, input_voltage_v=11.1, motor_current_a=0.0,
                     input_current_a=0.0, fet_temp_c=30.0, motor_temp_c=30.0, fault_code=0,
                     tachometer=0, tachometer_abs=0, host_time_s=time_s)


# -- stopping distances --------------------------------------------------------------------------


@pytest.mark.parametrize("speed,expected", [(0.5, 0.165), (1.0, 0.33), (1.5, 0.495), (2.0, 0.85),
                                            (4.0, 0.85)])
def test_seed_stopping_distance_is_the_reports_formula(speed, expected):
    cfg = parse_config({"preset": "seed"}).safety
    assert stopping_distance_m(speed, cfg) == pytest.approx(expected)


@pytest.mark.parametrize("speed,expected", [(0.5, 0.05), (1.0, 0.14), (1.5, 0.27), (2.5, 0.66),
                                            (3.5, 1.21), (4.0, 1.55)])
def test_physical_stopping_distance_matches_the_seed_notes_floor(speed, expected):
    # seed-notes: 25 ms scan + 30 ms actuation, 6 m/s^2.
    cfg = parse_config({"preset": "custom", "safety": {
        "processing_delay_s": 0.0, "brake_decel_mps2": 6.0}}).safety
    assert stopping_distance_m(speed, cfg) == pytest.approx(expected, abs=0.005)


def test_best_stopping_distance_uses_the_documented_margin():
    # 60 ms reaction, 5 m/s^2: at 4 m/s 0.24 + 1.6 m.
    assert stopping_distance_m(4.0, parse_config({}).safety) == pytest.approx(1.84)


@settings(max_examples=80, deadline=None)
@given(distance=st.floats(0.0, 10.0), preset=st.sampled_from(["seed", "best"]))
def test_the_speed_for_a_stopping_distance_is_the_stopping_distance_inverted(distance, preset):
    cfg = parse_config({"preset": preset}).safety
    v = speed_for_stopping_m(distance, cfg)
    if math.isinf(v):  # the seed's flat 0.85 m: any speed stops within it
        assert preset == "seed" and distance >= cfg.seed_stop_flat_m
        return
    assert stopping_distance_m(v, cfg) <= distance + 1e-9
    if preset == "best" and distance > 0.0:  # continuous: a little faster no longer fits
        assert stopping_distance_m(v * 1.001 + 1e-9, cfg) > distance


# -- the seed's cones ----------------------------------------------------------------------------


def cone_distance(scan: Scan, lo_deg: float, hi_deg: float) -> float:
    """The report's per-cone distance, computed plainly: sort, keep the lowest 25 %, median.

    A beam with no echo is an infinite range (the report's code); a cone with only error beams
    reads inf too (nothing near), and NaN when it has none at all.
    """
    a = np.degrees(scan.angles_rad)
    inside = (a >= lo_deg) & (a <= hi_deg)
    ranges = np.where(scan.beams == Beam.NO_ECHO, np.inf, scan.ranges_m.astype(float))
    r = np.sort(ranges[inside & (scan.beams != Beam.ERROR)])
    return float(np.median(r[:math.ceil(0.25 * r.size)])) if r.size else math.inf


@pytest.mark.parametrize("speed", [0.5, 1.0, 2.0, 4.0])
def test_seed_front_cone_stops_exactly_where_the_inequality_says(speed):
    stopping = 0.33 * speed if speed <= 1.5 else 0.85
    for distance in np.arange(0.2, 1.6, 0.01):
        scan = world_scan([ahead(float(distance))])
        front = cone_distance(scan, -15.0, 15.0)
        cmd = gate("seed").check(DriveCommand(speed, 0.0), points_of(scan), None, 0.0)
        should_stop = front - stopping <= 0.25
        assert (cmd.speed_mps == 0.0) == should_stop, distance
        assert cmd.reason == (StopReason.FRONT if should_stop else StopReason.NONE)


def test_seed_side_cone_stops_only_while_the_front_is_near():
    # A left wall 0.3 m away: its 20-40 degree cone reads ~0.49 m; at 1 m/s 0.49 - 0.33 <= 0.18.
    side = wall(0.3, 0.0)
    open_ahead = world_scan([side, FAR_WALL])
    near_ahead = world_scan([side, ahead(0.75)])  # 0.75 - 0.33 > 0.25: no front stop
    assert cone_distance(open_ahead, 20.0, 40.0) - 0.33 <= 0.18
    cmd = gate("seed").check(DriveCommand(1.0, 0.0), points_of(open_ahead), None, 0.0)
    assert cmd.reason == StopReason.NONE
    cmd = gate("seed").check(DriveCommand(1.0, 0.0), points_of(near_ahead), None, 0.0)
    assert (cmd.speed_mps, cmd.brake, cmd.reason) == (0.0, True, StopReason.SIDE_LEFT)


def test_seed_cones_read_no_echo_as_infinity_but_a_front_cone_of_errors_stops():
    # A 1 m board 2 m ahead spans +-14 degrees: the side cones (20-40 degrees) get no return.
    front_only = world_scan([((2.0, -0.5), (2.0, 0.5))])
    assert gate("seed").check(DriveCommand(1.0, 0.0), points_of(front_only), None,
                              0.0).reason == StopReason.NONE
    # Short walls beside the car, ending 0.5 m ahead: the front cone gets no echo at all, which
    # the report's code reads as infinitely far: clear, even at 4 m/s.
    sides_only = world_scan([((-1.0, 0.6), (0.5, 0.6)), ((-1.0, -0.6), (0.5, -0.6))])
    angles = np.degrees(sides_only.angles_rad)
    front_cone = np.abs(angles) <= 15.0
    assert np.all(sides_only.beams[front_cone] == Beam.NO_ECHO)
    assert gate("seed").check(DriveCommand(4.0, 0.0), points_of(sides_only), None,
                              0.0).reason == StopReason.NONE
    # The same front cone with error codes instead (a blinded sensor) justifies nothing.
    blinded = with_beams(sides_only, front_cone, Beam.ERROR)
    assert gate("seed").check(DriveCommand(1.0, 0.0), points_of(blinded), None,
                              0.0).reason == StopReason.NO_DATA


@pytest.mark.parametrize("preset", ["seed", "best"])
@pytest.mark.parametrize("clear,blocked", [((270.0, 1081), (240.0, 683)),
                                           ((240.0, 683), (270.0, 1081))])
def test_one_gate_fed_by_two_lidars_judges_each_scan_by_its_own_beams(preset, clear, blocked):
    # Two ScanPoints, one per lidar, each with its own angle array: the gate's beam masks must
    # follow the scan it is given. Open road in one lidar's view, then a board 0.3 m ahead in
    # the other's: the gate stops for the board exactly as a gate that only had the second
    # lidar (open road, then the board) does.
    def scene(*segments, lidar):
        return points_of(world_scan([*segments, FAR_WALL], fov_deg=lidar[0], count=lidar[1]))

    go = DriveCommand(1.0, 0.0)
    shared, alone = gate(preset), gate(preset)
    assert shared.check(go, scene(lidar=clear), None, 0.0).reason is StopReason.NONE
    assert alone.check(go, scene(lidar=blocked), None, 0.0).reason is StopReason.NONE
    board = scene(ahead(0.3), lidar=blocked)
    got, want = shared.check(go, board, None, 0.025), alone.check(go, board, None, 0.025)
    assert got.reason is want.reason is not StopReason.NONE
    assert shared.last.path_hits == alone.last.path_hits  # the same beams looked at


def test_seed_has_no_latch_and_takes_the_commanded_speed():
    g = gate("seed")
    blocked = points_of(world_scan([ahead(0.5)]))
    clear = points_of(world_scan([ahead(3.0)]))
    fast = telemetry(4.0, 0.0)  # ignored: the seed takes the command's speed
    assert g.check(DriveCommand(1.0, 0.0), blocked, fast, 0.0).reason == StopReason.FRONT
    assert g.check(DriveCommand(1.0, 0.0), clear, fast, 0.025) == DriveCommand(1.0, 0.0)
    assert g.last.stopping_distance_m == pytest.approx(0.33)


# -- the swept footprint -------------------------------------------------------------------------


def test_a_wall_beside_a_straight_path_does_not_stop_the_footprint_gate():
    # The seed's cones stop here (front under 0.8 m with a wall 0.3 m to the side); a straight
    # path 0.23 m wide each side (0.14 m and best's 0.09 m cushion) never touches it.
    scan = world_scan([wall(0.3, 0.0), wall(0.3, 0.0, left=False), FAR_WALL])
    cmd = gate("best").check(DriveCommand(2.0, 0.0), points_of(scan), None, 0.0)
    assert cmd == DriveCommand(2.0, 0.0)


def test_an_obstacle_inside_a_turn_is_seen():
    # A pole 0.45 m ahead and 0.30 m left: outside the straight path (0.18 m each side), but
    # at 1.5 m/s (0.315 m to stop) the front left corner sweeps over it in a left turn.
    pole = [((0.45, 0.30), 0.03)]
    points = points_of(world_scan([FAR_WALL], pole))
    for steering, stops in ((0.0, False), (0.3, True), (-0.26, False)):
        cmd = gate("best").check(DriveCommand(1.5, steering), points, None, 0.0)
        assert (cmd.reason == StopReason.PATH) == stops, steering


@pytest.mark.parametrize("front_margin", [0.04, 0.1])
def test_head_on_the_footprint_gate_stops_at_the_physical_distance(front_margin):
    # At 2 m/s: 0.06 x 2 + 4 / 10 = 0.52 m past the bumper (0.21 m) and its cushion.
    threshold = 0.21 + front_margin + 0.52
    g = gate("custom", safety={"footprint_front_margin_m": front_margin, "latch": False})
    for distance, stops in ((threshold - 0.01, True), (threshold + 0.01, False)):
        cmd = g.check(DriveCommand(2.0, 0.0), points_of(world_scan([ahead(distance)])), None, 0.0)
        assert (cmd.reason == StopReason.PATH) == stops, distance


def brute_force_swept(x: float, y: float, box: Footprint, steering: float, distance: float,
                      inset: float) -> bool:
    """Is (x, y) inside `box` shrunk by `inset` at any of many poses along the arc?"""
    k = math.tan(steering) / box.wheelbase_m
    s = np.linspace(0.0, distance, 4001)
    heading = k * s
    if abs(k) < 1e-9:
        ax, ay = s, np.zeros_like(s)
    else:
        ax, ay = np.sin(heading) / k, (1.0 - np.cos(heading)) / k
    # The rear axle starts at (-rear_axle, 0); the lidar is rear_axle ahead of it, on the heading.
    c, sn = np.cos(heading), np.sin(heading)
    lidar_x, lidar_y = ax - box.rear_axle_m + box.rear_axle_m * c, ay + box.rear_axle_m * sn
    lx = (x - lidar_x) * c + (y - lidar_y) * sn
    ly = -(x - lidar_x) * sn + (y - lidar_y) * c
    inside = ((lx >= -box.rear_m + inset) & (lx <= box.front_m - inset)
              & (np.abs(ly) <= box.half_width_m - inset))
    return bool(inside.any())


CAR = Footprint(0.25, 0.38, 0.18, 0.27, 0.325)
# The gate's own box for best (0.09 m cushions): what its property is stated against.
BEST_BOX = gate_footprint(parse_config({}))


@settings(max_examples=150, deadline=None)
@given(x=st.floats(-0.6, 2.5), y=st.floats(-1.5, 1.5), steering=st.floats(-0.34, 0.34),
       distance=st.floats(0.0, 2.0))
def test_swept_mask_agrees_with_brute_force(x, y, steering, distance):
    hit = bool(swept_mask(np.array([x]), np.array([y]), CAR, steering, distance)[0])
    if brute_force_swept(x, y, CAR, steering, distance, inset=0.003):
        assert hit
    if not brute_force_swept(x, y, CAR, steering, distance, inset=-0.003):
        assert not hit


# Best's footprint gate without its relaxations: the commanded steering held until the car is at
# rest, the cushions fixed, every point a stop at once (the gate before issue #7's sweep).
SINGLE_ARC = {"straight_escape": False, "cushion_no_closer": False, "confirm_lone_point": False}


@settings(max_examples=60, deadline=None)
@given(data=st.data(), speed=st.floats(0.05, 4.0), steering=st.floats(-0.4, 0.4),
       measured=st.none() | st.floats(0.0, 5.0))
def test_footprint_gate_never_passes_a_point_in_the_swept_footprint(data, speed, steering,
                                                                     measured):
    angles = np.sort(np.array(data.draw(st.lists(st.floats(-2.3, 2.3), min_size=1, max_size=12))))
    ranges = np.array(data.draw(st.lists(st.floats(0.05, 3.0), min_size=angles.size,
                                         max_size=angles.size)))
    scan = make_scan(angles, ranges)
    g = gate("custom", safety={"min_valid_fraction": 0.0, **SINGLE_ARC})  # any coverage
    tele = None if measured is None else telemetry(measured, 0.0)
    cmd = g.check(DriveCommand(speed, steering), points_of(scan), tele, 0.0)
    # Reachable: fresh telemetry (0 s old) plus 4 m/s^2 over the 0.06 s reaction, never above
    # the command nor below the measurement; no telemetry: the command.
    v = speed if measured is None else max(measured, min(speed, measured + 4.0 * 0.06))
    assert g.last.assumed_speed_mps == pytest.approx(v)
    stop = stopping_distance_m(v, parse_config({}).safety)
    clipped = min(max(steering, STEERING[0]), STEERING[1])
    x, y = ranges * np.cos(angles), ranges * np.sin(angles)
    inside = any(brute_force_swept(px, py, BEST_BOX, clipped, stop, inset=0.003)
                 for px, py in zip(x, y, strict=True))
    if inside:
        assert cmd.speed_mps == 0.0 and cmd.brake
    forward_seen = np.any(np.abs(angles) <= math.pi / 2)
    outside = not any(brute_force_swept(px, py, BEST_BOX, clipped, stop, inset=-0.003)
                      for px, py in zip(x, y, strict=True))
    if outside and forward_seen:
        assert cmd.speed_mps == speed


BARE_CAR = Footprint(0.21, 0.34, 0.14, 0.27, 0.325)
TOLERANCE = 0.005  # safety.cushion_tolerance_m
REST_NOISE = 0.03  # safety.rest_noise_m


def brute_force_escape(x: float, y: float, box: Footprint, steering: float, reaction: float,
                       braking: float, inset: float) -> bool:
    """Is (x, y) inside `box` shrunk by `inset` anywhere along the arc over `reaction`, or then
    straight ahead over `braking`?"""
    if brute_force_swept(x, y, box, steering, reaction, inset):
        return True
    k = math.tan(steering) / box.wheelbase_m
    turn = k * reaction
    if abs(k) < 1e-9:
        lidar_x, lidar_y = reaction, 0.0
    else:
        a = box.rear_axle_m
        lidar_x = math.sin(turn) / k - a + a * math.cos(turn)
        lidar_y = (1.0 - math.cos(turn)) / k + a * math.sin(turn)
    c, s = math.cos(turn), math.sin(turn)
    lx, ly = (x - lidar_x) * c + (y - lidar_y) * s, -(x - lidar_x) * s + (y - lidar_y) * c
    return brute_force_swept(lx, ly, box, 0.0, braking, inset)


def no_closer_box(depth: float, front_depth: float | None = None) -> Footprint:
    """Best's box, its cushions shrunk to leave a point `depth` deep in them TOLERANCE outside
    (the front one to `front_depth`, if given)."""
    side = BEST_BOX.half_width_m - BARE_CAR.half_width_m
    front = BEST_BOX.front_m - BARE_CAR.front_m
    front_depth = depth if front_depth is None else front_depth
    return BARE_CAR.expanded(min(side, max(depth * side - TOLERANCE, 0.0)),
                             min(front, max(front_depth * front - TOLERANCE, 0.0)))


def cushion_depth_of(px: float, py: float) -> float:
    """How deep (px, py) is in best's cushions: 1 on their edge, 0 on the bare car's."""
    side = BEST_BOX.half_width_m - BARE_CAR.half_width_m
    front = BEST_BOX.front_m - BARE_CAR.front_m
    return max((px - 0.21) / front, (-0.34 - px) / side, (abs(py) - 0.14) / side)


@settings(max_examples=80, deadline=None)
@given(data=st.data(), speed=st.floats(0.05, 4.0), steering=st.floats(-0.4, 0.4),
       measured=st.none() | st.floats(0.0, 5.0), moving=st.booleans())
def test_best_moves_only_with_a_clear_way_to_stop(data, speed, steering, measured, moving):
    """Best passes a command exactly when one of its two stopping paths is clear: the commanded
    arc over the whole stopping distance, or that arc over the reaction time (and the servo's
    time to straighten) and then straight ahead. Clear of the cushioned car, where the cushions
    hold nothing yet; else, at rest, of the car with its cushions shrunk to the deepest point
    in them (less 5 mm; at the sides each point counted `rest_noise_m` nearer, the front one
    to the deepest as measured): it starts only where nothing gets closer than that; moving,
    each point already in them against cushions shrunk to its own depth, the others against
    the full ones. Either way the bare car never moves when every way to brake would touch
    something."""
    angles = np.sort(np.array(data.draw(st.lists(st.floats(-2.3, 2.3), min_size=1, max_size=12))))
    ranges = np.array(data.draw(st.lists(st.floats(0.05, 3.0), min_size=angles.size,
                                         max_size=angles.size)))
    scan = make_scan(angles, ranges)
    # Best, any coverage; a lone point's stop is never put off (its own test below).
    g = gate("custom", safety={"min_valid_fraction": 0.0, "confirm_lone_point": False})
    tele = None if measured is None else telemetry(measured, 0.0)
    points = ScanPoints()  # one, as the pipeline's: the gate caches its masks by its version
    if moving:  # a command let through first: the car is under way
        points.update(world_scan([FAR_WALL]))
        assert g.check(DriveCommand(speed, steering), points, tele, 0.0).reason == \
            StopReason.NONE
    points.update(scan)
    cmd = g.check(DriveCommand(speed, steering), points, tele, 0.0)
    v = speed if measured is None else max(measured, min(speed, measured + 4.0 * 0.06))
    assert g.last.assumed_speed_mps == pytest.approx(v)
    stop = stopping_distance_m(v, parse_config({}).safety)
    clipped = min(max(steering, STEERING[0]), STEERING[1])
    reaction = min(stop, v * (0.06 + abs(clipped) / 3.2))
    braking = stop - 0.06 * v
    x, y = ranges * np.cos(angles), ranges * np.sin(angles)
    depths = [cushion_depth_of(px, py) for px, py in zip(x, y, strict=True)]
    deepest = min(depths)
    # At rest, the side cushions relax for a wall within the range noise of them.
    rest_deepest = min(cushion_depth_of(px, max(abs(py) - REST_NOISE, 0.0))
                       for px, py in zip(x, y, strict=True))
    step = TOLERANCE / 0.09  # moving: depths are taken in steps of the tolerance

    def box_of(depth: float, strict: bool) -> Footprint:
        if not moving:
            return BEST_BOX if rest_deepest >= 1.0 else no_closer_box(rest_deepest,
                                                                      min(deepest, 1.0))
        if deepest >= 1.0:
            return BEST_BOX
        if depth >= 1.0:
            return BEST_BOX
        return no_closer_box(max(depth - step, 0.0) if strict else depth)

    def blocked(inset: float) -> bool:
        # strict (inset > 0): the smallest box the gate may use for each point; else the largest.
        boxes = [(px, py, box_of(d, inset > 0)) for px, py, d in zip(x, y, depths, strict=True)]
        arc = any(brute_force_swept(px, py, box, clipped, stop, inset) for px, py, box in boxes)
        escape = clipped == 0.0 or any(brute_force_escape(px, py, box, clipped, reaction,
                                                          braking, inset)
                                       for px, py, box in boxes)
        return arc and escape

    if blocked(0.003):
        assert cmd.speed_mps == 0.0 and cmd.brake
    if not blocked(-0.003) and np.any(np.abs(angles) <= math.pi / 2):
        assert cmd.speed_mps == speed


def test_best_brakes_straight_where_the_commanded_arc_would_reach_the_followed_wall():
    """Issue #7: at 3.5-4 m/s, 0.02-0.06 rad of steering noise toward a wall followed 0.45 m
    away swept it 1.5-2 m ahead when held for the whole 1.7 m of stopping; no stop was needed:
    braking straight keeps the car 0.2 m off it. A stop after such a pass brakes straight."""
    side_wall = wall(0.45, 0.0)
    parallel = points_of(world_scan([side_wall, FAR_WALL]))
    noisy = DriveCommand(3.8, 0.045)
    assert gate("custom", safety=SINGLE_ARC).check(noisy, parallel, None,
                                                   0.0).reason == StopReason.PATH
    g = gate("best")
    assert g.check(noisy, parallel, None, 0.0) == noisy
    blocked = points_of(world_scan([side_wall, ahead(1.5)]))
    assert g.check(noisy, blocked, None, 0.025) == DriveCommand(0.0, 0.0, brake=True,
                                                                reason=StopReason.PATH)
    # Where the arc itself was clear, a stop brakes along the arc it was judged on.
    g = gate("best")
    assert g.check(DriveCommand(1.0, 0.1), parallel, None, 0.0) == DriveCommand(1.0, 0.1)
    near = points_of(world_scan([side_wall, ahead(0.4)]))
    assert g.check(DriveCommand(1.0, 0.2), near, None, 0.025) == DriveCommand(
        0.0, 0.1, brake=True, reason=StopReason.PATH)
    # The seed brakes with the steering it is asked for.
    seed = gate("seed")
    seed.check(DriveCommand(1.0, 0.1), parallel, None, 0.0)
    assert seed.check(DriveCommand(1.0, 0.2), points_of(world_scan([ahead(0.4)])), None,
                      0.025).steering_rad == 0.2


@pytest.mark.parametrize("steering", [0.045, 0.02, 0.0])
def test_best_still_stops_heading_into_the_wall_at_speed(steering):
    """Heading 8 degrees into a wall 0.45 m away at 3.8 m/s, braking straight would reach it
    too: that stop is physics, with steering noise either way. (Steering 0.045 rad away from it
    curves the whole stopping path clear: both gates pass that.)"""
    converging = points_of(world_scan([wall(0.45, -math.radians(8.0)), FAR_WALL]))
    cmd = gate("best").check(DriveCommand(3.8, steering), converging, None, 0.0)
    assert cmd.reason == StopReason.PATH
    for preset in ("best", "custom"):
        away = gate(preset, safety=SINGLE_ARC if preset == "custom" else {})
        assert away.check(DriveCommand(3.8, -0.045), converging, None, 0.0).reason == \
            StopReason.NONE


def test_best_moves_off_a_wall_inside_its_cushion_but_never_closer():
    """Issue #7: a car started 0.06 m from a wall (the side cushion is 0.09 m) was held for
    good, whatever it was told. Best lets it drive along the wall or away, not toward it."""
    beside = points_of(world_scan([wall(0.2, 0.0), FAR_WALL]))
    for steering in (0.0, -0.2, 0.2):
        single = gate("custom", safety=SINGLE_ARC)
        assert all(single.check(DriveCommand(1.0, steering), beside, None,
                                i * 0.025).reason == StopReason.PATH for i in range(40))
    for steering, moves in ((0.0, True), (-0.2, True), (0.2, False)):
        cmd = gate("best").check(DriveCommand(1.0, steering), beside, None, 0.0)
        assert (cmd.reason == StopReason.NONE) == moves, steering
    # Something inside the cushion ahead: a held car does not creep on toward it.
    g = gate("best")
    near = points_of(world_scan([ahead(0.26)]))
    assert all(g.check(DriveCommand(1.0, 0.0), near, telemetry(0.0, i * 0.025),
                       i * 0.025).reason == StopReason.PATH for i in range(40))


# -- a lone point ----------------------------------------------------------------------------------

# Progress run 1392: a car at 3.5 m/s turning right (-0.18 rad) round the tip of a thin wall
# 0.34 m to its right; one beam of 2.6 cm noise read 0.245 m where its neighbours read 0.34: a
# point in the 0.09 m side cushion, 0.10 m off the bare car, that no other beam joined, and the
# turn swept the cushion deeper over it. The gate stopped the car for it.
BESIDE = [((-5.0, -0.34), (0.02, -0.34)), FAR_WALL]
ROUND = DriveCommand(3.5, -0.18)
SPIKE_DEG, SPIKE_M = -96.0, 0.245


def spiked(segments, angle_deg: float = SPIKE_DEG, range_m: float = SPIKE_M,
           beams: int = 1) -> ScanPoints:
    """The scan of `segments` with `beams` beams from the one nearest `angle_deg` reading
    `range_m`: a noise spike (one beam) or a small thing seen by several."""
    scan = world_scan(segments)
    i = int(np.argmin(np.abs(scan.angles_rad - math.radians(angle_deg))))
    ranges, kinds = scan.ranges_m.copy(), scan.beams.copy()
    ranges[i:i + beams], kinds[i:i + beams] = range_m, Beam.RANGE
    return points_of(Scan(ranges, scan.angles_rad, kinds, 0.0, 0.0, 0,
                          detection_range_m=scan.detection_range_m))


def under_way(go: DriveCommand = ROUND, **safety) -> Gate:
    """Best's gate (with `safety` changed) that has let `go` through once beside BESIDE."""
    g = gate("custom", safety=safety)
    assert g.check(go, points_of(world_scan(BESIDE)), None, 0.0).reason == StopReason.NONE
    return g


def test_a_noise_spike_beside_a_car_at_speed_stops_it_only_if_the_next_scan_sees_it_too():
    go = ROUND
    assert under_way(confirm_lone_point=False).check(go, spiked(BESIDE), None,
                                                     0.025).reason == StopReason.PATH
    g = under_way()
    assert g.check(go, spiked(BESIDE), None, 0.025) == go  # put off
    assert g.last.lone_points == 1  # and counted, for the logs
    assert g.check(go, spiked(BESIDE), None, 0.05).reason == StopReason.PATH  # confirmed
    assert g.last.lone_points == 0
    # Seen on every other scan only: the second sighting stops the car.
    g = under_way()
    clean = points_of(world_scan(BESIDE))
    assert [g.check(go, scan, None, 0.025 * (i + 1)).reason for i, scan in enumerate(
        (spiked(BESIDE), clean, spiked(BESIDE)))] == [StopReason.NONE] * 2 + [StopReason.PATH]
    # Spikes three scans apart are each put off.
    g = under_way()
    scans = [spiked(BESIDE), clean, clean] * 3
    assert all(g.check(go, scan, None, 0.025 * (i + 1)) == go for i, scan in enumerate(scans))


def test_what_two_beams_see_or_the_bare_car_would_meet_stops_the_car_at_once():
    go = ROUND
    assert under_way().check(go, spiked(BESIDE, beams=2), None, 0.025).reason == StopReason.PATH
    # Driving straight, one beam ahead inside the stopping distance (1.43 m at 3.5 m/s): a pole.
    straight = DriveCommand(3.5, 0.0)
    assert under_way(straight).check(straight, spiked(BESIDE, 0.0, 1.2), None,
                                     0.025).reason == StopReason.PATH
    # Ahead, in the front cushion only, where the bare car would not meet it even a scan
    # later (at 1 m/s: 0.42 m ahead of the lidar, the cushioned path 0.46 m): ahead is what
    # the car drives into, stopped for the scan it is first seen, as Tables II and III measure.
    slow = DriveCommand(1.0, 0.0)
    assert under_way(slow).check(slow, spiked(BESIDE, 0.0, 0.44), None, 0.025).reason == \
        StopReason.PATH


@settings(max_examples=60, deadline=None)
@given(data=st.data(), speed=st.floats(0.3, 4.0), steering=st.floats(-0.4, 0.4))
def test_a_put_off_stop_never_lets_the_bare_car_meet_a_point_and_the_next_scan_decides(
        data, speed, steering):
    """A moving car, any scan of a few points: with `confirm_lone_point` the gate stops
    whenever the bare car would meet a point on every way to brake; and the same scan a second
    time is judged as the gate without the rule judges it."""
    angles = np.sort(np.array(data.draw(st.lists(st.floats(-2.3, 2.3), min_size=1, max_size=12,
                                                 unique=True))))
    ranges = np.array(data.draw(st.lists(st.floats(0.05, 3.0), min_size=angles.size,
                                         max_size=angles.size)))
    scan = make_scan(angles, ranges)
    go = DriveCommand(speed, steering)

    def moving(**safety) -> tuple[Gate, ScanPoints]:
        g = gate("custom", safety={"min_valid_fraction": 0.0, **safety})
        points = ScanPoints()
        points.update(world_scan([FAR_WALL]))
        assert g.check(go, points, None, 0.0).reason == StopReason.NONE
        points.update(scan)
        return g, points

    g, points = moving()
    cmd = g.check(go, points, None, 0.025)
    stop = stopping_distance_m(speed, parse_config({}).safety)
    clipped = min(max(steering, STEERING[0]), STEERING[1])
    reaction = min(stop, speed * (0.06 + abs(clipped) / 3.2))
    x, y = ranges * np.cos(angles), ranges * np.sin(angles)
    arc = any(brute_force_swept(px, py, BARE_CAR, clipped, stop, 0.003)
              for px, py in zip(x, y, strict=True))
    escape = clipped == 0.0 or any(
        brute_force_escape(px, py, BARE_CAR, clipped, reaction, stop - 0.06 * speed, 0.003)
        for px, py in zip(x, y, strict=True))
    if arc and escape:
        assert cmd.speed_mps == 0.0 and cmd.brake
    without, same = moving(confirm_lone_point=False)
    assert g.check(go, points, None, 0.05).reason == without.check(go, same, None, 0.05).reason



@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), speed=st.floats(0.0, 4.0),
       fov=st.sampled_from([240.0, 270.0]))
def test_seed_cones_stop_whenever_the_reports_inequality_says_so(seed, speed, fov):
    rng = np.random.default_rng(seed)
    angles = beam_angles(fov, 241)
    ranges = rng.uniform(0.1, 4.0, angles.size)
    ranges[rng.random(angles.size) < rng.choice([0.2, 0.97])] = np.inf  # no return
    scan = make_scan(angles, ranges)
    scan = with_beams(scan, rng.random(angles.size) < rng.choice([0.0, 0.3, 0.97]), Beam.ERROR)
    cmd = gate("seed").check(DriveCommand(speed, 0.0), points_of(scan), None, 0.0)
    stopping = 0.33 * speed if speed <= 1.5 else 0.85
    front = cone_distance(scan, -15.0, 15.0)
    left, right = cone_distance(scan, 20.0, 40.0), cone_distance(scan, -40.0, -20.0)
    a = np.degrees(scan.angles_rad)
    front_errors_only = np.all(scan.beams[np.abs(a) <= 15.0] == Beam.ERROR)
    says_stop = speed > 0 and (front_errors_only or front - stopping <= 0.25 or (
        front < 0.8 and min(left, right) - stopping <= 0.18))
    assert (cmd.speed_mps == 0.0) == (says_stop or speed == 0.0)
    assert cmd.brake == says_stop


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), speed=st.floats(-1.0, 4.0),
       steering=st.floats(-0.4, 0.4), preset=st.sampled_from(["seed", "best"]))
def test_same_inputs_give_the_same_command(seed, speed, steering, preset):
    rng = np.random.default_rng(seed)
    angles = beam_angles(270.0, 1081)
    scan = make_scan(angles, rng.uniform(0.05, 6.0, angles.size))
    sequence = [(DriveCommand(speed, steering), i * 0.025) for i in range(5)]
    runs = []
    for _ in range(2):
        g = gate(preset)
        runs.append([g.check(cmd, points_of(scan), telemetry(speed, t), t) for cmd, t in sequence])
    assert runs[0] == runs[1]


# -- the speed in the stopping distance ----------------------------------------------------------


def test_max_measured_takes_the_larger_of_commanded_and_fresh_measured_speed():
    g = gate("custom", safety={"speed_source": "max_measured"})
    clear = points_of(world_scan([ahead(5.0)]))
    g.check(DriveCommand(1.0, 0.0), clear, telemetry(3.0, 0.0), 0.05)
    assert g.last.assumed_speed_mps == pytest.approx(3.0)
    g.check(DriveCommand(2.0, 0.0), clear, telemetry(0.5, 0.1), 0.1)
    assert g.last.assumed_speed_mps == pytest.approx(2.0)


def test_best_with_stale_or_missing_telemetry_assumes_the_last_speed_let_through():
    g = gate("best")
    clear = points_of(world_scan([ahead(5.0)]))
    g.check(DriveCommand(2.5, 0.0), clear, None, 0.0)
    g.check(DriveCommand(0.5, 0.0), clear, None, 0.025)
    assert g.last.assumed_speed_mps == pytest.approx(2.5)
    g.check(DriveCommand(0.5, 0.0), clear, telemetry(1.0, 0.0), 1.0)  # 1 s old: stale
    assert g.last.assumed_speed_mps == pytest.approx(1.0)  # 0.5 let through, 1.0 last seen
    g.check(DriveCommand(3.0, 0.0), clear, telemetry(2.8, 2.0), 2.0)  # fresh again
    assert g.last.assumed_speed_mps == pytest.approx(3.0)
    # A stop does not make the car slower in the gate's eyes: 3 m/s is still assumed.
    assert g.check(DriveCommand(0.5, 0.0), points_of(world_scan([ahead(0.5)])), None,
                   2.025).reason == StopReason.PATH
    g.check(DriveCommand(0.5, 0.0), clear, telemetry(0.0, 0.0), 3.0)  # stale
    assert g.last.assumed_speed_mps == pytest.approx(3.0)


# -- the latch -----------------------------------------------------------------------------------


def test_best_stop_holds_until_the_path_has_been_clear_for_the_release_time():
    g = gate("best")  # release after 0.3 s clear
    blocked = points_of(world_scan([ahead(0.4)]))
    clear = points_of(world_scan([ahead(5.0)]))
    go = DriveCommand(1.0, 0.0)
    assert g.check(go, blocked, None, 0.0).reason == StopReason.PATH
    t = 0.025
    while t < 0.3:
        cmd = g.check(go, clear, None, t)
        assert (cmd.speed_mps, cmd.reason) == (0.0, StopReason.PATH), t
        assert g.last.latched
        t += 0.025
    assert g.check(go, clear, None, 0.325) == go
    assert not g.last.latched


def test_best_release_needs_the_extra_margin_so_it_never_chatters():
    # The obstacle wanders +-1 cm round the stopping threshold, as lidar noise would move it.
    threshold = 0.21 + 0.09 + stopping_distance_m(1.0, parse_config({}).safety)
    for preset, most_stops in (("best", 1), ("seed", None)):
        g = gate(preset)
        stops, was_stopped = 0, False
        for i in range(200):
            distance = threshold + (0.01 if i % 2 else -0.01)
            if preset == "seed":
                distance = 0.25 + 0.33 + (0.01 if i % 2 else -0.01)
            cmd = g.check(DriveCommand(1.0, 0.0), points_of(world_scan([ahead(distance)])), None,
                          i * 0.025)
            stopped = cmd.speed_mps == 0.0
            stops += stopped and not was_stopped
            was_stopped = stopped
        if most_stops is None:
            assert stops == 100  # the seed chatters: every other scan
        else:
            assert stops == most_stops


def test_reverse_passes_even_when_blocked_ahead():
    g = gate("best")
    blocked = points_of(world_scan([ahead(0.3)]))
    assert g.check(DriveCommand(1.0, 0.0), blocked, None, 0.0).reason == StopReason.PATH
    assert g.check(DriveCommand(-0.5, 0.1), blocked, None, 0.025) == DriveCommand(-0.5, 0.1)


# -- beams without a range: no echo, too near, error ----------------------------------------------


def open_space(detection_range_m: float = 4.0, segments=()) -> Scan:
    """Nothing within the sensor's range but `segments`: every other beam has no echo."""
    return world_scan(list(segments), detection_range_m=detection_range_m)


@pytest.mark.parametrize("preset", ["seed", "best"])
@pytest.mark.parametrize("speed", [1.0, 2.0, 4.0])
def test_open_space_with_no_echo_anywhere_is_clear(preset, speed):
    scan = open_space()
    assert np.all(scan.beams == Beam.NO_ECHO)
    cmd = gate(preset).check(DriveCommand(speed, 0.0), points_of(scan), None, 0.0)
    assert (cmd.speed_mps, cmd.brake, cmd.reason) == (speed, False, StopReason.NONE)


def test_only_error_beams_count_against_the_valid_fraction():
    # A room wider than the detection range: a wall 0.8 m to the left, nothing else in range.
    scan = open_space(segments=[wall(0.8, 0.0, length_m=1.0)])
    forward = np.abs(scan.angles_rad) <= 0.5 * math.pi
    assert np.count_nonzero(scan.valid & forward) < 0.25 * np.count_nonzero(forward)
    g = gate("best")
    assert g.check(DriveCommand(2.0, 0.0), points_of(scan), None, 0.0).reason == StopReason.NONE
    # The same beams as error codes (a blinded sensor): under a quarter says nothing: a stop.
    blinded = with_beams(scan, scan.beams == Beam.NO_ECHO, Beam.ERROR)
    assert gate("best").check(DriveCommand(2.0, 0.0), points_of(blinded), None,
                              0.0).reason == StopReason.NO_DATA


def test_a_beam_too_near_ahead_is_an_obstacle_at_the_minimum_range():
    scan = world_scan([FAR_WALL])
    a = np.degrees(scan.angles_rad)
    # best: one beam too near, ahead or off to a side, is inside the car's footprint.
    for where in (np.abs(a - 5.0) < 0.2, np.abs(a + 60.0) < 0.2):
        covered = with_beams(scan, where, Beam.TOO_NEAR)
        assert np.count_nonzero(covered.beams == Beam.TOO_NEAR) == 1
        cmd = gate("best").check(DriveCommand(0.5, 0.0), points_of(covered), None, 0.0)
        assert (cmd.speed_mps, cmd.brake, cmd.reason) == (0.0, True, StopReason.PATH)
    # seed: a range of 2 cm in its front cone, taken as the report's cones take any range.
    covered = with_beams(scan, np.abs(a) <= 15.0, Beam.TOO_NEAR)
    cmd = gate("seed").check(DriveCommand(0.5, 0.0), points_of(covered), None, 0.0)
    assert (cmd.speed_mps, cmd.brake, cmd.reason) == (0.0, True, StopReason.FRONT)
    # Behind the gate's half plane (the lidar's own mount, a cable) it is not in the way.
    behind = with_beams(scan, np.abs(a) > 120.0, Beam.TOO_NEAR)
    assert gate("best").check(DriveCommand(0.5, 0.0), points_of(behind), None,
                              0.0).reason == StopReason.NONE
    assert TOO_NEAR_RANGE_M <= 0.02  # no model's minimum range is shorter


def test_a_covered_window_holds_the_car_until_it_is_uncovered():
    scan = world_scan([FAR_WALL])
    covered = points_of(with_beams(scan, slice(None), Beam.TOO_NEAR))
    g = gate("best")
    assert all(g.check(DriveCommand(1.0, 0.0), covered, None, i * 0.025).reason
               == StopReason.PATH for i in range(20))
    clear = points_of(scan)
    reasons = [g.check(DriveCommand(1.0, 0.0), clear, None, 0.5 + i * 0.025).reason
               for i in range(20)]
    assert reasons[0] == StopReason.PATH and reasons[-1] == StopReason.NONE  # the latch


@pytest.mark.parametrize("detection_m", [0.8, 1.3, 2.0])
def test_the_speed_is_capped_so_the_stopping_region_stays_inside_the_detection_range(
        detection_m):
    cfg = parse_config({"preset": "best"})
    box = gate_footprint(cfg)
    reach = math.hypot(max(box.front_m, box.rear_m), box.half_width_m)
    scan = open_space(detection_m)
    g = gate("best")
    cmd = g.check(DriveCommand(4.0, 0.0), points_of(scan), None, 0.0)
    cap = speed_for_stopping_m(detection_m - reach, cfg.safety)
    assert cmd.speed_mps == pytest.approx(cap) and cmd.speed_mps < 4.0
    assert (cmd.brake, cmd.reason) == (False, StopReason.DETECTION_RANGE)
    assert g.last.speed_cap_mps == pytest.approx(cap) and g.last.reason is StopReason.NONE
    # The box swept over the stopping distance at that speed stays within the range.
    assert box.front_m + stopping_distance_m(cap, cfg.safety) <= detection_m
    # Slow enough already: no cap.
    slow = gate("best").check(DriveCommand(0.3, 0.0), points_of(scan), None, 0.0)
    assert (slow.speed_mps, slow.reason) == (0.3, StopReason.NONE)


def test_no_echo_beside_the_path_caps_nothing_and_a_range_of_zero_proves_nothing():
    # A hall whose far wall, 20 m ahead, spans +-26 degrees; every other beam has no echo and
    # proves only 2 m. At 4 m/s the stopping region reaches 2.04 m, but straight ahead it is
    # seen to 20 m, and the 2 m ends of the no-echo beams lie well beside the path.
    scan = open_space(2.0, [ahead(20.0, 10.0)])
    cmd = gate("best").check(DriveCommand(4.0, 0.0), points_of(scan), None, 0.0)
    assert (cmd.speed_mps, cmd.reason) == (4.0, StopReason.NONE)
    # A scan that says its no-echo beams prove nothing (detection range 0): the car must not
    # drive into what they show.
    cmd = gate("best").check(DriveCommand(1.0, 0.0), points_of(open_space(0.0)), None, 0.0)
    assert (cmd.speed_mps, cmd.brake, cmd.reason) == (0.0, True, StopReason.DETECTION_RANGE)


def test_the_seed_reads_no_echo_as_infinitely_far_however_small_the_detection_range():
    cmd = gate("seed").check(DriveCommand(4.0, 0.0), points_of(open_space(0.0)), None, 0.0)
    assert (cmd.speed_mps, cmd.reason) == (4.0, StopReason.NONE)


# -- fail-safe inputs ----------------------------------------------------------------------------


@pytest.mark.parametrize("preset", ["seed", "best"])
@pytest.mark.parametrize("case", ["all_invalid", "all_nan", "empty", "too_few"])
def test_unusable_scans_stop_with_no_data(preset, case):
    angles = beam_angles()
    ranges = np.full(angles.size, 2.0)
    if case == "all_invalid":
        scan = with_beams(make_scan(angles, ranges), slice(None), Beam.ERROR)
    elif case == "all_nan":
        scan = Scan(np.full(angles.size, np.nan, np.float32), angles, np.zeros(angles.size, np.uint8),
                    0.0, 0.0)
    elif case == "empty":
        scan = make_scan(np.empty(0), np.empty(0))
    else:
        # Only every tenth beam not an error: a tenth of the forward half plane, no cone empty.
        scan = with_beams(make_scan(angles, ranges), np.arange(angles.size) % 10 != 0,
                          Beam.ERROR)
    cmd = gate(preset).check(DriveCommand(1.0, 0.0), points_of(scan), None, 0.0)
    expected = StopReason.NONE if (case == "too_few" and preset == "seed") else StopReason.NO_DATA
    assert cmd.reason == expected
    assert cmd.speed_mps == (1.0 if expected is StopReason.NONE else 0.0)


@pytest.mark.parametrize("bad", [DriveCommand(math.nan, 0.0), DriveCommand(1.0, math.inf)])
def test_a_non_finite_desired_command_is_a_stop(bad):
    cmd = gate("best").check(bad, points_of(world_scan([ahead(5.0)])), None, 0.0)
    assert (cmd.speed_mps, cmd.brake, cmd.reason) == (0.0, True, StopReason.BAD_COMMAND)


@pytest.mark.parametrize("fov", [240.0, 270.0])
@pytest.mark.parametrize("preset", ["seed", "best"])
def test_240_and_270_degree_scans_gate_alike(fov, preset):
    count = int(fov * 4) + 1
    for distance, reason in ((0.4, StopReason.FRONT if preset == "seed" else StopReason.PATH),
                             (3.0, StopReason.NONE)):
        scan = world_scan([ahead(distance)], fov_deg=fov, count=count)
        assert gate(preset).check(DriveCommand(1.0, 0.0), points_of(scan), None, 0.0).reason \
            == reason


def test_steering_is_clipped_to_what_the_servo_reaches():
    g = gate("best")
    clear = points_of(world_scan([ahead(8.0)]))
    assert g.check(DriveCommand(0.5, 1.0), clear, None, 0.0).steering_rad == STEERING[1]
    assert g.check(DriveCommand(0.5, -1.0), clear, None, 0.0).steering_rad == STEERING[0]


# -- the reachable speed, the capped side cushion, the release beside a close wall ---------------


def test_best_assumes_the_speed_an_accelerating_car_can_reach_before_the_brake_acts():
    g = gate("best")  # reachable: 4 m/s^2 over the telemetry's age and the 0.06 s reaction
    clear = points_of(world_scan([ahead(5.0)]))
    # Told 2 m/s, measured 0.5 m/s 10 ms ago: at most 0.5 + 4 x (0.01 + 0.06) when it brakes.
    g.check(DriveCommand(2.0, 0.0), clear, telemetry(0.5, 0.09), 0.1)
    assert g.last.assumed_speed_mps == pytest.approx(0.78)
    assert g.last.stopping_distance_m == pytest.approx(0.06 * 0.78 + 0.78**2 / 10.0)
    # Never above what it was told (nor the last command let through, 2 m/s) ...
    g.check(DriveCommand(1.0, 0.0), clear, telemetry(1.9, 0.2), 0.2)
    assert g.last.assumed_speed_mps == pytest.approx(1.0 + 1.0)  # min(2.0, 2.14)
    # ... and never below what the VESC measures.
    g.check(DriveCommand(1.0, 0.0), clear, telemetry(3.0, 0.3), 0.3)
    assert g.last.assumed_speed_mps == pytest.approx(3.0)
    # Stale telemetry: as max_measured, the worst of told, let through and last seen.
    g.check(DriveCommand(1.0, 0.0), clear, telemetry(0.5, 0.3), 1.0)
    assert g.last.assumed_speed_mps == pytest.approx(1.0)


def test_a_held_car_is_judged_for_the_speed_it_is_told_to_resume():
    # At rest 0.45 m from a wall (bumper 0.21 + cushion 0.09 + 0.15 m): at rest the car could
    # reach only 0.24 m/s before braking, whose 0.02 m of stopping would let it creep on; told
    # 2 m/s it needs 0.52 m, so the stop holds.
    g = gate("best")
    wall_ahead = points_of(world_scan([ahead(0.45)]))
    go = DriveCommand(2.0, 0.0)
    assert g.check(go, wall_ahead, telemetry(2.0, 0.0), 0.0).reason == StopReason.PATH
    for i in range(1, 40):
        cmd = g.check(go, wall_ahead, telemetry(0.0, i * 0.025), i * 0.025)
        assert cmd.reason == StopReason.PATH, i
    assert g.last.assumed_speed_mps == pytest.approx(2.0)


@pytest.mark.parametrize("desired,side", [(0.5, 0.09), (0.25, 0.4 * 0.11), (0.14, 0.0)])
def test_the_side_cushion_never_exceeds_a_fraction_of_the_followed_gap(desired, side):
    box = gate_footprint(parse_config({"drive": {"desired_distance_m": desired}}))
    assert box.half_width_m == pytest.approx(0.14 + side)
    assert box.rear_m == pytest.approx(0.34 + side)
    assert box.front_m == pytest.approx(0.21 + 0.09)  # the front cushion is not capped


def test_best_releases_beside_a_wall_followed_closer_than_cushion_plus_hysteresis():
    # The convex corner of Table I: the car follows a wall 0.25 m away and ends 0.21 m from it
    # when an obstacle ahead stops it. When the obstacle is gone the path is clear; widening
    # the car by the 0.1 m release margin (0.14 + 0.044 + 0.1 = 0.284 m > 0.21 m) held it for
    # good. The hysteresis is free path along the arc, so it releases after 0.3 s.
    g = gate("best", drive={"desired_distance_m": 0.25})
    side_wall = wall(0.21, 0.0)
    blocked = points_of(world_scan([side_wall, ahead(0.3)]))
    clear = points_of(world_scan([side_wall, ahead(5.0)]))
    go = DriveCommand(0.5, 0.0)
    assert g.check(go, blocked, None, 0.0).reason == StopReason.PATH
    for i in range(1, 13):  # clear from 0.025 s: held until 0.3 s have passed
        assert g.check(go, clear, None, i * 0.025).reason == StopReason.PATH, i
    assert g.check(go, clear, None, 0.325) == go
    # The hysteresis still holds along the path: an obstacle within 0.1 m of the stopping
    # threshold keeps a held car held.
    g = gate("best", drive={"desired_distance_m": 0.25})
    threshold = 0.21 + 0.09 + stopping_distance_m(0.5, parse_config({}).safety)
    assert g.check(go, points_of(world_scan([side_wall, ahead(threshold - 0.01)])), None,
                   0.0).reason == StopReason.PATH
    near = points_of(world_scan([side_wall, ahead(threshold + 0.05)]))
    assert all(g.check(go, near, None, i * 0.025).reason == StopReason.PATH for i in range(1, 40))
