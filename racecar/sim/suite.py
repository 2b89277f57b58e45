"""`racecar sim --suite seed`: the lab report's experiments, with both presets, beside its numbers.

This module owns the seed's experiments as scenarios (section 3 and appendix Tables I-III of
the report), the report's figures for each row, running them (in worker processes) and the
tables that put the three side by side. Every scenario goes through `parse_scenario`, so the
suite runs exactly what a scenario file would. It does not draw (`racecar.sim.plots`).

Where the report leaves the set-up open, the choice made here is stated with the row:
- Table I: the car starts at the desired distance, heading 45 degrees away from the wall, in a
  hall 3 m wide and 28 m long (walls all round, so that every beam can return something, as in
  a building); 12 m of travel. Corners: a 2.5 m wide L-shaped hall, the car starting parallel.
- Table II: "3.5 m from the wall" is along the car's path (at 80 degrees a perpendicular 3.5 m
  would need a 20 m run-up); the wall is one side of a 20 m x 24 m room; the car starts at rest.
- Table III: a 3 m wide hall; the person (0.2 m radius) steps into the middle of the path when
  the bumper is `appear_m` from their edge, after a run-up long enough to reach full speed.
  `floor_m` is the least stopping distance with the worst wait for a scan; `least_hit` the
  impact speed no controller can beat (braking from the instant the person appears).
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.hokuyo_models import MODELS
from racecar.sim.runner import RunResult, run_scenario
from racecar.sim.scenario import parse_scenario
from racecar.sim.vehicle import VehicleParams

PRESETS = ("seed", "best")
SPEEDS_MPS = (0.5, 1.0, 1.5, 2.5, 3.5, 4.0)
ANGLES_DEG = (-80, -45, 0, 45, 80)
APPEAR_M = (1.0, 1.5)

# Report, Table I (scores) and appendix Tables II and III (end distances, m).
TABLE_I = (  # name, side, speed m/s, wall shape, desired distance m, report's score
    ("Left Side Slow", "left", 0.5, "straight", 0.5, 0.9986),
    ("Left Side Fast", "left", 1.5, "straight", 0.5, 0.9415),
    ("Right Side Slow", "right", 0.5, "straight", 0.5, 0.9901),
    ("Right Side Fast", "right", 1.5, "straight", 0.5, 0.9158),
    ("Left Concave Slow", "left", 0.5, "concave", 0.5, 0.9537),
    ("Left Convex Slow", "left", 0.5, "convex", 0.25, 0.9157),
)
TABLE_II = dict(zip(((v, a) for v in SPEEDS_MPS for a in ANGLES_DEG), (
    0.23, 0.19, 0.17, 0.18, 0.25,
    0.26, 0.17, 0.16, 0.22, 0.28,
    0.24, 0.18, 0.12, 0.25, 0.28,
    0.17, 0.15, 0.13, 0.14, 0.25,
    0.19, 0.12, 0.11, 0.28, 0.32,
    0.21, 0.13, 0.11, 0.22, 0.29)))
TABLE_III = dict(zip(((v, d) for v in SPEEDS_MPS for d in APPEAR_M), (
    0.17, 0.17, 0.11, 0.11, 0.10, 0.13, 0.10, 0.11, 0.06, 0.11, 0.03, 0.07)))

HALL_WIDTH_M = 3.0
CORNER_HALL_WIDTH_M = 2.5
TABLE_I_TRAVEL_M = 12.0
START_GAP_M = 3.5  # Table II: from the lidar to the wall, along the car's path
PERSON_RADIUS_M = 0.2
SETTLE_S = 2.5  # simulated after the car should have stopped, so a creep would show


@dataclass(frozen=True, slots=True)
class Job:
    """One run of the suite: which row, which preset, which trial, and its scenario table."""

    table: str
    preset: str
    params: Mapping[str, float]  # speed_mps and angle_deg or appear_m
    trial: int
    seed_value: float
    scenario: Mapping[str, Any]


@dataclass(frozen=True, slots=True)
class SuiteRun:
    job: Job
    result: RunResult

    def as_dict(self) -> dict[str, Any]:
        """The run's result keys plus the suite's: table, preset, row parameters, trial, report."""
        j = self.job
        return {**self.result.as_dict(), "table": j.table, "preset": j.preset, **j.params,
                "trial": j.trial, "seed_value": j.seed_value}


def _box(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]


def _scenario(name: str, duration_s: float, pose_deg: Sequence[float], walls: list[Any],
              drive: Mapping[str, Any], preset: str, seed: int,
              obstacles: Sequence[Mapping[str, Any]] = ()) -> dict[str, Any]:
    return {"name": name, "duration_s": round(duration_s, 3), "lidar": "UST-10LX", "seed": seed,
            "preset": preset, "drive": dict(drive), "car": {"pose": list(pose_deg)},
            "walls": [{"points": w} for w in walls], "obstacles": list(obstacles)}


def _table_i_walls(shape: str, side: float, d: float) -> list[list[list[float]]]:
    """The followed wall at distance d on `side` (+1 left), and the rest of the hall."""
    if shape == "straight":
        far = -side * (HALL_WIDTH_M - d)
        return [_box(-3.0, side * d, 25.0, far)]
    w, x, y = CORNER_HALL_WIDTH_M, 5.0, 16.0  # 16 m after the corner: no dead end in sight
    if shape == "concave":  # the wall ahead turns right: an inside corner for a left wall
        return [[[-3.0, d], [x, d], [x, -y], [x - w, -y], [x - w, d - w], [-3.0, d - w],
                 [-3.0, d]]]
    # convex: the followed wall turns away to the left, around an outside corner
    return [[[-3.0, d], [x, d], [x, d + y], [x + w, d + y], [x + w, d - w], [-3.0, d - w],
             [-3.0, d]]]


def suite_jobs(trials: int) -> list[Job]:
    """Every run of the suite: Table I once per preset, Tables II and III `trials` times."""
    vp = VehicleParams()
    jobs = []
    for preset in PRESETS:
        for name, side, v, shape, d, report in TABLE_I:
            sign = 1.0 if side == "left" else -1.0
            heading = -sign * 45.0 if shape == "straight" else 0.0
            travel = TABLE_I_TRAVEL_M + (5.0 if shape != "straight" else 0.0)
            drive = {"mode": "wall_follow", "side": side, "speed_mps": v, "desired_distance_m": d}
            sc = _scenario(name, travel / v, (0.0, 0.0, heading), _table_i_walls(shape, sign, d),
                           drive, preset, seed=1)
            jobs.append(Job("I", preset, {"speed_mps": v}, 0, report, sc))
        for trial in range(trials):
            for (v, angle), report in TABLE_II.items():
                wall_x = START_GAP_M * math.cos(math.radians(angle))
                duration = v / vp.max_accel_mps2 + START_GAP_M / v + SETTLE_S
                sc = _scenario(f"wall {v:g} m/s {angle:+d} deg", duration, (0.0, 0.0, angle),
                               [_box(wall_x, -12.0, wall_x - 20.0, 12.0)],
                               {"mode": "straight", "speed_mps": v}, preset, seed=trial + 1)
                jobs.append(Job("II", preset, {"speed_mps": v, "angle_deg": angle}, trial,
                                report, sc))
            for (v, appear), report in TABLE_III.items():
                # To full speed: the acceleration, the time constant's lag, and half a metre.
                run_up = (v * v / (2.0 * vp.max_accel_mps2) + 3.0 * vp.speed_time_constant_s * v
                          + 0.5)
                x_person = vp.bumper_ahead_of_lidar_m + run_up + appear + PERSON_RADIUS_M
                duration = v / vp.max_accel_mps2 + x_person / v + SETTLE_S
                half = HALL_WIDTH_M / 2.0
                person = {"center": [x_person, 0.0], "radius_m": PERSON_RADIUS_M,
                          "appear_within_m": appear}
                sc = _scenario(f"person {v:g} m/s at {appear:g} m", duration, (0.0, 0.0, 0.0),
                               [_box(-3.0, -half, x_person + 6.0, half)],
                               {"mode": "straight", "speed_mps": v}, preset, seed=trial + 1,
                               obstacles=[person])
                jobs.append(Job("III", preset, {"speed_mps": v, "appear_m": appear}, trial,
                                report, sc))
    return jobs


def run_job(job: Job, base_config: Mapping[str, Any]) -> SuiteRun:
    """Run one job with the config table `base_config` under its scenario."""
    return SuiteRun(job, run_scenario(parse_scenario(job.scenario), base_config))


def _run_job_with(args: tuple[Job, Mapping[str, Any]]) -> SuiteRun:
    return run_job(*args)


def run_suite(base_config: Mapping[str, Any], jobs: Sequence[Job], workers: int = 2,
              progress: Callable[[int, int], None] | None = None) -> list[SuiteRun]:
    """Run `jobs` in `workers` processes (1: in this one), in order; report progress as it goes."""
    tasks = [(job, base_config) for job in jobs]
    runs: list[SuiteRun] = []
    with contextlib.ExitStack() as stack:
        results: Iterable[SuiteRun] = map(_run_job_with, tasks)
        if workers > 1:
            # fork: the workers inherit the imported package instead of importing it again.
            pool = stack.enter_context(ProcessPoolExecutor(
                workers, mp_context=multiprocessing.get_context("fork")))
            results = pool.map(_run_job_with, tasks, chunksize=4)
        for run in results:
            runs.append(run)
            if progress:
                progress(len(runs), len(tasks))
    return runs


def physics_floor_m(run: SuiteRun) -> float:
    """The least distance in which the run's car can stop once something appears ahead.

    The worst wait for the next scan, the processing and actuation delays at full speed, then
    friction-limited braking: v (T_scan + t_proc + t_act) + v^2 / 2a, v the row's speed.
    """
    sc, v = run.result.scenario, run.job.params["speed_mps"]
    return (v * (MODELS[sc.lidar].scan_period_s + sc.sim.processing_delay_s)
            + sc.vehicle.stopping_distance_m(v))


def least_impact_mps(run: SuiteRun) -> float:
    """The impact speed no controller can beat when a person appears `appear_m` ahead.

    Braking from the instant of appearing (no wait for a scan), after the processing and
    actuation delays: v_hit^2 = v^2 - 2 a (gap - v (t_proc + t_act)); 0 when it can stop.
    """
    sc, v, gap = run.result.scenario, run.job.params["speed_mps"], run.job.params["appear_m"]
    free = gap - v * (sc.sim.processing_delay_s + sc.vehicle.actuation_delay_s)
    return math.sqrt(max(0.0, v * v - 2.0 * sc.vehicle.max_decel_mps2 * max(free, 0.0)))


# ---------------------------------------------------------------------------------------------
# Tables


def format_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """Rows under headers, columns aligned: text to the left, numbers to the right."""
    cells = [[_cell(v) for v in row] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(headers)]
    numeric = [all(isinstance(r[i], (int, float)) and not isinstance(r[i], bool) or r[i] is None
                   for r in rows) for i in range(len(headers))]

    def line(values: Sequence[str]) -> str:
        return "  ".join(v.rjust(w) if num else v.ljust(w)
                         for v, w, num in zip(values, widths, numeric)).rstrip()

    return "\n".join([line(headers), line(["-" * w for w in widths]), *map(line, cells)])


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return "inf" if math.isinf(value) else f"{value:.3f}" if abs(value) < 10 else f"{value:.1f}"
    return str(value)


def _group(runs: Iterable[SuiteRun], table: str) -> list[dict[str, list[SuiteRun]]]:
    """The runs of `table` by row, in order, each row's runs by preset."""
    groups: dict[tuple[Any, ...], dict[str, list[SuiteRun]]] = {}
    for run in runs:
        if run.job.table == table:
            row = groups.setdefault((*run.job.params.values(), run.job.scenario["name"]), {})
            row.setdefault(run.job.preset, []).append(run)
    return list(groups.values())


