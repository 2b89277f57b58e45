"""The rehearsal (`racecar.rehearsal`, `[daemon] rehearse_lead_s`): the step run once more on
the last scan before the next is due, for the caches. Scenarios: what the car does with and
without it, a rehearsal that fails, its timing, and the daemon braking for an obstacle with it
on. Its speed is the benchmark's to show (`benchmarks/e2e_latency.py --together`), not a test's.
"""

from __future__ import annotations

import asyncio
import logging
import math
import signal
import time
from pathlib import Path

import pytest

from bench import Bench, Switchable, walls
from drivers.types import Telemetry
from racecar.config import parse_config
from racecar.pipeline import Pipeline
from racecar.rehearsal import Rehearsal
from synthetic_scans import wall, world_scan

PERIOD_S = 0.025
CONFIG = {"preset": "best", "daemon": {"rehearse_lead_s": 0.002}}


def run(coro):  # type: ignore[no-untyped-def]
    return asyncio.run(asyncio.wait_for(coro, 30))


async def until(condition, timeout_s: float = 3.0) -> None:  # type: ignore[no-untyped-def]
    async with asyncio.timeout(timeout_s):
        while not condition():
            await asyncio.sleep(0.001)


def test_a_rehearsed_run_drives_exactly_as_one_without() -> None:
    """Scenario: 60 scans of a left wall that comes nearer and turns, stepped by two pipelines
    of one config; one of them is rehearsed on each scan before the next (its own pipeline
    stepping the same scan again). Outcome: the same commands, bit for bit, and 60 rehearsals:
    the rehearsal shares no state with the pipeline that drives."""
    config = parse_config(CONFIG)

    async def scenario() -> tuple[list[object], list[object], int]:
        plain, rehearsed = Pipeline(config), Pipeline(config)
        rehearsal = Rehearsal(config)
        ours, theirs = [], []
        for i in range(60):
            t = i * PERIOD_S
            scan = world_scan([wall(0.8 - 0.004 * i, math.radians(0.3 * i))], time_s=t, seq=i)
            telemetry = Telemetry(2000.0 + 20 * i, 0.1, 11.1, 2.0, 1.0, 30.0, 30.0, 0, 0, 0, t)
            ours.append(plain.step(scan, telemetry, t))
            theirs.append(rehearsed.step(scan, telemetry, t))
            done = rehearsal.rehearsals
            rehearsal.after_step(scan, telemetry, time.monotonic() + 0.002)  # due at once
            await until(lambda: rehearsal.rehearsals > done)
        return ours, theirs, rehearsal.rehearsals

    ours, theirs, rehearsals = run(scenario())
    assert theirs == ours
    assert rehearsals == 60


def test_a_rehearsal_that_fails_ends_the_rehearsals_and_nothing_else(
        caplog: pytest.LogCaptureFixture) -> None:
    """Scenario: the rehearsal's step raises. Outcome: the error is logged once, the loop
    sees no exception, and no rehearsal is armed after it."""
    config = parse_config(CONFIG)
    scan = world_scan([wall(0.6, 0.0)])

    class Broken(Pipeline):
        def step(self, *args: object, **kwargs: object) -> object:  # type: ignore[override]
            raise RuntimeError("a bug in the step")

    async def scenario() -> tuple[Rehearsal, list[object]]:
        loop_errors: list[object] = []
        asyncio.get_running_loop().set_exception_handler(lambda _l, c: loop_errors.append(c))
        rehearsal = Rehearsal(config)
        rehearsal._pipeline = Broken(config)
        for _ in range(3):
            rehearsal.after_step(scan, None, time.monotonic())
            await asyncio.sleep(0.02)
        return rehearsal, loop_errors

    with caplog.at_level(logging.ERROR, logger="racecar.rehearsal"):
        rehearsal, loop_errors = run(scenario())
    assert loop_errors == []
    assert rehearsal.rehearsals == 0
    assert [r.getMessage() for r in caplog.records] == ["rehearsal failed; no more rehearsals"]


def test_a_rehearsal_waits_for_its_time_and_a_cancel_stops_it() -> None:
    """Scenario: a rehearsal armed for 20 ms before a scan due in 0.2 s; another armed, then
    cancelled. Outcome: the first has not run 0.1 s on (a late loop only delays it further)
    and runs by the time the scan is due; the cancelled one never runs."""
    config = parse_config({"preset": "best", "daemon": {"rehearse_lead_s": 0.02}})
    scan = world_scan([wall(0.6, 0.0)])

    async def scenario() -> tuple[int, int, int]:
        rehearsal = Rehearsal(config)
        rehearsal.after_step(scan, None, time.monotonic() + 0.2)
        await asyncio.sleep(0.1)
        early = rehearsal.rehearsals
        await until(lambda: rehearsal.rehearsals == 1)
        on_time = rehearsal.rehearsals
        rehearsal.after_step(scan, None, time.monotonic() + 0.03)
        rehearsal.cancel()
        await asyncio.sleep(0.1)
        return early, on_time, rehearsal.rehearsals

    early, on_time, after_cancel = run(scenario())
    assert (early, on_time, after_cancel) == (0, 1, 1)


def test_the_daemon_with_rehearsals_brakes_for_an_obstacle(tmp_path: Path) -> None:
    """Scenario: the real daemon on the bench with `rehearse_lead_s` = 2 ms, driving straight
    at 1 m/s; a wall appears 0.3 m ahead. Outcome: a brake that holds, as without rehearsals
    (test_daemon), and the daemon's exit line counts the steps it rehearsed."""

    async def scenario() -> tuple[float, str]:
        source = Switchable(walls(left_m=0.5, ahead_m=8.0))
        config = {"drive": {"mode": "straight", "speed_mps": 1.0},
                  "daemon": {"rehearse_lead_s": 0.002}}
        async with Bench(tmp_path, source=source, config=config) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            await asyncio.sleep(0.3)
            source.source = walls(left_m=0.5, ahead_m=0.3)
            took = await bench.wait_for(bench.braking, 2, "brake for the obstacle")
            await asyncio.sleep(0.3)
            assert bench.braking(), "the stop must hold while the obstacle is there"
            await bench.signal(signal.SIGTERM)
            assert await bench.exit_code() == 0, bench.log()
            return took, bench.log()

    took, log = run(scenario())
    print(f"obstacle ahead with rehearsals: first brake after {took * 1e3:.0f} ms")
    assert took < 3 * PERIOD_S + 0.5  # test_daemon's bound: the stale time and slack
    rehearsed = [line for line in log.splitlines() if "rehearsals:" in line]
    assert len(rehearsed) == 1 and int(rehearsed[0].rsplit(" ", 1)[1]) >= 10, log
