"""What a sweep adds up to: one JSON row a run, the summary with its bound, and the tables.

The summary's keys (stable; `racecar tune` reads them): `runs`, `collisions_preventable`,
`collisions_unpreventable`, `false_stops`, `bound_95` (the exact one-sided Clopper-Pearson upper
bound, at 95 %, on the preventable collisions' rate per run: 3/N for none in N runs, near
enough), `obstacle_runs` and `bound_95_per_obstacle_run` (the same over the runs that had an
obstacle), `false_stop_bound_95`, `preventable_indices`, `false_stop_indices`, `wall_s`, and
`families`: per family its `runs`, `collisions_preventable`, `false_stops` and its own figures
(stopping margins, near misses, halls, dark obstacles; for the progress family, runs parked for
good, stuck, the shares of the cruise distance and of the bound, where and why cars parked).

This module owns the arithmetic and the text; it runs nothing.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict
from typing import Any

import numpy as np

from racecar.sweep.families import FAMILIES, KINDS, MAX_SPEED_MPS, OPEN_KINDS, Case
from racecar.sweep.judge import Outcome
from racecar.sweep.progress import KINDS as PROGRESS_KINDS
from racecar.sweep.progress import PROGRESS, SPEED_MPS, ProgressCase
from racecar.sweep.progress_judge import ProgressOutcome, reason_key

SPEED_BANDS = ((0.5, 1.5), (1.5, 2.5), (2.5, 3.5), (3.5, 4.01))
PROGRESS_BANDS = ((1.0, 2.0), (2.0, 3.0), (3.0, 4.0), (4.0, SPEED_MPS[1] + 0.01))
FAMILY_OF_KIND = {"obstacle": "obstacle", "wall_follow": "wall_follow",
                  **{kind: "open" for kind in OPEN_KINDS},
                  **{kind: PROGRESS for kind in PROGRESS_KINDS}}


def _json_safe(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def row(case: Case | ProgressCase, outcome: Outcome | ProgressOutcome) -> dict[str, Any]:
    """One run as a JSON line: its verdict (NaN and infinity as null) and its scenario."""
    return {"index": case.index, "family": FAMILY_OF_KIND[case.kind],
            **{k: _json_safe(v) for k, v in asdict(outcome).items() if k != "index"},
            "scenario": case.table}


def upper_bound_95(k: int, n: int) -> float:
    """The exact one-sided 95 % Clopper-Pearson upper bound on a rate seen k times in n: the p
    at which k or fewer would happen only 5 % of the time (for k = 0, 1 - 0.05^(1/n) ~ 3/n)."""
    if n <= 0:
        return 1.0
    if k >= n:
        return 1.0
    if k == 0:
        return 1.0 - 0.05 ** (1.0 / n)
    j = np.arange(k + 1)
    log_choose = np.array([math.lgamma(n + 1) - math.lgamma(i + 1) - math.lgamma(n - i + 1)
                           for i in j])
    lo, hi = k / n, 1.0
    for _ in range(200):  # bisection: the binomial CDF falls as p grows
        p = 0.5 * (lo + hi)
        cdf = float(np.exp(log_choose + j * math.log(p) + (n - j) * math.log1p(-p)).sum())
        lo, hi = (p, hi) if cdf > 0.05 else (lo, p)
    return hi


def _percentiles(values: Iterable[float]) -> dict[str, float | None]:
    data = np.array([v for v in values if math.isfinite(v)], dtype=float)
    if not data.size:
        return {k: None for k in ("min", "p5", "p25", "p50", "p75", "p95", "max")}
    q = np.percentile(data, [0, 5, 25, 50, 75, 95, 100])
    return dict(zip(("min", "p5", "p25", "p50", "p75", "p95", "max"),
                    (round(float(x), 4) for x in q), strict=True))


def _obstacle_figures(runs: Sequence[Outcome]) -> dict[str, Any]:
    in_path = [o for o in runs if o.in_path and o.appeared]
    stopped = [o for o in in_path if o.stopped]
    beside = [o for o in runs if not o.in_path]
    return {
        "in_path": len(in_path),
        "never_appeared": sum(1 for o in runs if not o.appeared),
        "collisions_unpreventable": sum(1 for o in runs if o.collided and not o.preventable),
        "collisions_needing_a_lucky_scan": sum(1 for o in runs if o.lucky_phase),
        "stopped_before_obstacle": len(stopped),
        "near_miss_runs": len(beside),
        "near_miss_stops": sum(1 for o in beside if o.safety_stops > 0),
        "near_miss_collisions": sum(1 for o in beside if o.collided),
        "max_impact_speed_mps": max((o.impact_speed_mps for o in runs), default=0.0),
        "stopping_margin_m": _percentiles(o.end_clearance_m for o in stopped),
        # What the gate had left over the least stop any controller could make.
        "physical_slack_m": _percentiles(o.free_distance_m - o.least_stop_m for o in stopped),
    }


def _progress_figures(runs: Sequence[ProgressOutcome]) -> dict[str, Any]:
    """Whether the car kept going (`racecar.sweep.progress_judge` says what each means)."""
    parked = [o for o in runs if o.parked_for_good]
    cruise = sum(o.speed_mps * o.duration_s for o in runs)
    bounded = [o for o in runs if math.isfinite(o.bound_m)]
    return {
        "collisions": sum(1 for o in runs if o.collided),
        "parked_for_good": len(parked),
        "parked_with_a_way_on": sum(1 for o in parked if o.way_on),
        "stuck": sum(1 for o in runs if o.stuck),
        "runs_with_a_stop": sum(1 for o in runs if o.safety_stops),
        # All the runs' travel over all their cruise distance (and over their bounds).
        "share_of_cruise_distance": round(sum(o.travel_m for o in runs) / cruise, 4),
        "share_of_bound": round(sum(o.travel_m for o in bounded)
                                / sum(o.bound_m for o in bounded), 4) if bounded else None,
        "parked_for_good_indices": [o.index for o in parked],
        "parked_by_reason": dict(Counter(reason_key(o.end_reason) for o in parked)),
        "parked_near": dict(Counter(o.parked_near or "-" for o in parked)),
        "stuck_why": dict(Counter(o.stuck_why or "-" for o in runs if o.stuck)),
        "stops_by_reason": dict(sum((Counter(o.stop_reasons) for o in runs), Counter())),
        "by_kind": {kind: {"runs": len(of), "parked_for_good": sum(o.parked_for_good for o in of),
                           "collisions": sum(o.collided for o in of),
                           "false_stops": sum(o.false_stop for o in of),
                           "cruise_share_p50": _percentiles(o.cruise_share for o in of)["p50"]}
                    for kind in PROGRESS_KINDS if (of := [o for o in runs if o.kind == kind])},
        "cruise_share": _percentiles(o.cruise_share for o in runs),
        "bound_share": _percentiles(o.bound_share for o in runs),
    }


def _family_figures(family: str, runs: Sequence[Any]) -> dict[str, Any]:
    out: dict[str, Any] = {
        "runs": len(runs),
        "collisions_preventable": sum(1 for o in runs if o.preventable),
        "false_stops": sum(1 for o in runs if o.false_stop),
    }
    if family == PROGRESS:
        return out | _progress_figures(runs)
    if family == "obstacle":
        return out | _obstacle_figures(runs)
    follow = [o for o in runs if o.kind in ("wall_follow", "open_follow")]
    out |= {
        "wall_collisions": sum(1 for o in runs if o.kind != "open_obstacle" and o.collided),
        # How close wall following came to the walls (the gate lets the car drive on only where
        # it can still stop clear of them): the least footprint clearance of each run.
        "wall_follow_min_clearance_m": _percentiles(o.min_clearance_m for o in follow),
    }
    if family == "wall_follow":
        return out | {"runs_in_halls": sum(1 for o in runs if o.walls == 2),
                      "false_stops_in_halls": sum(1 for o in runs if o.false_stop and o.walls == 2)}
    obstacle = [o for o in runs if o.kind == "open_obstacle"]
    return out | {f"{kind}_runs": sum(1 for o in runs if o.kind == kind) for kind in OPEN_KINDS} | {
        "dark_obstacle_runs": sum(1 for o in obstacle if o.dark),
        "dark_collisions_unpreventable": sum(1 for o in obstacle
                                             if o.dark and o.collided and not o.preventable),
        **_obstacle_figures(obstacle)}


def summarize(outcomes: Sequence[Outcome | ProgressOutcome]) -> dict[str, Any]:
    """The sweep's figures: the bound, preventable collisions, false stops, and per family."""
    n = len(outcomes)
    preventable = [o.index for o in outcomes if o.preventable]
    false = [o.index for o in outcomes if o.false_stop]
    with_obstacle = sum(1 for o in outcomes if o.kind in ("obstacle", "open_obstacle"))
    return {
        "runs": n,
        "collisions_preventable": len(preventable),
        "collisions_unpreventable": sum(1 for o in outcomes if o.collided and not o.preventable),
        "false_stops": len(false),
        "bound_95": upper_bound_95(len(preventable), n),
        "obstacle_runs": with_obstacle,
        "bound_95_per_obstacle_run": upper_bound_95(len(preventable), with_obstacle),
        "false_stop_bound_95": upper_bound_95(len(false), n),
        "preventable_indices": preventable,
        "false_stop_indices": false,
        "families": {f: _family_figures(f, [o for o in outcomes if FAMILY_OF_KIND[o.kind] == f])
                     for f in (*FAMILIES, PROGRESS)
                     if any(FAMILY_OF_KIND[o.kind] == f for o in outcomes)},
    }


