"""What one `racecar tune` trial measures: the seed suite's rows and a sweep subset, judged.

The objective is Table I's worst score (maximised; a run that never scores counts 0). The hard
constraints, each a count that must be 0 (Optuna's convention: a value <= 0 is satisfied):
- `collisions_preventable`, `false_stops`: the randomized safety sweep (`racecar.sweep.runner`), the
  same runs every trial (a fixed count and seed);
- `table_ii_out`: rows of Table II (straight at a wall 3.5 m ahead) that hit the wall or stop
  more than `TABLE_II_MAX_SHORT_M` short of it. The report's car ended 0.11-0.32 m from the
  wall; `best` 0.11-0.47 m (2026-12-20). A gate that stops earlier gives away travel;
- `table_iii_out`: rows of Table III (a person steps in) whose impact speed is above what a
  gate that brakes on the first scan after the person appears would reach (the worst wait for
  a scan, then the processing and actuation delays, then the car's braking limit), plus
  `IMPACT_TOLERANCE_MPS`. Where that speed is 0 (it can stop), any collision is out.
The bounds use the simulated car's true physics, never the config's beliefs about it, so
tuning a belief (say `safety.brake_decel_mps2`) cannot move them.

This module owns the bounds and the evaluation; the rows are `racecar.sim.suite`'s, the sweep
`racecar.sweep.runner`'s. It knows nothing of Optuna or the space file.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from drivers.hokuyo_models import MODELS
from racecar.config import ConfigError, parse_config
from racecar.sim.suite import Job, SuiteRun, run_suite, suite_jobs

TABLE_II_MAX_SHORT_M = 0.5
IMPACT_TOLERANCE_MPS = 0.02  # the integration step and the appearance test's, well inside this
CONSTRAINTS = ("collisions_preventable", "false_stops", "table_ii_out", "table_iii_out")


@dataclass(frozen=True, slots=True)
class Evaluation:
    """One trial's figures: the objective, Table I's scores, and the constraint counts."""

    worst_score: float
    scores: Mapping[str, float]  # Table I row name -> score
    constraints: Mapping[str, int]  # CONSTRAINTS, in order
    out_rows: tuple[str, ...]  # the Table II/III rows out of their bounds, by name

    @property
    def feasible(self) -> bool:
        return all(v <= 0 for v in self.constraints.values())

    def as_attrs(self) -> dict[str, Any]:
        """As Optuna user attributes (JSON)."""
        return {"scores": dict(self.scores), "out_rows": list(self.out_rows)}


def tuning_jobs(trials: int, rows: Sequence[str] = ()) -> list[Job]:
    """The suite's `best` runs (their preset left to the trial's config), `rows` only if given."""
    jobs = [job for job in suite_jobs(trials) if job.preset == "best"]
    names = {job.scenario["name"] for job in jobs}
    missing = [r for r in rows if r not in names]
    if missing:
        raise ConfigError(f"trial.suite_rows: no row named {missing[0]!r} (e.g. "
                          "'Left Side Fast', 'wall 2.5 m/s +45 deg', 'person 1 m/s at 1.5 m')")
    out = []
    for job in jobs:
        if rows and job.scenario["name"] not in rows:
            continue
        scenario = {k: v for k, v in job.scenario.items() if k != "preset"}
        out.append(dataclasses.replace(job, preset="trial", scenario=scenario))
    return out


def worst_wait_impact_mps(run: SuiteRun) -> float:
    """The impact speed of a gate braking on the first scan after the person appears (the
    scan's worst wait, then the processing and actuation delays, then braking at the limit)."""
    sc, v, gap = run.result.scenario, run.job.params["speed_mps"], run.job.params["appear_m"]
    reaction = (MODELS[sc.lidar].scan_period_s + sc.sim.processing_delay_s
                + sc.vehicle.actuation_delay_s)
    free = max(gap - v * reaction, 0.0)
    return math.sqrt(max(0.0, v * v - 2.0 * sc.vehicle.max_decel_mps2 * free))


def row_in_bounds(run: SuiteRun) -> bool:
    """Table II and III rows against the bounds above; Table I rows have none."""
    r = run.result
    if run.job.table == "II":
        return not r.collided and r.end_distance_m <= TABLE_II_MAX_SHORT_M
    if run.job.table == "III":
        if not r.collided:
            return True
        allowed = worst_wait_impact_mps(run)
        return allowed > 0.0 and r.impact_speed_mps <= allowed + IMPACT_TOLERANCE_MPS
    return True


def evaluate(table: Mapping[str, Any], jobs: Sequence[Job], sweep_count: int, sweep_seed: int,
             workers: int = 1) -> Evaluation:
    """Run `jobs` and the sweep subset with the config table `table`, and judge them."""
    from racecar.sweep.runner import run_sweep

    runs = run_suite(table, jobs, workers=workers)
    scores = {run.job.scenario["name"]: float(run.result.score or 0.0)
              for run in runs if run.job.table == "I"}
    out = [run for run in runs if not row_in_bounds(run)]
    sweep = run_sweep(parse_config(table), count=sweep_count, seed=sweep_seed,
                      workers=workers).summary
    constraints = {
        "collisions_preventable": int(sweep["collisions_preventable"]),
        "false_stops": int(sweep["false_stops"]),
        "table_ii_out": sum(1 for run in out if run.job.table == "II"),
        "table_iii_out": sum(1 for run in out if run.job.table == "III"),
    }
    worst = min(scores.values()) if scores else 0.0
    return Evaluation(worst, scores, constraints,
                      tuple(f"{run.job.scenario['name']} (trial {run.job.trial})" for run in out))
