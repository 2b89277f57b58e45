"""Search config keys with Optuna: Table I's worst score, under the safety constraints.

    racecar tune SPACE.toml                          20 trials into sqlite:///tune.db
    racecar tune SPACE.toml --trials 50 --workers 2 --study steering --plot tune-out
    racecar tune SPACE.toml --storage postgresql://user@host/db   (the same on every machine)

Each trial runs the seed suite's rows and a fixed sweep subset with one config
(`racecar.tune.objective`), the keys and ranges coming from the space file
(`racecar.tune.space`). The constraints are Optuna's (`Trial.set_constraint`, which replaced
`constraints_func` in Optuna 5): TPE samples away from infeasible trials, which still complete
with their score, so it learns where the boundary is; pruning them would teach it nothing.
Trial 0 of a new study is the `best` preset itself, enqueued, so the comparison with `best` is
measured. The study lives in `--storage` (any Optuna database URL): running the command again
continues it, and processes on several machines sharing one database share the study. At the
end: the best feasible searched trial as a config snippet and as a diff against `best`, and
whether it is no worse than `best` on every constraint. Exit 0 when a feasible searched trial
exists, 1 when none does, 2 for a bad space or argument. Needs the `tune` extra (Optuna);
`--plot` also the `plot` extra.

This module owns the command line; the study is `racecar.tune.study`'s.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path
from typing import Any

from racecar.config import default_config_path, load_config
from racecar.errors import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK, ConfigError, install_hint
from racecar.sim.scenario import with_controller
from racecar.tune.space import load_space
from racecar.tune.study import check_plotting, open_study, optimize, plot, report

DEFAULT_STORAGE = "sqlite:///tune.db"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("space", type=Path, metavar="SPACE.toml",
                        help="the keys to search and their ranges (see racecar.tune.space)")
    parser.add_argument("--trials", type=int, default=20, metavar="N",
                        help="trials to run in this invocation (default 20)")
    parser.add_argument("--workers", type=int, default=2, metavar="N",
                        help="processes each trial's runs are spread over (default 2)")
    parser.add_argument("--storage", default=DEFAULT_STORAGE, metavar="URL",
                        help=f"Optuna storage URL (default {DEFAULT_STORAGE}: resumable)")
    parser.add_argument("--study", metavar="NAME", help="study name (default: the space's stem)")
    parser.add_argument("--config", type=Path, metavar="PATH",
                        help="base config: the car and the task (default: the usual config)")
    parser.add_argument("--controller", metavar="SPEC",
                        help="tune with this controller driving ('pkg.module:Name', "
                             "'path/file.py:Name' or an entry point); the space may name "
                             "its drive.controller_options keys (their trial-0 values from "
                             "the config)")
    parser.add_argument("--plot", type=Path, metavar="DIR",
                        help="write the optimisation history and parameter importances to DIR")


def run(args: argparse.Namespace) -> int:
    try:
        import optuna
    except ImportError:
        print(f"racecar tune: needs Optuna ({install_hint('tune')})", file=sys.stderr)
        return EXIT_CONFIG
    from racecar.tune.objective import tuning_jobs

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        if args.trials < 0 or args.workers < 1:
            raise ConfigError("--trials must be at least 0 and --workers at least 1")
        base = with_controller(_base_table(args.config), args.controller)
        space = load_space(args.space, base)
        jobs = tuning_jobs(space.suite_trials, space.suite_rows)
        if args.plot:
            check_plotting()
        study = open_study(space, base, args.storage, args.study or args.space.stem)
    except ConfigError as err:
        print(f"racecar tune: {err}", file=sys.stderr)
        return EXIT_CONFIG
    print(f"racecar tune: study {study.study_name!r} in {args.storage}; each trial: "
          f"{len(jobs)} suite runs and {space.sweep_count} sweep runs (seed {space.sweep_seed})",
          flush=True)
    optimize(study, space, base, jobs, args.trials, args.workers)
    text, found = report(study, space, base)
    print(text)
    if args.plot:
        for path in plot(study, args.plot):
            print(f"plot: {path}")
    return EXIT_OK if found else EXIT_FAILURE


def _base_table(path: Path | None) -> dict[str, Any]:
    """The car and the task: the config file's table (validated), or the built-in defaults."""
    path = path or default_config_path()
    if path is None:
        return {}
    load_config(path)  # every error names the file and the key
    return tomllib.loads(path.read_text(encoding="utf-8"))
