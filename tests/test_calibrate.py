"""`racecar calibrate`: the car measures its own gains, delays and braking with its lidar.

The true car is `racecar/sim/scenarios/calibrate_lane.toml`'s: its actuation, acceleration,
braking and delay differ from config.toml's by 10 to 40 %. The procedure runs against it in
lock-step (fast: the fits and the procedure's decisions) and once in HIL, where the real
daemon calibrates through the emulated devices in real time; the values it measured then
make Table II's runs at 1 to 3 m/s stop where the gate predicted, and the config's do not.
"""

from __future__ import annotations

import contextlib
import difflib
import io
import json
import math
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from calibrate_lockstep import calibrate_lockstep

from drivers.port_lock import LOCK_DIR_ENV
from racecar.cli import main
from racecar.config import to_toml
from racecar.config.edit import edited_text
from racecar.sim.runner import run_scenario
from racecar.sim.scenario import merge_tables, parse_scenario
from racecar.sim.suite import suite_jobs

REPO = Path(__file__).resolve().parent.parent
BASE = tomllib.loads((REPO / "config.toml").read_text())
LANE_PATH = REPO / "racecar" / "sim" / "scenarios" / "calibrate_lane.toml"
LANE = tomllib.loads(LANE_PATH.read_text())
TRUE_CAR = LANE["vehicle"]
# The HIL run's parts shorter than config.toml's `[calibrate]` where that costs no accuracy
# (the same lane and car): the small steering segments, the rests, a lock's extra time.
QUICK = {"calibrate": {"segment_s": 0.4, "lock_extra_s": 0.1, "rest_s": 0.1}}


def truth(processing_delay_s: float) -> dict[str, float]:
    """The true car's value of each key; the delay from the command's step to the braking is
    the vehicle's plus the step's own (`[sim] processing_delay_s` in lock-step mode)."""
    return {"car.max_steering_deg": math.degrees(TRUE_CAR["max_steering_rad"]),
            "actuation.speed_to_erpm_gain": TRUE_CAR["speed_to_erpm_gain"],
            "actuation.duty_per_mps": TRUE_CAR["duty_per_mps"],
            "actuation.steering_to_servo_gain": TRUE_CAR["steering_to_servo_gain"],
            "actuation.steering_to_servo_offset": TRUE_CAR["steering_to_servo_offset"],
            "safety.max_accel_mps2": TRUE_CAR["max_accel_mps2"],
            "safety.brake_decel_mps2": TRUE_CAR["max_decel_mps2"],
            "safety.actuation_delay_s": TRUE_CAR["actuation_delay_s"] + processing_delay_s}


def assert_recovered(measured: dict[str, float], true: dict[str, float]) -> None:
    """The issue's bounds: ERPM gain 2 %, servo offset 0.01, servo gain 5 %, braking 10 %,
    delay 10 ms; and ours: duty 2 %, the steering limit 3 %, acceleration -10 to +15 % (where
    the car's and the wheels' disagree the larger is taken, the gate's safe side)."""
    for key, low, high, relative in (("actuation.speed_to_erpm_gain", -0.02, 0.02, True),
                                     ("actuation.duty_per_mps", -0.02, 0.02, True),
                                     ("actuation.steering_to_servo_offset", -0.01, 0.01, False),
                                     ("actuation.steering_to_servo_gain", -0.05, 0.05, True),
                                     ("car.max_steering_deg", -0.03, 0.03, True),
                                     ("safety.brake_decel_mps2", -0.10, 0.10, True),
                                     ("safety.max_accel_mps2", -0.10, 0.15, True),
                                     ("safety.actuation_delay_s", -0.010, 0.010, False)):
        error = measured[key] - true[key]
        if relative:
            error /= true[key]
        print(f"{key:36s} measured {measured[key]:.5g}, true {true[key]:.5g}, error {error:+.4f}")
        assert low <= error <= high, key