def _collisions(runs: Sequence[SuiteRun]) -> str:
    hits = [r.result for r in runs if r.result.collided]
    if not hits:
        return f"0/{len(runs)}"
    return f"{len(hits)}/{len(runs)} @{max(r.impact_speed_mps for r in hits):.2f}"


def _mean_end(runs: Sequence[SuiteRun]) -> float:
    return float(np.mean([r.result.end_distance_m for r in runs]))


def format_suite(runs: Sequence[SuiteRun]) -> str:
    """The three tables, each row beside the report's value; trials are averaged."""
    out = []
    rows = []
    for row in _group(runs, "I"):
        (s,), (b,) = (r.result for r in row["seed"]), (r.result for r in row["best"])
        rows.append([s.name, row["seed"][0].job.params["speed_mps"], s.desired_distance_m,
                     f"{row['seed'][0].job.seed_value:.4f}", _score(s), _score(b),
                     f"{s.safety_stops}/{b.safety_stops}", f"{s.travel_m:.1f}/{b.travel_m:.1f}",
                     f"{_yes(s.collided)}/{_yes(b.collided)}", b.min_clearance_m])
    if rows:
        out.append("Table I: wall following; score = 1 / (1 + 0.5 mean |d - d_desired|)\n"
                   + format_table(["test", "speed_mps", "desired_m", "report", "seed", "best",
                                   "stops s/b", "travel_m s/b", "hit s/b", "best_min_m"],
                                  rows))
    for table, title, extra in (
            ("II", "Table II: straight at a wall 3.5 m ahead; end distance (m), footprint to wall",
             "angle_deg"),
            ("III", "Table III: a person steps in front; end distance (m), footprint to person",
             "appear_m")):
        rows = []
        for row in _group(runs, table):
            seed, best = row["seed"], row["best"]
            job = seed[0].job
            line = [job.params["speed_mps"], job.params[extra], job.seed_value]
            if table == "III":
                line += [physics_floor_m(seed[0]), least_impact_mps(seed[0])]
            line += [_mean_end(seed), _collisions(seed), _mean_end(best),
                     min(r.result.min_clearance_m for r in best), _collisions(best),
                     max(r.result.safety_stops for r in best)]
            rows.append(line)
        if rows:
            trials = len(_group(runs, table)[0]["best"])
            headers = (["speed_mps", extra, "report"]
                       + (["floor_m", "least_hit"] if table == "III" else [])
                       + ["seed_end", "seed_hits", "best_end", "best_min", "best_hits",
                          "best_stops"])
            out.append(f"{title}; mean of {trials} trial(s)\n" + format_table(headers, rows))
    return "\n\n".join(out)


def _score(result: RunResult) -> str:
    return "-" if result.score is None else f"{result.score:.4f}"


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"
