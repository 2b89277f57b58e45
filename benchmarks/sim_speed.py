"""How much faster than real time the lock-step simulator runs (goal: 50x).

A 1081-beam UST-10LX at 40 Hz, the `best` preset following a gently wavy left wall made of 10,
50 or 200 segments at 1.5 m/s for 20 simulated seconds; then the same on a map (a scenario's
`map`): a 1700 x 1300 cell race track at 5 cm (85 x 65 m, a wavy ring about 2.5 m wide,
written to a temporary folder as a map_server PGM and YAML), following its inner wall. Each case is run three times and the
fastest counts (the others pay for cold caches and other processes). The share of the time
spent inside the control pipeline (the daemon's code, not the simulator's) is printed too.

    .venv/bin/python benchmarks/sim_speed.py     (the map row needs the `maps` extra)

The last line is JSON: {"segments": {"10": factor, ...}, "pipeline_share": {...},
"map": factor, "map_segments": n, "map_vs_50_segments": ratio}: the map's figure and its
speed over the 50-segment wall's, the two run in turn (the machine may be shared).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from racecar.control.pipeline import Pipeline
from racecar.sim import runner
from racecar.sim.grid_map import load_map, save_map
from racecar.sim.scenario import parse_scenario

SEGMENTS = (10, 50, 200)
REPEATS = 3
DURATION_S = 20.0
MAP_CELLS = (1300, 1700)  # rows, cols
MAP_RES_M = 0.05


def scenario(segments: int) -> dict[str, Any]:
    x = np.linspace(-2.0, 40.0, segments + 1)
    wall = np.column_stack([x, 0.5 + 0.05 * np.sin(x)]).tolist()
    return {"name": f"{segments} segments", "duration_s": DURATION_S, "lidar": "UST-10LX",
            "preset": "best", "car": {"pose": [0.0, 0.0, 0.0]}, "walls": [{"points": wall}],
            "drive": {"mode": "wall_follow", "side": "left", "speed_mps": 1.5}}


def track_map(folder: Path) -> dict[str, Any]:
    """Write the benchmark's race track into `folder`; its scenario, on the centre line."""
    rows, cols = MAP_CELLS
    x = (np.arange(cols) + 0.5) * MAP_RES_M
    y = (rows - 0.5 - np.arange(rows))[:, None] * MAP_RES_M
    angle = np.arctan2(y - 32.5, x - 42.5)
    radius = np.hypot((x - 42.5) / 38.0, (y - 32.5) / 28.0)
    centre = 1.0 + 0.06 * np.sin(3.0 * angle) + 0.04 * np.cos(5.0 * angle)
    save_map(folder / "track.yaml", np.abs(radius - centre) >= 1.0 / 30.0, MAP_RES_M, (0.0, 0.0))
    return {"name": "race track map", "duration_s": DURATION_S, "lidar": "UST-10LX",
            "preset": "best", "map": "track.yaml", "car": {"pose": [42.5 + 38.0 * 1.04, 32.5, 90.0]},
            "drive": {"mode": "wall_follow", "side": "left", "speed_mps": 1.5,
                      "desired_distance_m": 1.0}}


def best_runs(*scenarios: Any) -> list[tuple[float, float]]:
    """For each scenario, the fastest of REPEATS runs' wall time and the pipeline's share of
    it; the scenarios take turns, so that a peer sees the same machine."""
    best = [(float("inf"), 0.0)] * len(scenarios)
    for _ in range(REPEATS):
        for i, sc in enumerate(scenarios):
            TimedPipeline.spent_s = 0.0
            wall = runner.run_scenario(sc).wall_time_s
            if wall < best[i][0]:
                best[i] = (wall, TimedPipeline.spent_s / wall)
    return best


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
        ((best_wall, best_share),) = best_runs(parse_scenario(scenario(n)))
        factors[str(n)] = round(DURATION_S / best_wall, 1)
        shares[str(n)] = round(best_share, 2)
        print(f"{n:4d} wall segments: {factors[str(n)]:6.1f}x real time "
              f"({best_wall * 1000 / (DURATION_S * 40):.3f} ms per scan, "
              f"{best_share:.0%} of it in the pipeline)")
    with tempfile.TemporaryDirectory() as folder:
        table = track_map(Path(folder))
        segments = sum(len(w) - 1 for w in load_map("track.yaml", Path(folder)).walls)
        (map_wall, map_share), (peer_wall, _) = best_runs(parse_scenario(table, Path(folder)),
                                                          parse_scenario(scenario(50)))
    map_factor = round(DURATION_S / map_wall, 1)
    ratio = round(peer_wall / map_wall, 2)
    print(f"map {MAP_CELLS[1]} x {MAP_CELLS[0]} cells at {MAP_RES_M * 100:g} cm "
          f"({segments} outline segments): {map_factor:6.1f}x real time "
          f"({map_wall * 1000 / (DURATION_S * 40):.3f} ms per scan, {map_share:.0%} in the "
          f"pipeline); {ratio:.2f}x the speed of the 50-segment wall run in turn with it "
          f"({DURATION_S / peer_wall:.1f}x)")
    print(json.dumps({"segments": factors, "pipeline_share": shares, "map": map_factor,
                      "map_segments": segments, "map_vs_50_segments": ratio}))


if __name__ == "__main__":
    main()