def test_lockstep_calibration_recovers_the_true_car() -> None:
    scenario = parse_scenario(LANE)
    cal, sim = calibrate_lockstep(scenario, BASE)
    assert (cal.outcome, cal.failed) == ("done", False)
    estimates = {e.key: e for e in cal.estimates()}
    assert len(estimates) == 8 and all(e.samples >= 5 and e.uncertainty >= 0
                                       for e in estimates.values())
    assert_recovered({k: e.measured for k, e in estimates.items()},
                     truth(scenario.sim.processing_delay_s))
    assert not sim.collided and sim.clearance_m > 0.1


def test_wheels_that_turn_past_the_servo_give_no_steering_limit() -> None:
    """A true car whose wheels would turn 0.4 rad, further than either end of the servo's
    range takes them: the locks follow the servo's line, so no limit is reported (the servo's
    range is the limit, and the config has it already); the servo's line is still measured."""
    free_wheels = merge_tables(LANE, {"vehicle": {"max_steering_rad": 0.4}})
    cal, _ = calibrate_lockstep(parse_scenario(free_wheels), BASE, phases=("steering",))
    keys = {e.key for e in cal.estimates()}
    assert cal.outcome == "done" and keys == {"actuation.steering_to_servo_gain",
                                              "actuation.steering_to_servo_offset"}


def test_the_locks_go_past_the_configs_steering_limit() -> None:
    """The config believes 12 degrees either way, less than the car's wheels (15.5) and its
    servo's ends: the locks still go to the servo's ends, so the wheels' stop is found."""
    narrow = merge_tables(LANE, {"car": {"max_steering_deg": 12.0}})
    cal, _ = calibrate_lockstep(parse_scenario(narrow), BASE, phases=("steering",))
    (limit,) = [e for e in cal.estimates() if e.key == "car.max_steering_deg"]
    print(limit)
    assert limit.before == 12.0
    assert abs(limit.measured - math.degrees(TRUE_CAR["max_steering_rad"])) < 0.5


def test_a_lane_too_short_is_refused_before_moving() -> None:
    """The wall ahead 4 m away: the runs need more, so the car never moves, and the outcome
    says how much it needs and how much it sees."""
    short = merge_tables(LANE, {"walls": [{"points": [[-3.0, 0.8], [4.0, 0.8]]},
                                          {"points": [[-3.0, -0.8], [4.0, -0.8]]},
                                          {"points": [[4.0, -0.8], [4.0, 0.8]]}]})
    cal, sim = calibrate_lockstep(parse_scenario(short), BASE)
    print(cal.outcome)
    assert cal.failed and cal.outcome.startswith("needs ") and "free ahead of the bumper" in cal.outcome
    assert "sees 3.79 m" in cal.outcome and sim.travel_m < 0.01 and cal.estimates() == []


def test_a_wall_beyond_the_lidars_range_is_named_as_out_of_range() -> None:
    """The lane's end wall 14 m ahead, past the 10 m to which a UST-10LX sees a white wall:
    the beams straight ahead have no echo. The car never moves, and the outcome says that the
    wall is out of range, not that there is none."""
    far = merge_tables(LANE, {"walls": [{"points": [[-3.0, 0.8], [14.0, 0.8]]},
                                        {"points": [[-3.0, -0.8], [14.0, -0.8]]},
                                        {"points": [[14.0, -0.8], [14.0, 0.8]]}]})
    cal, sim = calibrate_lockstep(parse_scenario(far), BASE)
    print(cal.outcome)
    assert cal.failed and cal.outcome.startswith("sees no wall ahead")
    assert "beyond the lidar's range" in cal.outcome and "none seen" not in cal.outcome
    assert sim.travel_m < 0.01 and cal.estimates() == []


