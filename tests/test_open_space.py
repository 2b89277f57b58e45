"""Open space (issue 13): a beam with no echo is free space, not a reason to stop; a blind or
covered sensor still stops the car.

Each simulator test replays one of the runs the issue reports (the shipped scenarios
`open_room_pillar`, `open_space`, `wall_ends`, `hall_30m`) in the lock-step simulator, whose
lidar gives no echo beyond the range each surface is seen at, and measures what the car did.
The supervisor's tests feed it scans as a sensor would send them and measure when it holds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from synthetic_scans import beam_angles, make_scan, with_beams

from drivers.types import Beam, Scan
from racecar.car.supervisor import Health, Supervisor
from racecar.config import parse_config
from racecar.sim.runner import LockStep, RunResult
from racecar.sim.scenario import Scenario, builtin_scenario, parse_scenario

PERIOD_S = 0.025


def run(scenario: Scenario, preset: str = "best") -> tuple[RunResult, LockStep]:
    sim = LockStep(scenario, scenario.config({"preset": preset}))
    return sim.run(), sim


def first_scan(scenario: Scenario) -> Scan:
    """What the car's lidar sees from its start pose."""
    sim = LockStep(scenario, scenario.config({}))
    sim.start()
    return sim.lidar.scan(sim.pose, sim.world, 0.0)


def share(scan: Scan, beam: Beam, where: np.ndarray | None = None) -> float:
    beams = scan.beams if where is None else scan.beams[where]
    return float(np.count_nonzero(beams == beam)) / beams.size


def scenario_table(name: str) -> dict[str, Any]:
    import tomllib
    from importlib import resources

    return tomllib.loads(resources.files("racecar.sim").joinpath(
        "scenarios", f"{name}.toml").read_text())


# -- the three runs, and the 30 m hall ----------------------------------------------------


@pytest.mark.parametrize("preset", ["best", "seed"])
@pytest.mark.parametrize("name", ["open_room_pillar", "open_space"])
def test_a_straight_run_at_2_mps_in_open_space_drives_the_whole_run(name, preset):
    scenario = builtin_scenario(name)
    assert share(first_scan(scenario), Beam.NO_ECHO) > 0.99  # the premise: nothing in range
    result, _ = run(scenario, preset)
    assert result.safety_stops == 0 and not result.collided
    # 5 s at 2 m/s from rest (3 m/s^2): 9.25 m, as if the room were empty.
    assert result.travel_m == pytest.approx(9.25, abs=0.05)
    assert float(result.trace.speed_mps[-1]) == pytest.approx(2.0, abs=0.01)


def test_a_wall_that_ends_into_open_space_gives_no_stop_until_lost_wall_m_is_searched():
    scenario = builtin_scenario("wall_ends")
    wall_end_x = scenario.walls[0][-1][0]
    result, sim = run(scenario)
    tr = result.trace
    config = sim.config.wall_follow
    assert (config.lost_wall_m, config.lost_wall_speed_mps) == (3.0, 0.5)
    # Followed well while there was a wall.
    along = tr.x_m < wall_end_x - 1.0
    assert np.mean(np.abs(tr.wall_distance_m[along] - 0.5)) < 0.02
    # One stop, at the end of a search at the reduced speed, at least 3 m past the wall's end.
    assert result.safety_stops == 1 and result.stopped and not result.collided
    first_stop = int(np.argmax(tr.stop))
    assert tr.stop[first_stop:].all()
    assert tr.x_m[first_stop] >= wall_end_x + config.lost_wall_m
    searching = (tr.x_m > wall_end_x + 1.0) & ~tr.stop
    assert np.allclose(tr.command_speed_mps[searching], 0.5)
    assert np.all(tr.command_steering_rad[searching] == 0.0)
    reason = str(sim.pipeline.desired.reason)
    assert reason.startswith("no_wall: searched ")
    assert float(reason.split()[-2]) == pytest.approx(3.0, abs=0.5 * 0.5 * PERIOD_S + 1e-9)


def test_following_one_wall_of_a_30_m_hall_with_a_ust_10lx_has_no_stop():
    scenario = builtin_scenario("hall_30m")
    assert scenario.lidar == "UST-10LX"
    scan = first_scan(scenario)
    right = scan.angles_rad < -0.2
    assert share(scan, Beam.NO_ECHO, right) > 0.95  # the far wall is out of sight
    result, _ = run(scenario)
    assert result.safety_stops == 0 and not result.collided
    assert result.score is not None and result.score > 0.97
    assert result.travel_m > 16.0


