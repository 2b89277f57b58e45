"""Time one control step (`Pipeline.step`) on a 270-degree scan of 1081 beams (or others).

The scene is a corridor (left wall 0.5 m away, right wall 1.5 m) with a 5 cm pole ahead-left
and 1 cm of range noise; each preset wall-follows through 64 different scans, each carrying
its own copy of the angle array as a driver might deliver it. Two scenes: `corridor`, a wall
6 m ahead (the usual case), and `corner`, a wall 1.6 m ahead, where the car turns hard and the
gate tests a tight arc (no point there passes the arc test's cheap bounds: its exact part runs
only next to an obstacle, and is not timed here). Each case runs in several rounds and the
round with the lowest median is kept (as `timeit` keeps its best), so other work on this
2-core machine shows up less. Prints the median and 99th percentile per preset and scene, then
one JSON line for scripts.

`--beams 683,1081,1440,4320` repeats it at other beam counts over the same 270 degrees (the
URG-04LX's 683 and a 0.0625-degree 4320 included), to show how the cost grows with the beams;
the JSON's `results` keys are then `preset/scene/beams`.

`--apart-ms 25` sleeps that long before each timed step, as the daemon's steps are a scan period
apart. On this VM that is what the daemon sees: its caches are cold by the next scan, whatever it
did meanwhile (measured 2026-12-20: the `best` step took 74 us back to back, 110 us 0.5 ms apart,
415 us 5 ms apart, 513 us 25 ms apart, and 498 us after 25 ms of busy-waiting instead of sleeping,
so it is the host's other work that empties them, not our process sleeping).

Run: .venv/bin/python benchmarks/control_step.py [--steps N] [--rounds N] [--beams N,N]
     [--presets seed,best] [--apart-ms MS]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time

import numpy as np

from drivers.types import Scan, Telemetry, beams_where
from racecar.config import parse_config
from racecar.control.pipeline import Pipeline

BEAMS = 1081
SCAN_PERIOD_S = 0.025


SCENES = {"corridor": 6.0, "corner": 1.6}  # distance to the wall ahead (m)


def corridor_ranges(angles: np.ndarray, ahead_m: float) -> np.ndarray:
    """Ranges to a left wall y = 0.5, a right wall y = -1.5, a wall ahead, a 5 cm pole."""
    dx, dy = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        hits = [np.where(dy > 0, 0.5 / dy, np.inf), np.where(dy < 0, -1.5 / dy, np.inf),
                np.where(dx > 0, ahead_m / dx, np.inf)]
    cx, cy, radius = 1.5, 0.35, 0.05
    along = dx * cx + dy * cy
    disc = along**2 - (cx * cx + cy * cy - radius * radius)
    with np.errstate(invalid="ignore"):
        hits.append(np.where(disc >= 0, along - np.sqrt(disc), np.inf))
    return np.minimum.reduce(hits)


def make_scans(count: int, ahead_m: float, beams: int = BEAMS) -> list[Scan]:
    rng = np.random.default_rng(0)
    angles = np.linspace(-0.75 * math.pi, 0.75 * math.pi, beams)
    clean = corridor_ranges(angles, ahead_m)
    scans = []
    for i in range(count):
        ranges = (clean + rng.normal(0.0, 0.01, beams)).astype(np.float32)
        valid = np.isfinite(ranges) & (ranges < 30.0)
        scans.append(Scan(ranges, angles.copy(), beams_where(valid), i * SCAN_PERIOD_S, i * SCAN_PERIOD_S, i))
    return scans


def time_preset(preset: str, scans: list[Scan], steps: int,
                apart_s: float = 0.0) -> dict[str, float]:
    pipeline = Pipeline(parse_config({"preset": preset, "drive": {"speed_mps": 1.5}}))
    samples = np.empty(steps)
    for i in range(steps + 200):  # the first 200 steps warm caches and are not counted
        scan = scans[i % len(scans)]
        now = i * SCAN_PERIOD_S
        telemetry = Telemetry(6921.0, 0.1, 11.1, 2.0, 1.0, 30.0, 30.0, 0, 0, 0, now)
        if apart_s and i >= 200:
            time.sleep(apart_s)
        start = time.perf_counter_ns()
        pipeline.step(scan, telemetry, now)
        elapsed = time.perf_counter_ns() - start
        if i >= 200:
            samples[i - 200] = elapsed / 1000.0
    return {"median_us": float(np.median(samples)), "p99_us": float(np.percentile(samples, 99)),
            "reason": str(pipeline.verdict.reason.value or "none")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10000, help="timed steps per round")
    parser.add_argument("--rounds", type=int, default=3, help="rounds per case; best kept")
    parser.add_argument("--beams", default=str(BEAMS), help="comma-separated beam counts")
    parser.add_argument("--presets", default="seed,best", help="comma-separated presets")
    parser.add_argument("--apart-ms", type=float, default=0.0,
                        help="sleep this long before each timed step (a scan period: 25)")
    args = parser.parse_args()
    beam_counts = [int(b) for b in args.beams.split(",")]
    presets = args.presets.split(",")
    results = {}
    for beams in beam_counts:
        for scene, ahead_m in SCENES.items():
            scans = make_scans(64, ahead_m, beams)
            for preset in presets:
                r = min((time_preset(preset, scans, args.steps, args.apart_ms / 1000.0)
                         for _ in range(args.rounds)),
                        key=lambda round_: round_["median_us"])
                key = f"{preset}/{scene}" if beam_counts == [BEAMS] else f"{preset}/{scene}/{beams}"
                results[key] = r
                print(f"{beams:5d} beams {preset:4s} {scene:9s}: median {r['median_us']:7.1f} us, "
                      f"p99 {r['p99_us']:7.1f} us (best of {args.rounds} x {args.steps} steps; "
                      f"last verdict: {r['reason']})")
    print(json.dumps({"benchmark": "control_step", "beams": beam_counts if len(beam_counts) > 1
                      else beam_counts[0], "steps": args.steps, "rounds": args.rounds,
                      "apart_ms": args.apart_ms, "cpus": os.cpu_count(), "python": platform.python_version(),
                      "numpy": np.__version__, "results": results}))


if __name__ == "__main__":
    main()
