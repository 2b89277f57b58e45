"""`racecar run` on the bench when the lidar cannot see: the real daemon (a subprocess) against
the emulated Hokuyo and VESC on pseudo-terminals, the sensor's codes on the wire exactly as the
model sends them (`drivers.hokuyo_models.WIRE_CODES`).

A sensor that is blinded (95 % of its steps error codes: dirt, interference, a dazzling light)
or whose window is covered (every step the too-near code: tape, a hand) must brake the car
within the stale limit plus one period: 100 ms at 40 Hz. The time from the injection to the
first brake frame the emulated VESC receives is measured and printed; the 100 ms goal is
asserted with this machine's lateness in the same run allowed, measured from the same traffic
as the HIL suite measures it: how much longer than a period the emulated sensor took to send a
scan, up to the brake, plus the slowest the daemon was to answer a healthy scan with a motor
frame before the injection (a faulty scan gets no drive command: the time to its answer is
the outcome itself, not lateness).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from bench import Bench, walls

from drivers.emulated.hokuyo import EmulatedHokuyo, RangeSource
from drivers.hokuyo_models import MODELS
from drivers.vesc import SetCurrentBrake

MODEL = "UST-10LX"
PERIOD_S = MODELS[MODEL].scan_period_s
GOAL_S = 3 * PERIOD_S + PERIOD_S  # the default stale limit (3 periods) plus one period
HEALTHY_S = 0.5  # driving measured before the injection, for the lateness

FAULTS: dict[str, Callable[[EmulatedHokuyo], None]] = {
    "95 % error codes": lambda hokuyo: hokuyo.drop_points(0.95),
    "window covered": lambda hokuyo: hokuyo.cover_window(),
}


class TimedSource:
    """A range source that notes when the emulated sensor takes each scan (it sends it at once)."""

    def __init__(self, source: RangeSource) -> None:
        self._source = source
        self.emitted_s: list[float] = []

    def __call__(self, sensor_time_s: float) -> np.ndarray:
        self.emitted_s.append(asyncio.get_running_loop().time())
        return self._source(sensor_time_s)


def lateness_s(emitted: np.ndarray, healthy: np.ndarray, motor_s: np.ndarray) -> float:
    """How late this machine was: the longest gap between two `emitted` scans beyond one
    period, plus the longest wait from a `healthy` scan to the next motor frame the VESC got."""
    gap = float(np.diff(emitted).max(initial=0.0)) - PERIOD_S
    after = np.searchsorted(motor_s, healthy)
    answered = after < motor_s.size
    response = float((motor_s[after[answered]] - healthy[answered]).max(initial=0.0))
    return max(0.0, gap) + response


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_a_sensor_that_cannot_see_brakes_within_the_stale_limit_and_a_period(
        tmp_path: Path, fault: str) -> None:
    """Scenario: driving at 1 m/s along a wall; then the sensor sends 95 % error codes, or its
    window is covered. Outcome: a brake arrives and holds; it arrived within 100 ms of the
    injection, this machine's lateness allowed."""
    source = TimedSource(walls(MODEL, left_m=0.5, ahead_m=5.0))

    async def scenario() -> tuple[float, float, float]:
        async with Bench(tmp_path, model=MODEL, source=source,
                         config={"drive": {"speed_mps": 1.0}}) as bench:
            loop = asyncio.get_running_loop()
            await bench.wait_for(bench.driving, 5, "driving")
            await asyncio.sleep(HEALTHY_S)
            await bench.wait_for(bench.driving, 5, "driving before the fault")
            injected = loop.time()
            FAULTS[fault](bench.hokuyo)
            await bench.wait_for(bench.braking, 2, f"brake after {fault}")
            await asyncio.sleep(0.3)
            assert bench.braking(), f"the car must stay braked while the fault lasts ({fault})"
            assert bench.proc is not None and bench.proc.returncode is None
            motor = bench.motor_commands_since(injected - HEALTHY_S)
        braked = next(t for t, c in motor if t >= injected and isinstance(c, SetCurrentBrake))
        emitted = np.array([t for t in source.emitted_s if injected - HEALTHY_S <= t <= braked])
        first_faulty = emitted[emitted >= injected][0]
        late = lateness_s(emitted, emitted[emitted < injected], np.array([t for t, _ in motor]))
        return braked - injected, first_faulty - injected, late

    took, first_faulty, late = asyncio.run(asyncio.wait_for(scenario(), 30))
    print(f"{fault}: first brake frame {took * 1e3:.0f} ms after the injection (first faulty "
          f"scan after {first_faulty * 1e3:.0f} ms); this machine up to {late * 1e3:.0f} ms late")
    assert took <= GOAL_S + late
