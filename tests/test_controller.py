"""Bring your own controller (issue 28): the interface, the two controllers through it, a
user's follow-the-gap on the tests' ring and corridor maps in lock-step and in HIL, failures
that stop the car in the daemon, and the `--controller` flags."""

from __future__ import annotations

import asyncio
import json
import signal
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bench import Bench, walls
from test_sim_hil import hil_run
from test_sim_map import CORRIDOR, RING, scenario_table

from drivers.types import Scan
from drivers.vesc import SetCurrentBrake
from racecar.car.controller_thread import ThreadedRunner
from racecar.config import ConfigError, parse_config, to_toml
from racecar.control.command import DriveCommand
from racecar.control.controller import StepTimeout, load_controller
from racecar.control.pipeline import Pipeline
from racecar.sim import cli as sim_cli
from racecar.sim.runner import LockStep, run_scenario
from racecar.sim.scenario import load_scenario, parse_scenario

REPO = Path(__file__).resolve().parent.parent
BASE = tomllib.loads((REPO / "config.toml").read_text())
USER_GAP = str(REPO / "tests" / "controllers" / "gap_user.py") + ":WidestGap"
FAULTY = str(REPO / "tests" / "controllers" / "faulty.py")
SCAN_PERIOD_S = 0.025  # the UST-10LX's
BUDGET_S = 0.005
# On the car the budget is the wall clock's 5 ms. This machine is shared (2 cores, several
# processes): a thread hand-over alone overslept 5 ms in HIL here, so the daemon's tests give
# the controllers more, as test_sim_hil gives the stale watchdog more.
DAEMON_BUDGET_MS = 20.0


def controller(spec: str, **drive: Any) -> dict[str, Any]:
    return {"mode": "controller", "controller": spec, **drive}


