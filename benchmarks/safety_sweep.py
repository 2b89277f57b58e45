"""Randomized safety sweep in the lock-step simulator, with the flags of the first sweeps:
`--count` obstacle and wall-following runs, then `--open` open-space ones numbered after them.

The sweep itself is the package's (`racecar sweep`, `racecar.sweep.runner`): the families and how they
are drawn are `racecar.sweep.families`, the judge (preventable collisions, false stops) is
`racecar.sweep.judge`. This script keeps the flags those runs used and prints the
table per kind and speed band, each family's counts, the bound, and one JSON line last.

    .venv/bin/python benchmarks/safety_sweep.py --count 2000 --open 600 --workers 2
    .venv/bin/python benchmarks/safety_sweep.py --quick          # 100 runs
    .venv/bin/python benchmarks/safety_sweep.py --preset seed    # the report's controller

`--count 2000 --open 600` draws the same 2600 runs as `racecar sweep --count 2600`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from racecar.sim.vehicle import VehicleParams  # noqa: E402,F401
from racecar.sweep.cli import load_sweep_config  # noqa: E402
from racecar.sweep.families import OPEN_KINDS, make_cases, make_open_cases  # noqa: E402,F401
from racecar.sweep.judge import Outcome, least_stopping_m  # noqa: E402,F401
from racecar.sweep.runner import Progress, config_table, iter_outcomes  # noqa: E402
from racecar.sweep.runner import run_cases  # noqa: E402,F401 (the tests' pieces)
from racecar.sweep.summary import format_summary, format_table, summarize  # noqa: E402,F401


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=2000,
                        help="obstacle and wall-following scenarios (default 2000)")
    parser.add_argument("--open", type=int, default=0, metavar="COUNT",
                        help="open-space scenarios, drawn apart (default 0; 600 in the first "
                             "sweeps)")
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--seed", type=int, default=1, help="random seed of the sweep")
    parser.add_argument("--preset", choices=["best", "seed", "custom"], default="best")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a config key, e.g. safety.straight_escape=false (a TOML value)")
    parser.add_argument("--quick", action="store_true", help="100 scenarios")
    parser.add_argument("--list", type=int, nargs="*", metavar="INDEX",
                        help="print the scenario tables of these cases (to replay them)")
    args = parser.parse_args(argv)
    count = 100 if args.quick else args.count
    cases = make_cases(count, args.seed) + make_open_cases(args.open, args.seed, first=count)
    if args.list is not None:
        for i in args.list:
            print(json.dumps(cases[i].table))
        return 0
    config, source = load_sweep_config(None, args.preset, args.set)
    started = time.perf_counter()
    progress = Progress(len(cases))
    outcomes: list[Outcome] = []
    for chunk in iter_outcomes(cases, config_table(config), args.workers):
        outcomes += chunk
        progress(len(outcomes))
    summary = summarize(outcomes) | {"wall_s": round(time.perf_counter() - started, 1)}
    print(f"safety sweep: {count} scenarios and {args.open} open-space ones, preset "
          f"{args.preset}, config {source}, seed {args.seed}, {args.workers} workers, "
          f"{summary['wall_s']:.0f} s\n")
    print(format_table(outcomes) + "\n")
    print(format_summary(summary))
    print(json.dumps({"preset": args.preset, "set": args.set, "seed": args.seed, **summary}))
    return 0 if summary["collisions_preventable"] == summary["false_stops"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
