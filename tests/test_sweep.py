"""`racecar sweep`: the same seed gives the same runs whatever runs them (this process, a process
pool, a Dask cluster), the bound it states is the exact binomial one, and a preventable
collision it finds is replayed by the `racecar sim` command it prints.

The runs themselves and the judge's verdicts are tests/test_safety_sweep.py's; here they are
kept to a handful, enough that every family is in the comparison.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import shlex

import pytest

from racecar import cli
from racecar.config import parse_config
from racecar.errors import EXIT_CONFIG, EXIT_FAILURE, ConfigError
from racecar.sweep import runner as sweep_runner
from racecar.sweep.cli import with_settings
from racecar.sweep.families import draw_cases, family_counts, make_cases, make_open_cases
from racecar.sweep.runner import Progress, config_table, run_sweep
from racecar.sweep.summary import upper_bound_95

BEST = parse_config({"preset": "best"})


def test_the_sweep_draws_the_readme_s_cases_in_its_order() -> None:
    # Every family, 13 runs: the benchmark's first 10 obstacle and wall-following cases, then
    # its first 3 open-space ones numbered after them (--count 10 --open 3).
    drawn = draw_cases(13, seed=1)
    expected = make_cases(10, seed=1) + make_open_cases(3, seed=1, first=10)
    assert [c.table for c in drawn] == [c.table for c in expected]
    assert [c.index for c in drawn] == list(range(13))
    # The obstacle family alone: the same scenarios, the wall-following indices left unused.
    alone = draw_cases(9, seed=1, families=["obstacle"])
    assert [c.index for c in alone] == [0, 1, 2, 3, 4, 5, 6, 10, 11]
    assert alone[7].table == make_cases(12, seed=1)[10].table
    assert family_counts(20000, ["obstacle", "wall_follow", "open"]) == {
        "obstacle": 10769, "wall_follow": 4616, "open": 4615}
    with pytest.raises(ConfigError, match="families: walls"):
        draw_cases(5, seed=1, families=["walls"])


def test_same_seed_same_rows_in_process_in_a_pool_and_on_a_dask_cluster() -> None:
    distributed = pytest.importorskip("distributed")
    # 3 runs, one of each family (obstacle, wall-following, open space), seed 5.
    here = run_sweep(BEST, count=3, seed=5, workers=1)
    pool = run_sweep(BEST, count=3, seed=5, workers=2)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        dask = run_sweep(BEST, count=3, seed=5, cluster=cluster.scheduler_address)
    assert {r["family"] for r in here.rows} == {"obstacle", "wall_follow", "open"}
    assert pool.rows == here.rows
    assert dask.rows == here.rows
    # ... and the summary differs only in the time it took.
    untimed = [{k: v for k, v in r.summary.items() if k != "wall_s"} for r in (here, pool, dask)]
    assert untimed[0] == untimed[1] == untimed[2]
    # A row holds the scenario, so the run can be replayed from it alone.
    assert here.rows[0]["scenario"] == draw_cases(3, seed=5)[0].table
    assert [r["index"] for r in here.rows] == sorted(r["index"] for r in here.rows)


def test_a_cluster_that_cannot_be_reached_is_a_config_error(monkeypatch) -> None:
    pytest.importorskip("distributed")
    monkeypatch.setattr(sweep_runner, "CONNECT_TIMEOUT_S", 0.5)
    with pytest.raises(ConfigError, match="cannot reach its scheduler"):
        run_sweep(BEST, count=1, seed=1, cluster="tcp://127.0.0.1:9")


def test_the_bound_is_the_exact_one_sided_clopper_pearson_bound() -> None:
    # None in N: 1 - 0.05^(1/N), just under the rule of three's 3/N.
    assert math.isclose(upper_bound_95(0, 20000), 1 - 0.05 ** (1 / 20000))
    assert 2.99 / 20000 < upper_bound_95(0, 20000) < 3 / 20000
    # k in n: the rate at which k or fewer happen 5 % of the time (the binomial sum, directly).
    for k, n in ((1, 10), (3, 2000), (40, 20000)):
        p = upper_bound_95(k, n)
        cdf = sum(math.comb(n, j) * p**j * (1 - p) ** (n - j) for j in range(k + 1))
        assert math.isclose(cdf, 0.05, rel_tol=1e-6), (k, n, p)
    assert math.isclose(upper_bound_95(1, 10), 0.3942, abs_tol=1e-4)  # the tables' value
    assert upper_bound_95(10, 10) == 1.0


def test_the_config_goes_to_the_workers_whole() -> None:
    for preset in ("seed", "best"):
        config = parse_config({"preset": preset})
        again = parse_config(config_table(config))
        assert dataclasses.replace(again, preset=config.preset) == config


def test_set_overrides_keys_and_refuses_the_ones_a_preset_owns() -> None:
    table = with_settings({"preset": "custom"}, ["safety.straight_escape=false",
                                                 "steering.law = \"pid\""])
    config = parse_config(table)
    assert config.safety.straight_escape is False and config.steering.law.value == "pid"
    assert parse_config(with_settings({}, ["lidar.detection_range_m=0.3"])
                        ).lidar.detection_range_m == 0.3  # not the preset's: allowed with best
    with pytest.raises(ConfigError, match="safety.straight_escape: set by preset best"):
        with_settings({}, ["safety.straight_escape=false"])
    with pytest.raises(ConfigError, match="safety.x = maybe: not a TOML value"):
        with_settings({"preset": "custom"}, ["safety.x=maybe"])
    with pytest.raises(ConfigError, match="must be KEY=VALUE"):
        with_settings({}, ["safety.straight_escape"])


def test_progress_is_a_bar_on_a_terminal_and_ten_lines_in_a_log() -> None:
    log = io.StringIO()
    bar = Progress(1000, log)
    for done in range(10, 1001, 10):
        bar(done)
    lines = log.getvalue().splitlines()
    assert len(lines) == 10 and lines[-1].startswith("sweep: 1000/1000 runs")
    controller, terminal = os.openpty()
    with os.fdopen(terminal, "w") as tty:
        bar = Progress(100, tty)
        bar(50)
        bar(100)
    raw = b""
    while True:  # all that was written: the terminal side is closed, so this ends in EIO
        try:
            data = os.read(controller, 4096)
        except OSError:
            break
        if not data:
            break
        raw += data
    os.close(controller)
    shown = raw.decode()
    assert shown.startswith("\r[" + "#" * 15 + "." * 15 + "] 50/100 runs")
    assert "\r[" + "#" * 30 + "] 100/100 runs" in shown


def test_a_preventable_collision_is_replayed_by_the_command_printed(tmp_path, capsys) -> None:
    # The seed preset's flat 0.85 m stop above 1.5 m/s hits run 4 (3.7 m/s, in the path).
    rows = tmp_path / "rows.jsonl"
    code = cli.main(["sweep", "--preset", "seed", "--families", "obstacle", "--count", "5",
                     "--seed", "1", "--workers", "1", "--out", str(rows), "--json"])
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert code == EXIT_FAILURE
    assert summary["runs"] == 5 and summary["collisions_preventable"] >= 1
    assert summary["bound_95"] == upper_bound_95(summary["collisions_preventable"], 5)
    lines = [json.loads(line) for line in rows.read_text().splitlines()]
    assert [r["index"] for r in lines] == [0, 1, 2, 3, 4]
    commands = [line.split(": ", 1)[1] for line in captured.err.splitlines()
                if line.startswith("preventable collision (run 4")]
    assert commands, captured.err
    assert cli.main([*shlex.split(commands[0])[1:], "--json"]) == 0
    replay = json.loads(capsys.readouterr().out)
    assert replay["collided"] and replay["impact_speed_mps"] == lines[4]["impact_speed_mps"]


def test_a_bad_set_is_exit_2_naming_the_key(capsys) -> None:
    assert cli.main(["sweep", "--count", "1", "--set", "safety.no_such_key=1",
                     "--preset", "custom"]) == EXIT_CONFIG
    assert "safety.no_such_key" in capsys.readouterr().err
