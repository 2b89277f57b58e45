"""How much faster than real time the lock-step simulator runs (goal: 50x).

A 1081-beam UST-10LX at 40 Hz, the `best` preset following a gently wavy left wall made of 10,
50 or 200 segments at 1.5 m/s for 20 simulated seconds. Each case is run three times and the
fastest counts (the others pay for cold caches and other processes). The share of the time
spent inside the control pipeline (the daemon's code, not the simulator's) is printed too.

    .venv/bin/python benchmarks/sim_speed.py

The last line is JSON: {"segments": {"10": factor, ...}, "pipeline_share": {...}}.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np

from racecar.pipeline import Pipeline
from racecar.sim import runner
from racecar.sim.scenario import parse_scenario

SEGMENTS = (10, 50, 200)
REPEATS = 3
DURATION_S = 20.0


def scenario(segments: int) -> dict[str, Any]:
    x = np.linspace(-2.0, 40.0, segments + 1)
    wall = np.column_stack([x, 0.5 + 0.05 * np.sin(x)]).tolist()
    return {"name": f"{segments} segments", "duration_s": DURATION_S, "lidar": "UST-10LX",
            "preset": "best", "car": {"pose": [0.0, 0.0, 0.0]}, "walls": [{"points": wall}],
            "drive": {"mode": "wall_follow", "side": "left", "speed_mps": 1.5}}


class TimedPipeline(Pipeline):
    """The real pipeline, with the time spent in `step` added up."""

    spent_s = 0.0

    def step(self, *args: Any) -> Any:
        started = time.perf_counter()
        try:
            return super().step(*args)
        finally:
            TimedPipeline.spent_s += time.perf_counter() - started


def main() -> None:
    runner.Pipeline = TimedPipeline  # type: ignore[misc]  # timing only; same behaviour
    factors, shares = {}, {}
    print(f"lock-step, 1081 beams at 40 Hz, {DURATION_S:g} s simulated, best of {REPEATS}")
    for n in SEGMENTS:
        sc = parse_scenario(scenario(n))
        best_wall, best_share = float("inf"), 0.0
        for _ in range(REPEATS):
            TimedPipeline.spent_s = 0.0
            result = runner.run_scenario(sc)
            if result.wall_time_s < best_wall:
                best_wall = result.wall_time_s
                best_share = TimedPipeline.spent_s / best_wall
        factors[str(n)] = round(DURATION_S / best_wall, 1)
        shares[str(n)] = round(best_share, 2)
        print(f"{n:4d} wall segments: {factors[str(n)]:6.1f}x real time "
              f"({best_wall * 1000 / (DURATION_S * 40):.3f} ms per scan, "
              f"{best_share:.0%} of it in the pipeline)")
    print(json.dumps({"segments": factors, "pipeline_share": shares}))


if __name__ == "__main__":
    main()
