"""The host misbehaves under `racecar run`: a clock that jumps, and a CPU too slow for the scan
rate. The real daemon runs as a subprocess (with one part replaced through the bench's
`launcher`) against the emulated devices on ptys; what it does is measured from the emulated
VESC's side. Times are printed (-s) and only bounded generously.
"""

from __future__ import annotations

import asyncio
import json
import re
import signal
import time
from pathlib import Path

import numpy as np
from bench import BRAKED_COMMANDS_PER_HOLD, Bench, Switchable, is_forward, launcher, walls
from mcap.reader import make_reader

from drivers.types import Scan
from racecar.car.supervisor import Health, Supervisor
from racecar.config import DaemonConfig

PERIOD_S = 0.025  # the UST-10LX's scan period
STEP_DELAY_S = 0.06  # more than two scan periods: scans arrive faster than they are handled
STALL_BOUND_S = 3 * PERIOD_S + 0.5  # the stale time, plus scheduling on a loaded machine

SLOW_STEP = launcher(f"""
import time
import racecar.control.pipeline
_step = racecar.control.pipeline.Pipeline.step
def slow_step(self, *args, **kwargs):
    time.sleep({STEP_DELAY_S})  # a host that needs this long per control step
    return _step(self, *args, **kwargs)
racecar.control.pipeline.Pipeline.step = slow_step
""")

# The wall clock jumps an hour ahead 4 s after start, then two hours back at 5.5 s (NTP after a
# boot without an RTC, or a person setting the date): intervals must not notice.
JUMPS_S = (4.0, 5.5)
CLOCK_JUMPS = launcher("""
import time
_real_time, _start = time.time, time.monotonic()
def jumping_time():
    up = time.monotonic() - _start
    return _real_time() + (3600.0 if up > %r else 0.0) - (7200.0 if up > %r else 0.0)
time.time = jumping_time
""" % JUMPS_S)


async def _reaction_s(bench: Bench, source: Switchable) -> float:
    """Put an obstacle 0.3 m ahead, time the brake, take it away, wait to drive again."""
    source.source = walls(left_m=0.5, ahead_m=0.3)
    took = await bench.wait_for(bench.braking, 3, "brake for the obstacle")
    source.source = walls(left_m=0.5, ahead_m=8.0)
    await bench.wait_for(bench.driving, 5, "driving again")
    return took


def test_a_slow_host_drops_old_scans_and_latency_stays_bounded(tmp_path: Path) -> None:
    """Scenario: every control step takes 60 ms, while scans arrive every 25 ms. Action: an
    obstacle appears five times over several seconds. Outcome: the scans in between are
    replaced (newest wins), so the time to brake stays bounded instead of growing with a
    backlog (a queue would fall behind by 35 ms every step: over 2 s after 60 steps)."""

    async def scenario() -> tuple[list[float], int]:
        source = Switchable(walls(left_m=0.5, ahead_m=8.0))
        # A 60 ms step sees a healthy scan every 60 ms, near the 75 ms default stale time: a
        # wider one keeps this machine's own stalls from adding holds to the measurement.
        config = {"drive": {"mode": "straight", "speed_mps": 1.0},
                  "daemon": {"status_period_s": 0.5, "stale_scan_periods": 6.0}}
        async with Bench(tmp_path, source=source, config=config, launcher=SLOW_STEP) as bench:
            await bench.wait_for(bench.driving, 10, "driving")
            reactions = []
            for _ in range(5):
                await asyncio.sleep(0.5)
                reactions.append(await _reaction_s(bench, source))
            replaced = sum(int(n) for n in re.findall(r"\(replaced (\d+)\)", bench.log()))
            return reactions, replaced

    reactions, replaced = asyncio.run(asyncio.wait_for(scenario(), 60))
    print(f"slow host ({STEP_DELAY_S * 1e3:.0f} ms per step): brake after "
          f"{', '.join(f'{r * 1e3:.0f}' for r in reactions)} ms; {replaced} scans replaced")
    assert replaced > 20, "scans that arrive during a step are replaced, not queued"
    # Bounded: the obstacle is seen by the scan after next at worst (two steps and a period),
    # plus a scheduling allowance; a backlog would push the last reactions past seconds.
    bound_s = 2 * STEP_DELAY_S + PERIOD_S + 0.5
    assert max(reactions) < bound_s, reactions