def test_steering_needs_a_wall_beside() -> None:
    no_left_wall = merge_tables(LANE, {"walls": LANE["walls"][1:]})  # the first is the left
    cal, sim = calibrate_lockstep(parse_scenario(no_left_wall), BASE)
    assert cal.failed and cal.outcome.startswith("needs a straight wall on the left")
    assert sim.travel_m < 0.01
    # Speed and braking alone need only the wall ahead.
    cal, _ = calibrate_lockstep(parse_scenario(no_left_wall), BASE, phases=("speed", "brake"))
    assert cal.outcome == "done" and {e.key for e in cal.estimates()} == {
        "actuation.speed_to_erpm_gain", "actuation.duty_per_mps", "safety.max_accel_mps2",
        "safety.brake_decel_mps2", "safety.actuation_delay_s"}


def test_a_gate_stop_ends_the_calibration_braked_with_what_was_measured() -> None:
    """A person steps into the lane 1 m ahead of the bumper during the straight runs: the car
    brakes (the procedure sees the free space shrink as the gate does), the calibration ends
    there, failed, and keeps the steering it had measured."""
    person = {"center": [4.5, 0.0], "radius_m": 0.2, "appear_within_m": 1.0}
    cal, sim = calibrate_lockstep(parse_scenario(merge_tables(LANE, {"obstacles": [person]})), BASE)
    print(cal.outcome)
    assert cal.failed and cal.outcome.startswith("stopped: something entered the lane ahead")
    keys = {e.key for e in cal.estimates()}
    assert {"actuation.steering_to_servo_gain", "actuation.steering_to_servo_offset"} <= keys
    assert not sim.collided and abs(sim.vehicle.state.speed_mps) < 0.05


def table_ii_ends(config: dict[str, Any], lo_mps: float = 1.0,
                  hi_mps: float = 3.0) -> list[tuple[float, int, float, bool]]:
    """Table II's rows from `lo_mps` to `hi_mps` (best preset, one trial) driven by the true car."""
    rows = []
    for job in suite_jobs(1):
        if job.table == "II" and job.preset == "best" and lo_mps <= job.params["speed_mps"] <= hi_mps:
            scenario = parse_scenario(merge_tables(job.scenario, {"vehicle": TRUE_CAR}))
            result = run_scenario(scenario, config)
            rows.append((job.params["speed_mps"], int(job.params["angle_deg"]),
                         result.end_distance_m, result.collided))
    return rows


def in_band(rows: list[tuple[float, int, float, bool]]) -> bool:
    return all(not hit and 0.10 <= end <= 0.50 for _, _, end, hit in rows)


@dataclass(frozen=True)
class HilCalibration:
    """One `racecar calibrate --sim --write --json` run, shared by the tests below."""

    values: dict[str, dict[str, Any]]
    original: str  # the config file before --write
    written: str  # after
    runs: Path  # the [log] folder the calibrating daemon recorded into


@pytest.fixture(scope="module")
def hil_calibration(tmp_path_factory: pytest.TempPathFactory) -> HilCalibration:
    """`racecar calibrate --sim --write --json` (the daemon calibrating through the emulated
    devices, in real time, then the measured values written into a copy of config.toml),
    run once in this process as the command line runs it."""
    tmp = tmp_path_factory.mktemp("hil")
    config = tmp / "config.toml"
    runs = tmp / "runs"
    config.write_text(edited_text((REPO / "config.toml").read_text(),
                                  {"log.enabled": True, "log.folder": str(runs)}))
    original = config.read_text()
    lane = tmp / "calibrate_lane.toml"
    lane.write_text(to_toml(merge_tables(LANE, QUICK)))
    out, err = io.StringIO(), io.StringIO()
    # Module-scoped: before conftest's per-test lock directory, so it takes its own.
    with pytest.MonkeyPatch.context() as env, contextlib.redirect_stdout(out), \
            contextlib.redirect_stderr(err):
        env.setenv(LOCK_DIR_ENV, str(tmp / "lock"))
        code = main(["calibrate", "--sim", str(lane), "--config", str(config), "--write",
                     "--json"])
    assert code == 0, (out.getvalue()[-2000:], err.getvalue()[-3000:])
    return HilCalibration(json.loads(out.getvalue()), original, config.read_text(), runs)


