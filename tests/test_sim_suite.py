"""The lock-step runner and the suite, end to end.

The runner's mechanics are checked with a scripted stand-in for the pipeline (delays,
telemetry, stop counting, collisions); a few representative rows of the seed's suite then run
with the real pipeline, against physics worked by hand; and the command line prints, writes
JSON and plots, and names bad keys.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers.types import Scan, Telemetry
from racecar.config import Config
from racecar.control.command import DriveCommand
from racecar.sim import cli, runner
from racecar.sim.plots import plot_suite
from racecar.sim.scenario import builtin_scenario, parse_scenario
from racecar.sim.suite import Job, SuiteRun, format_suite, run_job, run_suite, suite_jobs

GO = DriveCommand(1.0, 0.0)
HALT = DriveCommand(0.0, 0.0, brake=True, reason="front")


class ScriptedPipeline:
    """Stands in for `Pipeline`: replays `script(n)` for scan n and records what it was given."""

    script: Callable[[int], DriveCommand] = staticmethod(lambda n: GO)
    seen: list[tuple[Scan, Telemetry | None, float]] = []

    def __init__(self, config: Config) -> None:
        type(self).seen = []

    def step(self, scan: Scan, telemetry: Telemetry | None, now_s: float) -> DriveCommand:
        self.seen.append((scan, telemetry, now_s))
        return self.script(len(self.seen) - 1)


@pytest.fixture
def scripted(monkeypatch: pytest.MonkeyPatch) -> Iterator[type[ScriptedPipeline]]:
    monkeypatch.setattr(runner, "Pipeline", ScriptedPipeline)
    yield ScriptedPipeline
    ScriptedPipeline.script = staticmethod(lambda n: GO)


def corridor(duration_s: float = 2.0, wall_x: float = 30.0, **extra: Any) -> dict[str, Any]:
    return {"name": "corridor", "duration_s": duration_s, "seed": 3,
            "drive": {"mode": "straight", "speed_mps": 1.0}, "car": {"pose": [0.0, 0.0, 0.0]},
            "walls": [{"points": [[-1.0, -1.0], [wall_x, -1.0], [wall_x, 1.0], [-1.0, 1.0]]}],
            **extra}


def cruise_speed(t: float) -> float:
    """By hand: GO from t = 0 reaches the wheels at 0.032 s, then +3 m/s^2 until the first-order
    response asks for less (a gap of 3 m/s^2 x 0.1 s = 0.3 m/s, at v = 0.7), then it closes
    the gap exponentially with the 0.1 s time constant."""
    t_linear = 0.032 + 0.7 / 3.0
    if t <= t_linear:
        return 3.0 * max(t - 0.032, 0.0)
    return 1.0 - 0.3 * math.exp(-(t - t_linear) / 0.1)


def test_commands_act_after_processing_and_actuation_delay(scripted: Any) -> None:
    result = runner.run_scenario(parse_scenario(corridor(duration_s=0.5)))
    tr = result.trace
    assert tr.time_s[1] == pytest.approx(0.025) and tr.speed_mps[1] == 0.0  # still in the delay
    # The first command (t = 0) reaches the wheels at 0.002 + 0.03 s; then 3 m/s^2.
    assert tr.speed_mps[2] == pytest.approx(3.0 * (0.05 - 0.032))
    assert result.sim_time_s == pytest.approx(0.5)
    scan = scripted.seen[4][0]
    assert scan.seq == 4 and scan.sensor_time_s == pytest.approx(0.1)
    assert scan.ranges_m.dtype == np.float32 and scan.ranges_m.size == 1081


def test_telemetry_reports_the_true_speed_in_erpm_at_the_poll_rate(scripted: Any) -> None:
    result = runner.run_scenario(parse_scenario(corridor(duration_s=1.0)),
                                 {"actuation": {"speed_to_erpm_gain": 4614.0}})
    polls = {t.host_time_s: t for _, t, _ in scripted.seen if t is not None}
    assert all(abs(t / 0.02 - round(t / 0.02)) < 1e-9 for t in polls)  # 50 Hz
    assert len(polls) == 41  # 41 scans (t = 0 to 1 s), each seeing a newer poll than the last
    for poll_time, telemetry in polls.items():
        assert telemetry.erpm == pytest.approx(4614.0 * cruise_speed(poll_time), abs=1e-6)
    for scan, telemetry, now in scripted.seen:
        assert telemetry is not None and 0.0 <= now - telemetry.host_time_s < 0.02 + 1e-9


def test_stop_events_are_the_rising_edges_of_the_gates_stops(scripted: Any) -> None:
    pattern = "GGSSSGGGSGGG"
    scripted.script = staticmethod(lambda n: HALT if pattern[n % len(pattern)] == "S" else GO)
    result = runner.run_scenario(parse_scenario(corridor(duration_s=0.025 * 23)))
    assert result.safety_stops == 4  # 24 scans: S-runs start at scans 2, 8, 14 and 20
    assert result.trace.stop.sum() == 8


def test_a_car_driven_into_a_wall_collides_at_the_predicted_speed(scripted: Any) -> None:
    # Straight at 1 m/s into a wall 2.21 m ahead of the lidar: the bumper has 2.0 m to go.
    result = runner.run_scenario(parse_scenario(corridor(duration_s=5.0, wall_x=2.21)))
    assert result.collided and result.end_distance_m == 0.0 and not result.stopped
    assert result.impact_speed_mps == pytest.approx(1.0, abs=1e-6)
    # By hand (see cruise_speed): 0.7^2 / 6 m while accelerating at the limit, then the
    # exponential phase covers tau - 0.3 x 0.1 (1 - e^(-tau / 0.1)) in tau, ~ tau - 0.03.
    tau = 2.0 - 0.7**2 / 6.0 + 0.03
    assert result.sim_time_s == pytest.approx(0.032 + 0.7 / 3.0 + tau, abs=0.0015)
    assert result.min_clearance_m == 0.0


def test_runs_are_deterministic_for_a_seed() -> None:
    demo = builtin_scenario()
    a, b = runner.run_scenario(demo), runner.run_scenario(demo)
    same = {k: v for k, v in a.as_dict().items() if k != "wall_time_s"}
    assert same == {k: v for k, v in b.as_dict().items() if k != "wall_time_s"}
    np.testing.assert_array_equal(a.trace.x_m, b.trace.x_m)
    other = runner.run_scenario(parse_scenario({**demo_table(), "seed": 2}))
    assert not np.array_equal(a.trace.command_steering_rad, other.trace.command_steering_rad)


def demo_table() -> dict[str, Any]:
    import tomllib
    from importlib import resources

    return tomllib.loads(resources.files("racecar.sim").joinpath("scenarios", "demo.toml")
                         .read_text())


def pick(jobs: list[Job], table: str, preset: str, **params: float) -> Job:
    return next(j for j in jobs if j.table == table and j.preset == preset
                and all(j.params.get(k) == v for k, v in params.items()))


@pytest.fixture(scope="module")
def jobs() -> list[Job]:
    return suite_jobs(trials=1)


def test_suite_has_every_row_of_the_report(jobs: list[Job]) -> None:
    assert len(jobs) == 2 * (6 + 30 + 12)
    assert {j.seed_value for j in jobs if j.table == "I"} >= {0.9986, 0.9157}
    assert pick(jobs, "II", "seed", speed_mps=1.5, angle_deg=0).seed_value == 0.12
    assert pick(jobs, "III", "best", speed_mps=4.0, appear_m=1.0).seed_value == 0.03
    assert len(suite_jobs(trials=3)) == 2 * (6 + 3 * 42)


def test_seed_flat_stopping_distance_hits_the_wall_at_4_mps_where_physics_stops(
        jobs: list[Job]) -> None:
    seed = run_job(pick(jobs, "II", "seed", speed_mps=4.0, angle_deg=0), {})
    best = run_job(pick(jobs, "II", "best", speed_mps=4.0, angle_deg=0), {})
    # 0.85 m + 0.25 m is less than the 1.55 m a 4 m/s car needs at 6 m/s^2 (seed-notes).
    assert seed.result.collided and seed.result.impact_speed_mps > 1.0
    assert not best.result.collided and best.result.stopped
    row = best.as_dict()
    assert row["table"] == "II" and row["preset"] == "best" and row["angle_deg"] == 0
    assert row["seed_value"] == 0.11 and row["score"] is None and row["trial"] == 0


def test_a_person_too_close_to_stop_for_is_hit_no_faster_than_physics_allows(
        jobs: list[Job]) -> None:
    run = run_job(pick(jobs, "III", "best", speed_mps=4.0, appear_m=1.0), {})
    r = run.result
    assert r.collided  # 4 m/s needs ~1.5 m: no controller stops in 1.0 m
    # Even braking at the very instant the person appears (no wait for a scan) leaves
    # v^2 = 4^2 - 2 * 6 * (1.0 - 4 * 0.032) at the person.
    lowest = math.sqrt(4.0**2 - 2 * 6.0 * (1.0 - 4.0 * 0.032))
    assert lowest - 0.02 <= r.impact_speed_mps < 4.0


@pytest.fixture(scope="module")
def few_rows(jobs: list[Job]) -> list[SuiteRun]:
    """One row of each table with both presets, run in two worker processes."""
    chosen = [pick(jobs, "I", p, speed_mps=1.5) for p in ("seed", "best")]
    chosen += [pick(jobs, "II", p, speed_mps=2.5, angle_deg=45) for p in ("seed", "best")]
    chosen += [pick(jobs, "III", p, speed_mps=1.0, appear_m=1.5) for p in ("seed", "best")]
    runs = run_suite({}, chosen, workers=2)
    assert [r.job for r in runs] == chosen  # in order
    return runs


def test_suite_runs_in_workers_and_prints_the_report_beside_each_row(
        few_rows: list[SuiteRun]) -> None:
    runs = few_rows
    text = format_suite(runs)
    left_fast = next(line for line in text.splitlines() if line.startswith("Left Side Fast"))
    assert "0.9415" in left_fast and f"{runs[1].result.score:.4f}" in left_fast
    assert any(line.split()[:3] == ["1.000", "1.500", "0.110"] for line in text.splitlines())
    assert runs[1].result.score is not None and 0.0 < runs[1].result.score <= 1.0
    assert any(line.split()[:3] == ["2.500", "45", "0.140"] for line in text.splitlines())


def test_suite_figures_are_written(few_rows: list[SuiteRun], tmp_path: Path) -> None:
    written = plot_suite(few_rows, tmp_path)
    assert [p.name for p in written] == [
        "table_i.png", "table_i_paths.png", "table_ii.png", "table_ii_paths.png",
        "table_iii.png", "table_iii_paths.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" and p.stat().st_size > 10_000 for p in written)


def cli_args(**kw: Any) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    argv = [str(kw.pop("scenario"))] if "scenario" in kw else []
    for key, value in kw.items():
        argv += [f"--{key}"] + ([] if value is True else [str(value)])
    return parser.parse_args(argv)


def test_cli_runs_a_file_as_json_and_plots_it(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "short.toml"
    path.write_text('name = "short"\nduration_s = 1.0\n[car]\npose = [0.0, 0.0, 0.0]\n'
                    '[drive]\nmode = "straight"\nspeed_mps = 0.5\n'
                    '[[walls]]\npoints = [[-1.0, 1.0], [10.0, 1.0], [10.0, -1.0], [-1.0, -1.0]]\n')
    assert cli.run(cli_args(scenario=path, json=True, plot=tmp_path / "out")) == 0
    out = capsys.readouterr()
    result = json.loads(out.out)
    assert result["name"] == "short" and result["sim_time_s"] == 1.0
    assert set(result) >= {"collided", "impact_speed_mps", "min_clearance_m", "end_distance_m",
                           "stopped", "score", "mean_abs_error_m", "safety_stops", "wall_time_s"}
    png = tmp_path / "out" / "short.png"
    assert png.read_bytes()[:4] == b"\x89PNG" and str(png) in out.err


def test_cli_names_the_bad_key_and_exits_2(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\nduration_s = 1.0\n[drive]\nspeed_mps = "fast"\n')
    assert cli.run(cli_args(scenario=path)) == 2
    assert "drive.speed_mps" in capsys.readouterr().err