def bound_sentence(summary: Mapping[str, Any]) -> str:
    """What the sweep supports, in words: '0 preventable collisions in N runs: rate below 3/N
    at 95 %' (the exact bound when there were some)."""
    k, n = summary["collisions_preventable"], summary["runs"]
    rate = summary["bound_95"]
    how = "the rule of three, 3/N" if k == 0 else "exact, Clopper-Pearson"
    return (f"{k} preventable collision{'s' * (k != 1)} in {n} runs: rate below {rate:.3g} "
            f"(1 in {1 / rate:,.0f}; {how}) at 95 %; {summary['false_stops']} false stops "
            f"(rate below {summary['false_stop_bound_95']:.3g})")


def format_summary(summary: Mapping[str, Any]) -> str:
    """Each family's counts on a line (its percentiles and lists are in the JSON), then the
    bound."""
    lines = [f"{family:12} " + ", ".join(f"{k} {v}" for k, v in figures.items()
                                         if not isinstance(v, dict | list))
             for family, figures in summary["families"].items()]
    return "\n".join([*lines, "", bound_sentence(summary)])


def format_table(outcomes: Sequence[Outcome]) -> str:
    """Per kind and speed band: runs, collisions, stops, margins."""
    head = ["kind", "speed m/s", "runs", "coll. prevent.", "coll. unprev.", "stops",
            "false/near-miss stops", "margin p5 m", "margin p50 m"]
    rows = []
    for kind, lo, hi, band in _bands(outcomes, KINDS, SPEED_BANDS):
        stops = [o for o in band if o.in_path and o.appeared and o.stopped]
        margins = _percentiles(o.end_clearance_m for o in stops)
        false = sum(1 for o in band if o.false_stop or (
            kind == "obstacle" and o.safety_stops > 0 and not o.in_path))
        rows.append([kind, f"{lo:.1f}-{min(hi, MAX_SPEED_MPS):.1f}", str(len(band)),
                     str(sum(o.preventable for o in band)),
                     str(sum(o.collided and not o.preventable for o in band)),
                     str(len(stops)), str(false),
                     "-" if margins["p5"] is None else f"{margins['p5']:.3f}",
                     "-" if margins["p50"] is None else f"{margins['p50']:.3f}"])
    return text_table(head, rows)