def test_hil_calibration_recovers_the_true_car(hil_calibration: HilCalibration) -> None:
    """Every key with its old value, measurement, uncertainty, samples and the true value;
    each within the issue's bounds of the truth."""
    values = hil_calibration.values
    assert set(values) == set(truth(0.0))
    for key, value in values.items():
        assert set(value) >= {"before", "measured", "uncertainty", "samples", "true"}
        section, name = key.split(".")
        assert value["before"] == BASE[section][name]
    # The true delay is the vehicle's plus how long this machine took to carry the daemon's
    # brakes to the emulated VESC (a few ms here), which `--sim` measures and reports.
    true = {k: v["true"] for k, v in values.items()}
    assert true == {**truth(0.0), "safety.actuation_delay_s": true["safety.actuation_delay_s"]}
    assert 0.0 <= true["safety.actuation_delay_s"] - TRUE_CAR["actuation_delay_s"] < 0.05
    assert_recovered({k: v["measured"] for k, v in values.items()}, true)


def test_hil_write_changes_only_the_measured_lines(hil_calibration: HilCalibration) -> None:
    """`--write`: the diff of the config file is the measured keys' lines, nothing else (every
    comment stays)."""
    cal = hil_calibration
    changed = [d for d in difflib.unified_diff(cal.original.splitlines(), cal.written.splitlines(),
                                               lineterm="", n=0)
               if d[:1] in "+-" and d[:3] not in ("---", "+++")]
    names = {k.split(".")[1] for k in cal.values}
    assert sorted(changed) == sorted(
        [f"-{line}" for line in cal.original.splitlines() if line.split(" = ")[0] in names]
        + [f"+{k.split('.')[1]} = {v['measured']!r}" for k, v in cal.values.items()])


def test_hil_calibration_is_recorded_for_racecar_report(hil_calibration: HilCalibration) -> None:
    """The daemon recorded the calibration like any run: `racecar report` reads it, with the
    brakes of the runs among its stops."""
    (run_file,) = hil_calibration.runs.glob("*.mcap")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["report", str(run_file), "--json"]) == 0
    summary = json.loads(out.getvalue())
    summary = summary[0] if isinstance(summary, list) else summary
    assert summary["stops"] >= 1 and summary["scan_rate"]


def test_table_ii_stops_where_predicted_with_the_hil_values(hil_calibration: HilCalibration) -> None:
    """Table II with the true car: with the written config every row at 1 to 3 m/s ends 0.10
    to 0.50 m from the wall; with the config as shipped it does not."""
    calibrated = tomllib.loads(hil_calibration.written)
    calibrated["log"]["enabled"] = False
    # The config's values fail at 2.5 m/s (0.03 m from the wall; 1 and 1.5 m/s are in the band
    # but for +80 degrees, where the car's servo offset turns it away): that row suffices.
    with_config = table_ii_ends(BASE, lo_mps=2.5, hi_mps=2.5)
    with_measured = table_ii_ends(calibrated)
    print("config's values:  ", [(v, a, round(e, 3), hit) for v, a, e, hit in with_config])
    print("measured values:  ", [(v, a, round(e, 3), hit) for v, a, e, hit in with_measured])
    assert len(with_measured) == 15 and in_band(with_measured)
    assert not in_band(with_config)


def test_only_rejects_an_unknown_part() -> None:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["calibrate", "--only", "speed,yaw"])
    assert code == 2 and err.getvalue().count("\n") == 1
    assert "--only 'speed,yaw'" in err.getvalue()


