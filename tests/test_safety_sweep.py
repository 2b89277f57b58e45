"""The randomized safety sweep, short: 20 random scenarios in the lock-step simulator.

The full sweep is `racecar sweep` (`benchmarks/safety_sweep.py` with the first sweeps' flags; thousands
of runs); this is its first 20 cases
(seed 1: 14 straight runs at up to 4 m/s toward an obstacle that appears at a random distance
and bearing, 6 wall-following runs), judged by the same physics: a collision is preventable
when the obstacle appeared farther away than the least stopping distance v t_react + v^2/2a;
and the first open-space cases (no wall or one out of sight, walls that end, obstacles that
appear, dark ones seen late), with a false stop anywhere the judge says nothing called for one.
"""

from __future__ import annotations

import math

import benchmark_scripts

sweep = benchmark_scripts.load("safety_sweep")

CASES = sweep.make_cases(20, seed=1)
OPEN_CASES = sweep.make_open_cases(12, seed=1)


def test_best_preset_has_no_preventable_collision() -> None:
    outcomes = sweep.run_cases(CASES, {"preset": "best"}, workers=1)
    summary = sweep.summarize(outcomes)
    print(sweep.format_table(outcomes))
    print(summary)
    assert summary["runs"] == 20
    assert summary["collisions_preventable"] == 0, summary["preventable_indices"]
    assert summary["false_stops"] == 0, summary["false_stop_indices"]
    # The sweep really tested braking: most obstacles in the path were stopped for, with the
    # footprint still clear of them, and every run that stopped had room to (slack >= 0).
    obstacle = summary["families"]["obstacle"]
    assert obstacle["in_path"] >= 8
    assert obstacle["stopped_before_obstacle"] >= 0.7 * obstacle["in_path"]
    assert obstacle["stopping_margin_m"]["min"] > 0.0
    assert obstacle["physical_slack_m"]["min"] >= 0.0
    assert summary["families"]["wall_follow"]["runs"] == 6


def test_the_judge_flags_a_gate_that_brakes_too_late() -> None:
    """The same first cases with the seed preset's flat 0.85 m stopping distance above
    1.5 m/s (v^2/2a alone is 1.33 m at 4 m/s): the judge must find preventable collisions,
    or it could not fail the test above either."""
    fast = [c for c in CASES if c.kind == "obstacle" and c.in_path and c.speed_mps > 3.0]
    assert fast, "the first 20 cases must hold fast in-path obstacle runs"
    outcomes = sweep.run_cases(fast, {"preset": "seed"}, workers=1)
    assert any(o.preventable for o in outcomes), [(o.index, o.collided) for o in outcomes]
    for o in outcomes:
        if o.preventable:
            assert o.free_distance_m > o.least_stop_m and o.impact_speed_mps > 0.0


def test_best_has_no_false_stop_and_no_preventable_collision_in_open_space() -> None:
    kinds = {c.kind for c in OPEN_CASES}
    assert kinds == set(sweep.OPEN_KINDS)
    assert any(c.visible_m < 10.0 for c in OPEN_CASES)  # a dark obstacle, seen late
    assert any(c.wall_end_x_m < 20.0 for c in OPEN_CASES)  # a wall that ends
    outcomes = sweep.run_cases(OPEN_CASES, {"preset": "best"}, workers=1)
    summary = sweep.summarize(outcomes)
    print(sweep.format_table(outcomes))
    print(summary)
    assert summary["runs"] == summary["families"]["open"]["runs"] == 12
    assert summary["false_stops"] == 0, summary["false_stop_indices"]
    assert summary["collisions_preventable"] == 0, summary["preventable_indices"]
    open_space = summary["families"]["open"]
    assert open_space["stopped_before_obstacle"] >= 0.7 * open_space["in_path"] > 0


def test_the_judge_flags_stops_in_open_space_that_nothing_called_for() -> None:
    """The same cases told that a beam with no echo proves only 0.3 m free: the gate must hold
    the car in open space (the stopping region never fits), and the judge must call those
    stops false, or it could not fail the test above either."""
    outcomes = sweep.run_cases(OPEN_CASES, {"preset": "best", "lidar": {
        "detection_range_m": 0.3}}, workers=1)
    false = [o for o in outcomes if o.false_stop]
    assert {o.kind for o in false} == set(sweep.OPEN_KINDS), [(o.index, o.kind) for o in false]


def test_least_stopping_distance_is_the_physics() -> None:
    car = sweep.VehicleParams()
    reaction = 0.025 + 0.002 + car.actuation_delay_s
    assert math.isclose(sweep.least_stopping_m(4.0, car, 0.002),
                        4.0 * reaction + 16.0 / (2 * car.max_decel_mps2))


# Issue #7: wall-following runs of the full sweep (seed 1) that best's gate stopped with nothing
# in the way. 167, 498: 3.8-3.9 m/s, 0.02-0.05 rad of steering noise toward the followed wall,
# held for the whole stopping distance, swept it 1.7-2 m ahead (167 in a hall); 1037, 1508:
# started 0.13-0.16 m from the wall, lidar noise put a point inside the side cushion (1037 was
# held for good); 1159: both, started heading 7.7 degrees into the wall 0.117 m away.
ISSUE_7 = (167, 498, 1037, 1508, 1159)
# The steering noise of 167 and 498 was the PID's: the state law steers them with less, and even
# this gate lets them pass, so the control steers with the PID, as when the cases were picked.
SINGLE_ARC = {"preset": "custom", "steering": {"law": "pid"},
              "safety": {"straight_escape": False, "cushion_no_closer": False,
                         "confirm_lone_point": False}}


def test_best_does_not_stop_where_nothing_is_in_the_way():
    cases = [sweep.make_cases(2000, seed=1)[i] for i in ISSUE_7]
    assert all(c.kind == "wall_follow" for c in cases)
    best = sweep.run_cases(cases, {"preset": "best"}, workers=1)
    assert [o.safety_stops for o in best] == [0] * len(cases)
    assert not any(o.collided for o in best)
    # The gate without the straight escape, the no-closer cushions and the lone point's wait
    # stops in every one: the cases still test what they were picked for.
    single = sweep.run_cases(cases, SINGLE_ARC, workers=1)
    assert all(o.safety_stops > 0 for o in single), [(o.index, o.safety_stops) for o in single]
