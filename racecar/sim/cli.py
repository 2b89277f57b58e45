"""Run the simulator: one scenario file, the built-in demo, or the seed's experiments.

    racecar sim                      the built-in demo; prints its results, draws its plot
    racecar sim SCENARIO.toml        one scenario, lock-step (as fast as the machine allows)
    racecar sim --hil SCENARIO.toml  one scenario driven by the real daemon, in real time
    racecar sim --suite seed         the report's Tables I-III with the seed and best presets
    options: --json, --plot DIR, --record DIR, --config PATH, --preset NAME, --trials N, --workers N

The config is `--config PATH`, else the car's or the repository's config.toml, else the
built-in defaults; a scenario's sections are merged over it for that run.

This module owns the command line only: arguments, which runs to make, printing and where
figures go. The simulation is `racecar.sim.runner` (lock-step) and `racecar.sim.hil` (the
daemon in the loop), the experiments `racecar.sim.suite`.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tomllib
from pathlib import Path
from typing import Any

from racecar.config import default_config_path, load_config
from racecar.errors import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK, ConfigError, install_hint
from racecar.sim.scenario import with_controller

DEFAULT_PLOT_DIR = Path("sim-out")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", type=Path, metavar="SCENARIO.toml",
                        help="a scenario file (default: the built-in demo)")
    parser.add_argument("--suite", choices=["seed"],
                        help="run a suite instead: 'seed' = the report's Tables I-III")
    parser.add_argument("--hil", action="store_true",
                        help="hardware in the loop: `racecar run` drives the simulated car "
                             "through emulated devices on pseudo-terminals, in real time")
    parser.add_argument("--json", action="store_true", help="print results as JSON, not tables")
    parser.add_argument("--plot", type=Path, metavar="DIR",
                        help=f"write PNG figures to DIR (the demo writes to ./{DEFAULT_PLOT_DIR} "
                             "unless told otherwise)")
    parser.add_argument("--record", type=Path, metavar="DIR",
                        help="record the run as an MCAP file in DIR (needs the 'log' extra; "
                             "with --hil the daemon records it, without the truth); "
                             "`racecar report` reads it")
    parser.add_argument("--config", type=Path, metavar="PATH",
                        help="config file the scenario's sections are merged over")
    parser.add_argument("--preset", choices=["seed", "best", "custom"],
                        help="override the config's preset (one scenario; the suite runs both)")
    parser.add_argument("--controller", metavar="SPEC",
                        help="drive with this controller in every run: 'pkg.module:Name', "
                             "'path/file.py:Name' or an entry point name (docs/controller.md)")
    parser.add_argument("--trials", type=int, default=5, metavar="N",
                        help="suite: noise seeds per row of Tables II and III (default 5)")
    parser.add_argument("--workers", type=int, default=2, metavar="N",
                        help="suite: worker processes (default 2; 1 runs in this process)")


def _base_config(path: Path | None) -> tuple[dict[str, Any], str]:
    """The config table scenarios are merged over, validated, and where it came from."""

    path = path or default_config_path()
    if path is None:
        return {}, "built-in defaults"
    load_config(path)  # every error names the file and the key
    return tomllib.loads(path.read_text(encoding="utf-8")), str(path)


def run(args: argparse.Namespace) -> int:
    try:
        base, source = _base_config(args.config)
        base = with_controller(base, args.controller)
        if args.controller:
            source += f", --controller {args.controller}"
        if args.suite:
            if args.scenario is not None:
                raise ConfigError("give a scenario file or --suite, not both")
            if args.hil or args.record:
                raise ConfigError("--hil and --record run one scenario, not a suite")
            if args.trials < 1 or args.workers < 1:
                raise ConfigError("--trials and --workers must be at least 1")
            return _run_suite(args, base, source)
        if args.preset:
            base = {**base, "preset": args.preset}
        return _run_one(args, base, source)
    except ConfigError as err:
        print(f"racecar sim: {err}", file=sys.stderr)
        return EXIT_CONFIG


def _run_one(args: argparse.Namespace, base: dict[str, Any], source: str) -> int:
    from racecar.sim import plots
    from racecar.sim.hil import HilError, run_hil
    from racecar.sim.runner import run_scenario
    from racecar.sim.scenario import builtin_scenario, load_scenario

    scenario = load_scenario(args.scenario) if args.scenario else builtin_scenario()
    if args.hil:
        try:
            result = asyncio.run(run_hil(scenario, base, record_dir=args.record))
        except HilError as err:
            print(f"racecar sim --hil: {err}", file=sys.stderr)
            return EXIT_FAILURE
    else:
        result = run_scenario(scenario, base, record_dir=args.record)
    if args.record:
        print(f"recorded in {args.record}", file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    else:
        from racecar.sim.suite import format_table

        values = result.as_dict()
        factor = result.sim_time_s / result.wall_time_s if result.wall_time_s > 0 else 0.0
        mode = ("hil: the daemon drove it in real time, after its start-up" if args.hil
                else f"{factor:.0f}x real time")
        print(f"{result.name}  (config: {source}; {mode})")
        print(format_table(["result", "value"],
                           [[k, _shown(v)] for k, v in values.items() if k != "name"]))
    folder = args.plot or (None if args.scenario else DEFAULT_PLOT_DIR)
    if folder is not None:
        if plots.available():
            stem = (args.scenario.stem if args.scenario else "demo")
            path = plots.plot_run(result, folder / f"{stem}.png")
            print(f"plot: {path}", file=sys.stderr if args.json else sys.stdout)
        elif args.plot:
            print(f"racecar sim: --plot needs matplotlib ({install_hint('plot')})",
                  file=sys.stderr)
            return EXIT_CONFIG
    return EXIT_OK


def _shown(value: Any) -> str:
    """A result's value as the table prints it: as JSON spells a flag or a missing value, and
    every other value as it is (a map's path keeps its case)."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _run_suite(args: argparse.Namespace, base: dict[str, Any], source: str) -> int:
    from racecar.sim import plots
    from racecar.sim.suite import format_suite, run_suite, suite_jobs

    if args.plot and not plots.available():
        print(f"racecar sim: --plot needs matplotlib ({install_hint('plot')})",
              file=sys.stderr)
        return EXIT_CONFIG
    jobs = suite_jobs(args.trials)

    def progress(done: int, total: int) -> None:
        if sys.stderr.isatty():
            print(f"\r{done}/{total} runs", end="" if done < total else "\n", file=sys.stderr)

    runs = run_suite(base, jobs, workers=args.workers, progress=progress)
    if args.json:
        print(json.dumps([r.as_dict() for r in runs], indent=1))
    else:
        sim = sum(r.result.sim_time_s for r in runs)
        wall = sum(r.result.wall_time_s for r in runs)
        print(f"seed suite: {len(runs)} runs, config: {source}; {sim:.0f} s simulated, "
              f"{sim / wall:.0f}x real time per process\n")
        print(format_suite(runs))
    if args.plot:
        for path in plots.plot_suite(runs, args.plot):
            print(f"plot: {path}", file=sys.stderr if args.json else sys.stdout)
    return EXIT_OK