def _bands(outcomes: Sequence[Any], kinds: Sequence[str], bands: Sequence[tuple[float, float]]
           ) -> Iterator[tuple[str, float, float, list[Any]]]:
    """Each kind's runs in each speed band [lo, hi) that has any, kinds then bands in order."""
    for kind in kinds:
        for lo, hi in bands:
            band = [o for o in outcomes if o.kind == kind and lo <= o.speed_mps < hi]
            if band:
                yield kind, lo, hi, band


def text_table(head: list[str], rows: list[list[str]]) -> str:
    """Columns right-aligned under a rule, for a terminal."""
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in [head, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _share(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def format_progress_table(outcomes: Sequence[ProgressOutcome]) -> str:
    """Per world kind and speed band: runs, collisions, parked for good (and of those, with a
    way on), stuck, false stops, and the shares of the cruise distance and of the bound driven
    (median and least)."""
    head = ["kind", "speed m/s", "runs", "collided", "parked", "way on", "stuck", "false stops",
            "cruise p50", "cruise min", "bound p50"]
    rows = []
    for kind, lo, hi, band in _bands(outcomes, PROGRESS_KINDS, PROGRESS_BANDS):
        cruise = _percentiles(o.cruise_share for o in band)
        rows.append([kind, f"{lo:.0f}-{min(hi, SPEED_MPS[1]):.0f}", str(len(band)),
                     str(sum(o.collided for o in band)),
                     str(sum(o.parked_for_good for o in band)),
                     str(sum(o.parked_for_good and o.way_on for o in band)),
                     str(sum(o.stuck for o in band)), str(sum(o.false_stop for o in band)),
                     _share(cruise["p50"]), _share(cruise["min"]),
                     _share(_percentiles(o.bound_share for o in band)["p50"])])
    return text_table(head, rows)
