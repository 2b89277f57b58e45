"""Issue 14: wall following that settles, measured in the lock-step simulator.

The experiment is the seed's 45-degree start (a left wall, the car 1.0 m from it and turned 45
degrees toward it, 0.5 m desired; at 3 m/s, 20 degrees), the shipped scenarios
racecar/sim/scenarios/approach_*.toml. Outcome: the simulator's true lidar-to-wall distance d,
mean |d - 0.5| over 0-3 s, 3-6 s and after 6 s, and the overshoot (how far past the line
toward the wall). Also the demo's hold before the person steps in and Table I's straight rows.
Each start is run once per preset (`recorded`) and every figure is read off that run.
"""

from __future__ import annotations

import dataclasses
import functools

import benchmark_scripts
import numpy as np
import pytest

from racecar.sim.runner import LockStep, RunResult, run_scenario
from racecar.sim.scenario import builtin_scenario
from racecar.sim.suite import run_job, suite_jobs

sweep = benchmark_scripts.load("safety_sweep")

DESIRED_M = 0.5
STARTS = ("approach_45_slow", "approach_45_fast", "approach_20_3mps")


@functools.cache
def recorded(scenario: str, preset: str) -> RunResult:
    """One run of `scenario` with `preset`; the seed's only over the 3 s it is compared on."""
    start = builtin_scenario(scenario)
    if preset == "seed":
        start = dataclasses.replace(start, duration_s=3.0)
    return run_scenario(start, {"preset": preset})


def mean_error(result: RunResult, start_s: float, end_s: float) -> float:
    """Mean |d - 0.5| over [start_s, end_s) (m)."""
    t, d = result.trace.time_s, result.trace.wall_distance_m
    return float(np.abs(d[(t >= start_s) & (t < end_s)] - DESIRED_M).mean())


def overshoot(result: RunResult) -> float:
    """How far the lidar went past the line toward the wall (m), 0 if never."""
    return max(0.0, float((DESIRED_M - result.trace.wall_distance_m).max()))


@pytest.mark.parametrize("scenario", STARTS)
def test_from_the_seeds_start_the_follower_settles_with_no_overshoot_or_tail(scenario):
    best = recorded(scenario, "best")
    assert best.safety_stops == 0 and not best.collided
    assert mean_error(best, 3.0, 6.0) <= 0.005
    assert mean_error(best, 6.0, np.inf) <= 0.003
    assert overshoot(best) <= 0.05


# At 1.5 m/s the seed's gate parks the seed's car 0.7 s in, 4 mm off the line: 0.078 m over
# 3 s. No car that keeps driving matches that from rest, so that row is judged against what is
# reachable instead: the fastest approach a search over every 40 Hz command sequence finds for
# this car's motor and servo, open loop and knowing the wall exactly (3 m/s^2; 0.26 rad to the
# right at 3.2 rad/s; no overshoot past 50 mm, settled by 3 s: 0.083 m; docs/step_response.py
# --fastest prints it).
step_response = benchmark_scripts.load("step_response", "docs")


@pytest.mark.parametrize("scenario", ["approach_45_slow", "approach_20_3mps"])
def test_the_approach_is_at_most_the_seed_followers(scenario):
    assert (mean_error(recorded(scenario, "best"), 0.0, 3.0)
            <= mean_error(recorded(scenario, "seed"), 0.0, 3.0))


def test_at_1_5_m_s_the_approach_is_within_5_percent_of_the_fastest_reachable():
    fastest_m, overshoot_m = step_response.fastest_approach()
    assert overshoot_m <= 0.05  # the search's own constraint, as the follower's
    best = recorded("approach_45_fast", "best")
    print(f"approach at 1.5 m/s: best {1000 * mean_error(best, 0.0, 3.0):.1f} mm, "
          f"fastest open loop {1000 * fastest_m:.1f} mm")
    assert mean_error(best, 0.0, 3.0) <= 1.05 * fastest_m


def test_at_1_5_m_s_the_approach_is_within_10_percent_of_the_seeds_parked_car():
    # 0.078 m parked; the best steering the search found for a driving car 0.083 m.
    assert (mean_error(recorded("approach_45_fast", "best"), 0.0, 3.0)
            <= 1.1 * mean_error(recorded("approach_45_fast", "seed"), 0.0, 3.0))


def test_the_demo_settles_within_3_mm_by_2_5_s_and_holds_until_the_person_steps_in():
    class Watched(LockStep):
        appeared_s = np.inf

        def record(self, now: float, cmd) -> float:
            if self.world.present.any():
                self.appeared_s = min(self.appeared_s, now)
            return super().record(now, cmd)

    scenario = builtin_scenario()
    sim = Watched(scenario, scenario.config({"preset": "best"}))
    result = sim.run()
    t, d = result.trace.time_s, result.trace.wall_distance_m
    assert 4.0 < sim.appeared_s < 6.0
    # The last scan more than 3 mm off the line before the person appears: the car is within
    # 3 mm of it from the next scan until then. The PID settled 13 mm off (0.487 m) from 2.5 s.
    last_off_s = t[(t < sim.appeared_s) & (np.abs(d - DESIRED_M) > 0.003)].max()
    assert last_off_s < 2.5


def test_table_i_straight_rows_score_at_least_0_99():
    jobs = [j for j in suite_jobs(1)
            if j.table == "I" and j.preset == "best" and "Side" in j.scenario["name"]]
    assert len(jobs) == 4
    for job in jobs:
        result = run_job(job, {}).result
        assert result.safety_stops == 0
        assert result.score >= 0.99, job.scenario["name"]


def test_a_car_started_off_the_line_near_the_wall_is_not_stopped():
    # Cases 908 and 1859 of the safety sweep (seed 1): 0.13 m out and 0.35 m off a slightly
    # tilted wall, at 1.3 and 2.2 m/s. Turned in at full lock from rest to steepen its approach,
    # the state law was stopped by the gate with nothing in the way (a false stop).
    cases = [sweep.make_cases(2000, seed=1)[i] for i in (908, 1859)]
    for outcome in sweep.run_cases(cases, {"preset": "best"}, workers=1):
        assert outcome.safety_stops == 0 and not outcome.collided, outcome.index
