"""`racecar sim --hil`: the real daemon drives the simulated car through the emulated devices.

The agreement tests run the same scenario in lock-step and in HIL mode and compare the
results; each HIL run takes its duration in real time plus the daemon's start-up (about half a
second here). The conversions HIL depends on (VESC commands back to speed and steering, the
config table written for the daemon) are checked without a daemon.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import pytest

from drivers.vesc_messages import CommId
from racecar.config import ActuationConfig, ActuationMode, parse_config
from racecar.control.actuation import Actuator, MotorMode
from racecar.control.command import DriveCommand
from racecar.sim import cli, hil
from racecar.sim.runner import RunResult, run_scenario
from racecar.sim.scenario import Scenario, merge_tables, parse_scenario

REPO = Path(__file__).resolve().parent.parent
BASE = tomllib.loads((REPO / "config.toml").read_text())

# Starting 20 degrees toward a wall 0.8 m away: the follower turns, overshoots and settles.
WALL_FOLLOW: dict[str, Any] = {
    "name": "left wall, 1 m/s", "duration_s": 4.0, "seed": 1,
    "drive": {"mode": "wall_follow", "side": "left", "speed_mps": 1.0,
              "desired_distance_m": 0.5},
    "car": {"pose": [0.0, 0.0, 20.0]},
    "walls": [{"points": [[-2.0, 0.8], [30.0, 0.8]]}, {"points": [[-2.0, -2.0], [30.0, -2.0]]}],
}
# Straight at 1 m/s at a person standing 2.5 m ahead: the gate stops the car short of them.
STOP_FOR_OBSTACLE: dict[str, Any] = {
    "name": "straight, person ahead", "duration_s": 3.5, "seed": 2,
    "drive": {"mode": "straight", "speed_mps": 1.0},
    "car": {"pose": [0.0, 0.0, 0.0]},
    "walls": [{"points": [[-2.0, 1.5], [30.0, 1.5]]}, {"points": [[-2.0, -1.5], [30.0, -1.5]]}],
    "obstacles": [{"center": [2.5, 0.0], "radius_m": 0.2}],
}


# This VM stalls a process now and then: a loop of 5 ms sleeps on the idle machine overslept by
# 27 ms at p99.9 and 47 ms at worst over 15 s. Two such stalls, the emulator's and the daemon's,
# add up to the supervisor's 75 ms stale limit (3 scan periods), and a held car is not
# comparable with lock-step mode. These tests are about the control code agreeing in both
# modes, not the stale watchdog (test_daemon_faults measures that with the configured limit),
# so the daemon here waits 8 periods (200 ms) before it holds the car.
HIL_BASE = merge_tables(BASE, {"daemon": {"stale_scan_periods": 8.0}})
# A run in which the daemon held the car all the same, or which this machine kept waiting for
# more than a scan period, is run again; the least late run without holds is compared.
ATTEMPTS = 3
LATE_ENOUGH_TO_RETRY_S = 0.025


def hil_run(scenario: Scenario) -> tuple[hil.Hil, RunResult]:
    table = merge_tables(HIL_BASE, scenario.config_overrides)
    run = hil.Hil(scenario, parse_config(table), table)
    return run, asyncio.run(asyncio.wait_for(run.run(), 60))


def lateness_s(run: hil.Hil) -> float:
    """How late this machine was in a HIL run: the longest wait for a scan beyond one period,
    plus the daemon's slowest reaction to a scan. The car may have driven that much longer on
    an old decision than in lock-step mode (a bound: the two may not coincide)."""
    return (max(0.0, run.longest_scan_gap_s - run.lidar.params.scan_period_s)
            + run.longest_response_s)


def both_modes(table: dict[str, Any]) -> tuple[RunResult, RunResult, float]:
    """Lock-step and HIL results, and the lateness of the HIL run."""
    scenario = parse_scenario(table)
    lock = run_scenario(scenario, HIL_BASE)
    best: tuple[float, hil.Hil, RunResult] | None = None
    for _ in range(ATTEMPTS):
        run, real = hil_run(scenario)
        late_s = lateness_s(run)
        print(f"\n{scenario.name}\n  lock-step {lock.as_dict()}\n  hil       {real.as_dict()}"
              f"\n  daemon holds {run.holds}, up to {late_s * 1e3:.0f} ms late, "
              f"{run.skipped_rotations} rotations skipped")
        if not run.holds and (best is None or late_s < best[0]):
            best = (late_s, run, real)
        if best is not None and best[0] <= LATE_ENOUGH_TO_RETRY_S:
            break
    assert best is not None, f"the daemon held the car in all {ATTEMPTS} runs: no real time here"
    late_s, run, real = best
    # It really ran on the wall clock, a trace row per scan: with the rotations this machine
    # made the emulated lidar skip, as many as lock-step mode has (one either way at each end).
    assert real.wall_time_s >= scenario.duration_s
    rows = len(real.trace.time_s) + run.skipped_rotations
    assert abs(rows - len(lock.trace.time_s)) <= 2, (len(real.trace.time_s), run.skipped_rotations)
    assert real.trace.time_s[-1] == pytest.approx(scenario.duration_s, abs=0.06)
    assert real.sim_time_s == pytest.approx(lock.sim_time_s, abs=0.01)
    return lock, real, late_s


def test_a_wall_follow_scores_the_same_in_both_modes() -> None:
    lock, real, _ = both_modes(WALL_FOLLOW)
    assert lock.score is not None and real.score is not None
    assert lock.score < 0.99  # the start is far enough off for the score to tell runs apart
    assert abs(real.score - lock.score) <= 0.02
    assert real.collided is lock.collided is False
    assert real.safety_stops == lock.safety_stops == 0
    assert real.travel_m == pytest.approx(lock.travel_m, abs=0.05)


def test_a_straight_run_stops_for_the_obstacle_in_both_modes() -> None:
    lock, real, late_s = both_modes(STOP_FOR_OBSTACLE)
    assert real.score is lock.score is None  # straight mode has no wall to score
    assert real.collided is lock.collided is False
    assert real.stopped and lock.stopped
    assert real.safety_stops >= 1 and lock.safety_stops >= 1
    # One scan period at 1 m/s is 25 mm of travel: the gate's decision can fall a scan apart,
    # and later by as long as this machine kept the next scan back (CI once saw 32 mm).
    speed = STOP_FOR_OBSTACLE["drive"]["speed_mps"]
    assert real.end_distance_m == pytest.approx(lock.end_distance_m, abs=0.03 + speed * late_s)


def test_open_space_drives_in_both_modes() -> None:
    """Issue 13's run with no walls at all, at 2 m/s: in HIL the emulated UST-10LX sends its
    no-echo code for every beam, and the daemon must decode it as free space (to the detection
    range) and drive the whole run, as lock-step mode does."""
    table = tomllib.loads((REPO / "racecar/sim/scenarios/open_space.toml").read_text())
    table["duration_s"] = 2.0
    lock, real, late_s = both_modes(table)
    assert real.collided is lock.collided is False
    assert real.safety_stops == lock.safety_stops == 0
    # Driving at 2 m/s from the start of the run to its end; lateness can only shorten it.
    speed = table["drive"]["speed_mps"]
    assert real.travel_m == pytest.approx(lock.travel_m, abs=0.05 + speed * late_s)
    assert lock.travel_m > 0.8 * speed * table["duration_s"]


@pytest.mark.parametrize("mode", [ActuationMode.DUTY, ActuationMode.ERPM])
def test_vesc_commands_turn_back_into_the_commanded_speed_and_steering(
        mode: ActuationMode) -> None:
    cfg = ActuationConfig(mode=mode, speed_to_erpm_offset=120.0)
    actuator = Actuator(cfg, telemetry_timeout_s=0.1)
    for speed, steering in [(1.0, 0.2), (2.5, -0.25), (0.0, 0.0), (-0.5, 0.1)]:
        setpoint = actuator.setpoint(DriveCommand(speed, steering), None, 0.0)
        # As the daemon sends them: ERPM rounded to an integer (`racecar.car.motor`).
        motor, value = ((CommId.SET_DUTY, setpoint.value) if setpoint.motor is MotorMode.DUTY
                        else (CommId.SET_RPM, round(setpoint.value)))
        back = hil.command_from_vesc(motor, value, setpoint.servo, cfg)
        assert back.speed_mps == pytest.approx(speed, abs=1e-3) and not back.brake
        assert back.steering_rad == pytest.approx(steering, abs=1e-9)
    brake = actuator.setpoint(DriveCommand(0.0, 0.1, brake=True, reason="front"), None, 0.0)
    back = hil.command_from_vesc(CommId.SET_CURRENT_BRAKE, brake.value, brake.servo, cfg)
    assert back.brake and back.speed_mps == 0.0 and back.steering_rad == pytest.approx(0.1)
    with pytest.raises(hil.HilError, match="SET_CURRENT"):
        hil.command_from_vesc(CommId.SET_CURRENT, 2.0, brake.servo, cfg)


def test_the_daemons_config_file_reads_back_as_the_runs_config() -> None:
    scenario = parse_scenario({**STOP_FOR_OBSTACLE, "safety": {"footprint_margin_m": 0.05},
                               "preset": "custom", "vesc": {"port": "/dev/x"}})
    table = merge_tables(BASE, scenario.config_overrides)
    table["weird"] = {"inf": math.inf, "list": [1.0, 2.5], "text": 'a "quoted" word'}
    written = tomllib.loads(hil.to_toml(table))
    assert written == table
    del written["weird"]
    assert parse_config(written) == scenario.config(BASE)


def test_a_daemon_that_never_arms_is_an_error_with_its_log(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Every beam a dropout (an error code on the wire), so no scan is healthy and the daemon
    # never arms. (An empty world would not do: its beams are no echo, which is healthy.)
    monkeypatch.setattr(hil, "STARTUP_TIMEOUT_S", 1.5)
    scenario = parse_scenario({**STOP_FOR_OBSTACLE, "sim": {"dropout_fraction": 1.0}})
    with pytest.raises(hil.HilError, match="did not arm within 1.5 s") as err:
        hil_run(scenario)
    assert "racecar: started: lidar" in str(err.value)


def test_cli_hil_prints_the_same_json_keys_as_lock_step(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "short.toml"
    path.write_text('name = "short"\nduration_s = 1.0\n[car]\npose = [0.0, 0.0, 0.0]\n'
                    '[drive]\nmode = "straight"\nspeed_mps = 0.5\n'
                    '[[walls]]\npoints = [[-1.0, 1.0], [10.0, 1.0], [10.0, -1.0], [-1.0, -1.0]]\n')

    config = tmp_path / "config.toml"  # the stale limit of the tests above, for the same reason
    config.write_text(hil.to_toml(HIL_BASE))

    def json_out(*flags: str) -> dict[str, Any]:
        parser = argparse.ArgumentParser()
        cli.add_arguments(parser)
        args = [str(path), "--json", "--config", str(config), *flags]
        assert cli.run(parser.parse_args(args)) == cli.EXIT_OK
        return json.loads(capsys.readouterr().out)

    real, lock = json_out("--hil"), json_out()
    assert list(real) == list(lock)
    assert real["sim_time_s"] == 1.0 and real["wall_time_s"] >= 1.0 > lock["wall_time_s"]
    assert real["travel_m"] > 0.2  # the daemon drove it (0.5 m/s for most of a second)


def test_cli_refuses_hil_with_a_suite(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    for flag in (["--hil"], ["--record", "out"]):
        assert cli.run(parser.parse_args([*flag, "--suite", "seed"])) == cli.EXIT_CONFIG
        assert "run one scenario, not a suite" in capsys.readouterr().err


def test_a_hil_run_is_recorded_by_the_daemon_and_reported(tmp_path: Path) -> None:
    """Scenario: the person-ahead run in HIL with --record. Outcome: the daemon's own run file
    (as on the car: no truth) holds the scans and commands, and `racecar report` lists the
    gate's stop with its reason."""
    scenario = parse_scenario(STOP_FOR_OBSTACLE)
    result = asyncio.run(asyncio.wait_for(hil.run_hil(scenario, HIL_BASE, record_dir=tmp_path), 60))
    (path,) = sorted(tmp_path.glob("*.mcap"))
    rep = subprocess.run([sys.executable, "-m", "racecar", "report", "--json", str(path)],
                         capture_output=True, text=True, timeout=120, cwd=REPO)
    assert rep.returncode == 0, rep.stderr
    row = json.loads(rep.stdout)
    print(f"hil recorded: {row['scans']} scans, stops {[e['reason'] for e in row['stop_events']]}"
          f"; simulator: {result.safety_stops} safety stop(s)")
    assert row["scans"] >= 0.9 * 40 * scenario.duration_s
    assert result.safety_stops >= 1
    assert any({"front", "path"} & {e["reason"], *e["then"]} for e in row["stop_events"])