# -- a person appears ahead of the open-space run, as in Table III -----------------------------


def least_impact_mps(scenario: Scenario, speed: float, appear_m: float) -> float:
    """Braking from the instant the person appears, after the processing and actuation delays
    (no controller can do better): v_hit^2 = v^2 - 2 a (gap - v (t_proc + t_act))."""
    free = appear_m - speed * (scenario.sim.processing_delay_s
                               + scenario.vehicle.actuation_delay_s)
    return math.sqrt(max(0.0, speed**2 - 2.0 * scenario.vehicle.max_decel_mps2 * max(free, 0.0)))


@pytest.mark.parametrize("speed,appear_m,reflectance", [
    (2.0, 1.5, 0.9), (2.0, 1.0, 0.9), (2.0, 1.0, 0.1), (4.0, 1.0, 0.9)])
def test_a_person_who_appears_ahead_in_open_space_is_handled_as_in_table_iii(
        speed, appear_m, reflectance):
    table = scenario_table("open_space")
    run_up = speed**2 / 6.0 + 0.3 * speed + 0.5  # to full speed, as the suite's Table III
    x_person = 0.21 + run_up + appear_m + 0.2
    table["drive"]["speed_mps"] = speed
    table["duration_s"] = speed / 3.0 + x_person / speed + 1.5
    table["obstacles"] = [{"center": [x_person, 0.0], "radius_m": 0.2,
                           "appear_within_m": appear_m, "reflectance": reflectance}]
    scenario = parse_scenario(table)
    result, _ = run(scenario)
    least = least_impact_mps(scenario, speed, appear_m)
    if least == 0.0:  # a car can stop: this one must, clear of the person
        assert not result.collided and result.stopped
        assert result.end_distance_m > 0.05
    else:  # none can: hit no harder than the wait for the next scan costs
        assert result.collided
        assert least <= result.impact_speed_mps <= least + 0.1


# -- the supervisor: open space is healthy, a blinded or covered sensor is not -------------------


def supervisor() -> Supervisor:
    sup = Supervisor(parse_config({}).daemon, PERIOD_S)
    sup.lidar(True, "")
    sup.vesc(True, "")
    return sup


def scans(beam: Beam | None, start_s: float, count: int):
    """`count` scans every period from `start_s`: open space (every beam no echo, a wall on the
    left), with `beam` in 95 % of the beams when given."""
    angles = beam_angles()
    ranges = np.where(angles > 0.5, 0.5 / np.sin(np.maximum(angles, 0.5)), np.inf)
    rng = np.random.default_rng(1)
    for i in range(count):
        t = start_s + i * PERIOD_S
        scan = make_scan(angles, ranges, time_s=t, seq=i)
        if beam is not None:
            scan = with_beams(scan, rng.random(angles.size) < 0.95, beam)
        yield t, scan


def test_open_space_is_a_healthy_scan():
    sup = supervisor()
    for t, scan in scans(None, 0.0, 40):
        assert share(scan, Beam.NO_ECHO) > 0.5
        assert sup.scan(scan, t) == ""
    assert sup.verdict(40 * PERIOD_S).may_drive and sup.health is Health.ARMED


@pytest.mark.parametrize("beam,what", [(Beam.ERROR, "blinded"), (Beam.TOO_NEAR, "covered")])
def test_a_blinded_or_covered_sensor_is_held_within_the_stale_limit_plus_one_period(beam, what):
    sup = supervisor()
    for t, scan in scans(None, 0.0, 20):
        sup.scan(scan, t)
    assert sup.verdict(19 * PERIOD_S).may_drive
    fault_s = 20 * PERIOD_S
    held_at = None
    for t, scan in scans(beam, fault_s, 20):
        assert "of beams measured" in sup.scan(scan, t), what
        if not sup.verdict(t).may_drive:
            held_at = t
            break
    assert held_at is not None, what
    assert held_at - fault_s <= sup.stale_after_s + PERIOD_S + 1e-9
    assert "no healthy scan" in sup.reason