def test_a_wall_clock_jump_changes_nothing(tmp_path: Path) -> None:
    """Scenario: driving straight beside a wall, recording the run. Action: the wall clock
    jumps an hour ahead, then two hours back; then an obstacle appears, then the lidar stalls.
    Outcome: the car drives on through the jumps, brakes for the obstacle and for the stall as
    fast as before them (an interval on the wall clock would stop the car at the first jump,
    or never notice staleness after the second), and the run's log times stay monotonic."""
    runs = tmp_path / "runs"

    async def scenario() -> tuple[list[tuple[float, object]], float, float, float, str]:
        source = Switchable(walls(left_m=0.5, ahead_m=8.0))
        config = {"drive": {"mode": "straight", "speed_mps": 1.0},
                  "log": {"enabled": True, "folder": str(runs), "flush_period_s": 0.1}}
        launched = time.monotonic()  # the daemon's clock starts a little later: jumps are later
        async with Bench(tmp_path, source=source, config=config, launcher=CLOCK_JUMPS) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            before = await _reaction_s(bench, source)
            window_s, first_line = time.monotonic(), len(bench.lines)
            assert window_s - launched < JUMPS_S[0], "the machine is too slow for this scenario"
            await asyncio.sleep(JUMPS_S[1] + 0.6 - (window_s - launched))
            across = bench.motor_commands_since(window_s)
            holds = sum(" held: " in line for line in bench.lines[first_line:])
            after = await _reaction_s(bench, source)
            bench.hokuyo.stall()
            stalled = await bench.wait_for(bench.braking, 2, "brake for the stall")
            await bench.signal(signal.SIGTERM)  # closes the run file
            assert await bench.exit_code() == 0
            return across, holds, before, after, stalled, bench.log()

    across, holds, before, after, stalled, log = asyncio.run(asyncio.wait_for(scenario(), 30))
    driving = sum(1 for _t, c in across if is_forward(c))
    print(f"clock jumps: {driving} of {len(across)} motor commands across them drove "
          f"({holds} holds for this VM's stalls); obstacle brake {before * 1e3:.0f} ms before, "
          f"{after * 1e3:.0f} ms after; stall brake {stalled * 1e3:.0f} ms after")
    # The car drove across the jumps, but for the holds this machine's stalls caused; a
    # wall-clock interval would instead hold it from the first jump to the end of the window
    # (over 80 commands) in one hold, or never.
    braked = len(across) - driving
    assert len(across) > 40 and braked <= BRAKED_COMMANDS_PER_HOLD * holds + 5, log
    assert after < 0.5 and stalled < STALL_BOUND_S, log

    (path,) = sorted(runs.glob("*.mcap"))
    with path.open("rb") as stream:
        times = [m.log_time for _s, ch, m in make_reader(stream).iter_messages(log_time_order=False)
                 if ch.topic == "/scan"]
        stream.seek(0)
        scans = [json.loads(m.data) for _s, ch, m in make_reader(stream).iter_messages()
                 if ch.topic == "/scan"]
    assert all(b >= a for a, b in zip(times, times[1:])), "log times follow the monotonic clock"
    span_s = (times[-1] - times[0]) / 1e9
    assert span_s < 60, f"an hour's jump leaked into the log times ({span_s:.0f} s)"
    assert len(scans) == len(times)


def test_the_supervisor_names_the_moment_the_car_will_be_held() -> None:
    """The daemon's tick sleeps until the next deadline, staleness among them: while armed,
    `stale_at_s` is the last healthy scan plus the stale time, and the verdict holds the car
    just after it; unarmed, there is no such moment."""
    cfg = DaemonConfig()
    sup = Supervisor(cfg, PERIOD_S)
    beams, angles = np.ones(1081), np.linspace(-2.36, 2.36, 1081)
    sup.lidar(True, "streaming")
    sup.vesc(True, "ready")
    assert sup.stale_at_s is None
    t = 0.0
    for _ in range(cfg.healthy_scans_to_arm):
        t += PERIOD_S
        sup.scan(Scan(beams, angles, np.zeros(1081, dtype=np.uint8), t, t), t)
    assert sup.health is Health.ARMED
    stale_at = sup.stale_at_s
    assert stale_at == t + cfg.stale_scan_periods * PERIOD_S
    assert sup.verdict(stale_at).may_drive  # "older than": not yet
    assert not sup.verdict(stale_at + 0.001).may_drive
    assert sup.stale_at_s is None