def test_write_without_tomlkit_is_refused_before_anything_runs(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An install without the calibrate extra (tomlkit cannot be imported). Action: `racecar
    calibrate --sim LANE --write`. Outcome: exit 2 at once with one line naming tomlkit and the
    extra to install, no calibration run (no outcome printed), the config untouched."""
    from racecar.errors import DISTRIBUTION

    monkeypatch.setitem(sys.modules, "tomlkit", None)  # `import tomlkit` raises ImportError
    config = tmp_path / "config.toml"
    config.write_text((REPO / "config.toml").read_text())
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["calibrate", "--sim", str(LANE_PATH), "--config", str(config), "--write"])
    print(err.getvalue())
    assert code == 2 and err.getvalue().count("\n") == 1
    assert "needs tomlkit" in err.getvalue() and f"{DISTRIBUTION}[calibrate]" in err.getvalue()
    assert out.getvalue() == "" and config.read_text() == (REPO / "config.toml").read_text()


def test_ctrl_c_ends_it_braked_with_what_was_measured(tmp_path: Path) -> None:
    """`racecar calibrate` on the bench, its first run under way. Action: SIGINT (Ctrl-C).
    Outcome: the last motor command is a brake, the table is printed (nothing measured yet),
    and it exits 1: not a complete calibration."""
    import asyncio
    import signal

    from bench import Bench, launcher, walls

    async def scenario() -> tuple[int, str, bool]:
        async with Bench(tmp_path, source=walls(left_m=0.8, right_m=0.8, ahead_m=9.8),
                         launcher=launcher("").replace('main(["run"', 'main(["calibrate"')) as bench:
            await bench.wait_for(bench.driving, 10, "the first run")
            await bench.signal(signal.SIGINT)
            code = await bench.exit_code(10)
            return code, bench.log(), bench.braking()

    code, log, braked = asyncio.run(asyncio.wait_for(scenario(), 40))
    assert code == 1 and braked, log
    assert "stopping: signal SIGINT" in log, log
    # The stop's brake is the last decision: a scan pending when the signal came never
    # reaches the procedure (racecar.car.daemon), so the calibration ends as interrupted.
    assert "calibration: interrupted" in log, log
    assert log.rstrip().endswith("key  before  measured  uncertainty  samples"), log


pytestmark = pytest.mark.timeout(180)


def test_on_the_bench_it_drives_only_while_the_dead_man_is_held(tmp_path: Path) -> None:
    """`racecar calibrate` on the bench (the emulated devices, a FIFO joystick, `[joystick]
    enabled`), in a lane long enough. Nothing held: it only brakes. The dead-man held: its
    first run starts (a forward command). Released: it brakes and the calibration ends there,
    exit 1, naming the stop."""
    import asyncio

    from bench import Bench, walls
    from fifo_pad import LAUNCHER
    from test_daemon_joystick import Pad, _config

    from drivers.vesc import SetCurrentBrake
    from racecar.config import BTN_TR

    launcher = LAUNCHER.replace('main(["run"', 'main(["calibrate"')
    assert launcher != LAUNCHER

    async def scenario() -> tuple[int, str]:
        pad = Pad(tmp_path / "pad")
        async with Bench(tmp_path, source=walls(left_m=0.8, right_m=0.8, ahead_m=9.8),
                         config=_config(pad), launcher=launcher) as bench:
            await bench.wait_for(lambda: "armed" in bench.log(), 10, "armed")
            await asyncio.sleep(0.5)
            assert not bench.driving() and isinstance(bench.last_motor(), SetCurrentBrake)
            pad.button(BTN_TR, True)
            await bench.wait_for(bench.driving, 3, "the first run with the dead-man held")
            pad.button(BTN_TR, False)
            await bench.wait_for(bench.braking, 1, "brake on release")
            code = await bench.exit_code(10)
            return code, bench.log()

    code, log = asyncio.run(asyncio.wait_for(scenario(), 40))
    assert code == 1
    assert "calibration: stopped by dead-man released during a run" in log, log