@pytest.fixture(scope="module")
def maps(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("maps")
    for world in (RING, CORRIDOR):
        world.save(folder)
    return folder


def map_scenario(folder: Path, world: Any, pose: list[float], drive: dict[str, Any],
                 duration_s: float, extra: dict[str, Any] | None = None) -> Any:
    table = scenario_table(world, pose, drive, duration_s, on_map=True) | (extra or {})
    path = folder / f"{world.name}-{abs(hash(json.dumps(table, sort_keys=True)))}.toml"
    path.write_text(to_toml(table))
    return load_scenario(path)


# --- config and loading ------------------------------------------------------------------------

def test_the_config_names_its_controller_and_rejects_what_is_wrong() -> None:
    with pytest.raises(ConfigError, match="drive.controller: must name"):
        parse_config({"drive": {"mode": "controller"}})
    with pytest.raises(ConfigError, match="drive.controller_options = 3: must be a table"):
        parse_config({"drive": {"controller_options": 3}})
    config = parse_config({"drive": controller("gap", controller_options={"any": {"x": 1}})})
    assert config.drive.controller_options == {"any": {"x": 1}}
    for name, says in (("no_such_entry_point", "no entry point"), ("nope.mod:X", "cannot import"),
                       ("racecar.control.gap:Nope", "no class 'Nope'")):
        with pytest.raises(ConfigError, match=f"drive.controller = '{name}': .*{says}"):
            load_controller(name)
    with pytest.raises(ConfigError, match="drive.controller_options.bubble: unknown option"):
        Pipeline(parse_config({"drive": controller("gap", controller_options={"bubble": 1})}))


# --- the interface: failures are stops naming the controller -----------------------------------

def test_a_raising_slow_or_wrong_controller_is_a_held_stop_naming_it(tmp_path: Path) -> None:
    trigger = tmp_path / "go"
    scan = Scan(np.full(1081, 2.0, np.float32), np.linspace(-2.36, 2.36, 1081),
                np.zeros(1081, np.uint8), 0.0, 0.0)
    for cls, says in (("Raising", "raised RuntimeError: the user's bug"),
                      ("Slow", "over its 5 ms budget")):
        name = f"{FAULTY}:{cls}"
        pipeline = Pipeline(parse_config({"drive": controller(
            name, controller_options={"trigger": str(trigger)})}))
        assert pipeline.step(scan, None, 0.0).speed_mps == 1.0
        trigger.write_text("")
        for now in (0.025, 0.05):  # the stop holds
            cmd = pipeline.step(scan, None, now)
            assert cmd.brake and cmd.speed_mps == 0.0
            assert cmd.reason.startswith(f"controller {name}: ") and says in cmd.reason
        trigger.unlink()
        assert pipeline.step(scan, None, 0.075).brake, "held until rebuilt"


def test_the_threaded_runner_abandons_a_step_that_never_returns() -> None:
    runner = ThreadedRunner()
    assert runner(lambda: DriveCommand(1.0, 0.0), 0.05) == DriveCommand(1.0, 0.0)
    started = time.perf_counter()
    with pytest.raises(StepTimeout) as late:
        runner(lambda: time.sleep(3600), BUDGET_S)  # type: ignore[arg-type, return-value]
    took = time.perf_counter() - started
    print(f"hung step abandoned after {took * 1e3:.1f} ms (budget 5 ms)")
    assert late.value.elapsed_s is None and took < BUDGET_S + 0.05 and runner.abandoned == 1
    assert runner(lambda: DriveCommand(0.5, 0.0), 0.05) == DriveCommand(0.5, 0.0)  # a new worker


# --- the wall follower through the interface ---------------------------------------------------

def test_the_wall_follower_as_a_controller_drives_as_mode_wall_follow(maps: Path) -> None:
    drive = {"side": "left", "desired_distance_m": 1.0, "speed_mps": 1.5}
    runs = []
    for mode in ({"mode": "wall_follow"}, controller("wall_follower")):
        scenario = map_scenario(maps, RING, [10.0, 2.75, 0.0], drive | mode, 4.0)
        runs.append(run_scenario(scenario, BASE))
    follow, through = runs
    assert follow.travel_m > 5.0 and not follow.collided
    for field in ("x_m", "y_m", "command_speed_mps", "command_steering_rad", "stop"):
        assert np.array_equal(getattr(follow.trace, field), getattr(through.trace, field)), field
    assert follow.score == through.score


# --- follow-the-gap: the package's and a user's -------------------------------------------------

GAP_RUNS = [(RING, [10.0, 2.75, 0.0], 6.0, 6.0), (CORRIDOR, [0.0, -0.2, 0.0], 5.0, 6.0)]


@pytest.mark.parametrize("spec", ["gap", USER_GAP], ids=["disparity_extender", "user_widest_gap"])
@pytest.mark.parametrize("world,pose,duration_s,travel_m", GAP_RUNS, ids=["ring", "corridor"])
def test_follow_the_gap_drives_the_ring_and_the_corridor(maps: Path, spec: str, world: Any,
                                                         pose: list[float], duration_s: float,
                                                         travel_m: float) -> None:
    scenario = map_scenario(maps, world, pose, controller(spec, speed_mps=1.5), duration_s)
    result = run_scenario(scenario, BASE)
    print(f"{spec} on {world.name}: {result.as_dict()}")
    assert not result.collided and result.travel_m > travel_m
    assert result.safety_stops == 0 and result.min_clearance_m > 0.1


WALL_ACROSS = {"walls": [{"points": [[6.0, 0.8], [6.0, -1.2]]}]}


@pytest.mark.parametrize("drive", [controller(USER_GAP, speed_mps=1.5),
                                   {"mode": "wall_follow", "side": "left", "speed_mps": 1.5,
                                    "desired_distance_m": 0.8}], ids=["user_gap", "follower"])
def test_a_wall_in_its_path_stops_the_car_as_it_stops_the_follower(maps: Path,
                                                                   drive: dict[str, Any]) -> None:
    scenario = map_scenario(maps, CORRIDOR, [0.0, -0.2, 0.0], drive, 6.0, WALL_ACROSS)
    result = run_scenario(scenario, BASE)
    print(f"{drive['mode']}: {result.as_dict()}")
    assert not result.collided and result.stopped and result.safety_stops >= 1
    assert result.end_pose[0] < 6.0 - 0.21  # the bumper short of the wall


# --- in HIL: the real daemon drives the user's controller --------------------------------------

@pytest.mark.parametrize("world,pose", [(RING, [10.0, 2.75, 0.0]), (CORRIDOR, [0.0, -0.2, 0.0])],
                         ids=["ring", "corridor"])
def test_the_users_gap_drives_in_hil(maps: Path, world: Any, pose: list[float]) -> None:
    scenario = map_scenario(maps, world, pose, controller(
        USER_GAP, speed_mps=1.5, controller_budget_ms=DAEMON_BUDGET_MS), 2.5)
    run, result = hil_run(scenario)
    print(f"hil {world.name}: {result.as_dict()}\n" + "\n".join(run.log))
    assert not result.collided and result.travel_m > 2.0


# --- in the daemon: a raising and a hanging controller -----------------------------------------

def brake_after(bench: Bench, since_s: float) -> float | None:
    for t, command in bench.motor_commands_since(since_s):
        if isinstance(command, SetCurrentBrake):
            return t - since_s
    return None


@pytest.mark.parametrize("cls", ["Raising", "Hanging"])
def test_a_failing_controller_stops_the_car_naming_it_and_the_daemon_lives_on(
        tmp_path: Path, cls: str) -> None:
    trigger = tmp_path / "go"
    name = f"{FAULTY}:{cls}"

    async def scenario() -> float:
        config = {"drive": controller(name, controller_options={"trigger": str(trigger)},
                                      controller_budget_ms=DAEMON_BUDGET_MS)}
        async with Bench(tmp_path, source=walls(left_m=0.8, right_m=0.8, ahead_m=8.0),
                         config=config) as bench:
            await bench.wait_for(bench.driving, 10, "driving")
            since = asyncio.get_running_loop().time()
            trigger.write_text("")
            await bench.wait_for(lambda: brake_after(bench, since) is not None, 3, "brake")
            took = brake_after(bench, since)
            assert took is not None
            await bench.wait_for(lambda: f"controller {name}:" in bench.log(), 3, "reason")
            await asyncio.sleep(0.3)
            assert bench.braking() and bench.proc is not None and bench.proc.returncode is None
            # SIGHUP builds it again: with the trigger gone it drives.
            trigger.unlink()
            await bench.signal(signal.SIGHUP)
            await bench.wait_for(bench.driving, 5, "driving after the reload")
            return took

    took = asyncio.run(asyncio.wait_for(scenario(), 40))
    print(f"{cls}: braked {took * 1e3:.1f} ms after the trigger (a scan is 25 ms, budget "
          f"{DAEMON_BUDGET_MS:g} ms)")
    # A scan (the step that sees the trigger), the budget, and 25 ms for this shared machine.
    assert took <= SCAN_PERIOD_S + DAEMON_BUDGET_MS / 1000.0 + 0.025


# --- the command lines --------------------------------------------------------------------------

def test_racecar_sim_takes_a_controller(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = REPO / "racecar" / "sim" / "scenarios" / "left_wall_fast.toml"
    assert sim_cli.run(sim_cli_args(scenario, "--controller", USER_GAP)) == 0
    out = json.loads(capsys.readouterr().out)
    assert not out["collided"] and out["travel_m"] > 2.0


def sim_cli_args(*argv: Any) -> Any:
    import argparse

    parser = argparse.ArgumentParser()
    sim_cli.add_arguments(parser)
    return parser.parse_args([str(a) for a in argv] + ["--json"])


def test_a_base_config_controller_takes_the_followers_seat_but_not_the_straight_runs() -> None:
    """A controller in the base config drives a scenario that follows a wall (its side, speed
    and distance apply); a straight run (Tables II and III, the sweep's obstacle runs) stays
    straight: it measures the gate alone, whoever drives the rest."""
    table = {"name": "s", "duration_s": 1.0, "lidar": "UST-10LX", "car": {"pose": [0, 0, 0]},
             "drive": {"mode": "straight", "speed_mps": 1.0},
             "walls": [{"points": [[-1.0, 1.0], [10.0, 1.0]]}]}
    config = parse_scenario(table).config({"drive": controller("gap")})
    assert config.drive.mode.value == "straight" and config.drive.speed_mps == 1.0
    following = {**table, "drive": {"mode": "wall_follow", "speed_mps": 1.5, "side": "left"}}
    config = parse_scenario(following).config({"drive": controller("gap")})
    assert config.drive.mode.value == "controller" and config.drive.speed_mps == 1.5
    assert isinstance(LockStep(parse_scenario(following), config).pipeline, Pipeline)
