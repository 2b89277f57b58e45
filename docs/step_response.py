"""Prints the settling table and draws its figure: the approach starts, seed / PID / state law.

    .venv/bin/python docs/step_response.py
    .venv/bin/python docs/step_response.py --fastest   # also the fastest approach at 1.5 m/s

`docs/results.py settling` runs the same and writes the docs' results page from it.

Each start (racecar/sim/scenarios/approach_*.toml) runs with the seed preset, with best as it
was before the state steering law (custom: best's values with `[steering] law = "pid"`) and with
best.
Mean |d - 0.5| over 0-3 s, 3-6 s and after 6 s, and the overshoot past the line, from the
simulator's true lidar-to-wall distance.

`--fastest` searches for the steering that approaches fastest from the 45-degree start at
1.5 m/s, knowing the car and the wall exactly: the simulator's kinematic car (its speed
response, delay and servo slew, the config's servo range), one command per 25 ms scan for
1.5 s, then straight; the least mean |d - 0.5| over 0-3 s with the lidar never more than
50 mm past the line and the car on it and parallel at 3 s. It starts from the best of
"full lock in, straight, full lock out, straight" and moves one command at a time while that
helps: a search, not a proof, but no follower that measures the wall can do better.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from racecar.config import load_config  # noqa: E402
from racecar.control.actuation import steering_range_rad  # noqa: E402
from racecar.sim import plots  # noqa: E402
from racecar.sim.runner import run_scenario  # noqa: E402
from racecar.sim.scenario import builtin_scenario  # noqa: E402
from racecar.sim.vehicle import VehicleParams  # noqa: E402

CONTROLLERS = (("seed", {"preset": "seed"}),
               ("best before (PID)", {"preset": "custom", "steering": {"law": "pid"}}),
               ("best (state law)", {"preset": "best"}))
STARTS = ("approach_45_slow", "approach_45_fast", "approach_20_3mps")
FIGURE = ROOT / "docs" / "results" / "figures" / "step_response.png"


SCAN_S = 0.025
STEP_S = 0.005


def open_loop(commands: np.ndarray, lo: float, hi: float, speed: float = 1.5,
              heading_deg: float = 45.0, duration_s: float = 3.0):
    """One run per row of `commands` (steering per scan, then straight) of the simulator's
    car from rest, the lidar 1.0 m from the wall: mean |lidar error| over the run, the least
    lidar error (negative: past the line) and the rear axle's error and heading at the end."""
    p = VehicleParams()
    a, wheelbase = p.lidar_ahead_of_rear_axle_m, p.wheelbase_m
    rows = commands.shape[0]
    psi = np.full(rows, np.radians(heading_deg))  # toward the wall
    rear = np.full(rows, 0.5 + a * np.sin(psi[0]))
    steer, v = np.zeros(rows), 0.0
    total, least = np.zeros(rows), np.full(rows, np.inf)
    for i in range(round(duration_s / STEP_S)):
        t = i * STEP_S
        if t >= p.actuation_delay_s:
            v += min((speed - v) / p.speed_time_constant_s, p.max_accel_mps2) * STEP_S
        j = int(max(t - p.actuation_delay_s, 0.0) / SCAN_S)
        target = np.clip(commands[:, j], lo, hi) if j < commands.shape[1] else 0.0
        slew = p.max_steering_rate_radps * STEP_S
        steer += np.clip(target - steer, -slew, slew)
        psi += v * np.tan(steer) / wheelbase * STEP_S
        rear -= v * np.sin(psi) * STEP_S
        lidar = rear - a * np.sin(psi)
        total += np.abs(lidar) * STEP_S
        least = np.minimum(least, lidar)
    return total / duration_s, least, rear, psi


def _cost(commands: np.ndarray, lo: float, hi: float) -> np.ndarray:
    mean, least, rear, psi = open_loop(commands, lo, hi)
    # Smooth penalties, so that one command at a time can move off them.
    return mean + 1e3 * (np.maximum(-0.05 - least, 0.0) ** 2 + rear ** 2 + psi ** 2)


def fastest_approach() -> tuple[float, float]:
    """The search of the docstring: (mean |d - 0.5| over 0-3 s, overshoot), in m."""
    config = load_config(ROOT / "config.toml")
    lo, hi = steering_range_rad(config.actuation, np.radians(config.car.max_steering_deg))
    t = np.arange(round(1.5 / SCAN_S)) * SCAN_S
    switches = [(t1, t2, t3) for t1 in np.arange(0.0, 0.5, 0.025)
                for t2 in np.arange(t1, 0.7, 0.025) for t3 in np.arange(t2 + 0.2, 1.5, 0.025)]
    grid = np.array([np.where(t < t1, hi, np.where(t < t2, 0.0, np.where(t < t3, lo, 0.0)))
                     for t1, t2, t3 in switches])
    best = grid[np.argmin(_cost(grid, lo, hi))]
    step = 0.02
    while step > 1e-4:
        tries = np.repeat(best[None], 2 * best.size, axis=0)
        tries[np.arange(best.size), np.arange(best.size)] += step
        tries[best.size + np.arange(best.size), np.arange(best.size)] -= step
        costs = _cost(np.clip(tries, lo, hi), lo, hi)
        if costs.min() < _cost(best[None], lo, hi)[0]:
            best = np.clip(tries[np.argmin(costs)], lo, hi)
        else:
            step /= 2.0
    mean, least, _, _ = open_loop(best[None], lo, hi)
    return float(mean[0]), max(0.0, -float(least[0]))


def settling_table() -> tuple[list[str], list[list[tuple[str, object]]]]:
    """Every start with every controller: the markdown table's lines, and the runs by start
    (for the figure)."""
    lines = ["| start | controller | 0-3 s | 3-6 s | after 6 s | overshoot | stops |",
             "|---|---|---|---|---|---|---|"]
    columns = []
    for start in STARTS:
        runs = []
        for label, config in CONTROLLERS:
            result = run_scenario(builtin_scenario(start), config)
            t, d = result.trace.time_s, result.trace.wall_distance_m
            error = np.abs(d - 0.5)
            means = [error[(t >= a) & (t < b)].mean() for a, b in ((0, 3), (3, 6), (6, np.inf))]
            over = max(0.0, float((0.5 - d).max()))
            lines.append(f"| {result.name} | {label} | {1000 * means[0]:.0f} mm "
                         f"| {1000 * means[1]:.1f} mm | {1000 * means[2]:.1f} mm "
                         f"| {1000 * over:.0f} mm | {result.safety_stops} |")
            runs.append((label, result))
        columns.append(runs)
    return lines, columns


def main() -> None:
    parser = argparse.ArgumentParser(
        description="Run the three approach starts with seed, the PID and the state law; print "
                    "the settling table (markdown) and draw the figure.")
    parser.add_argument("--figure", type=Path, default=FIGURE,
                        help=f"where the figure goes (default {FIGURE.relative_to(ROOT)})")
    parser.add_argument("--fastest", action="store_true",
                        help="also search the fastest approach any steering could make at "
                             "1.5 m/s, knowing the car and the wall exactly")
    args = parser.parse_args()
    lines, columns = settling_table()
    print("\n".join(lines))
    print(plots.plot_step_responses(columns, args.figure))
    if args.fastest:
        mean, over = fastest_approach()
        print(f"fastest approach at 1.5 m/s, 45 deg, open loop: 0-3 s {1000 * mean:.1f} mm, "
              f"overshoot {1000 * over:.0f} mm")


if __name__ == "__main__":
    main()
