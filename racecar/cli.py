"""The `racecar` command: one entry point, a subcommand per job.

    racecar check [--config PATH | --emulated]   open both devices, print what they say, exit
    racecar run [--config PATH]                   drive the car (the systemd service runs this)
    racecar sim [SCENARIO.toml | --suite seed]    run the simulator (lock-step, or --hil)
    racecar report RUN.mcap [RUN2.mcap ...]       score and summarise recorded runs
    racecar calibrate [--config PATH | --sim S]   measure the car's gains, delays and braking
    racecar sweep [--count N --workers N]         the randomized safety sweep, and its bound
    racecar tune SPACE.toml [--trials N]          search config keys with Optuna (the `tune` extra)

Exit codes (`racecar.errors`): 0 success, 1 a device could not be reached or answered wrongly
(or the daemon failed), 2 a bad config or bad arguments. Errors are one line on stderr that
names the device or the key. The command modules depend only downward: on `racecar.config`,
`racecar.errors` and the rest of the package, never on this module.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from racecar.calibrate import cli as calibrate_cli
from racecar.car import check
from racecar.car import cli as run_cli
from racecar.report import cli as report_cli
from racecar.sim import cli as sim_cli
from racecar.sweep import cli as sweep_cli
from racecar.tune import cli as tune_cli


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="racecar", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (repeat for more)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in (("check", check), ("run", run_cli), ("sim", sim_cli),
                         ("report", report_cli), ("calibrate", calibrate_cli),
                         ("sweep", sweep_cli), ("tune", tune_cli)):
        doc = (module.__doc__ or "").strip().splitlines()[0]
        p = sub.add_parser(name, help=doc, description=module.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(p)
        p.set_defaults(run=module.run, log_level=getattr(module, "LOG_LEVEL", logging.WARNING))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    # Under systemd, journald adds the timestamps; so do we only when talking to a terminal.
    fmt = "%(asctime)s %(levelname)s %(name)s: %(message)s" if sys.stderr.isatty() \
        else "%(levelname)s %(name)s: %(message)s"
    level = max(logging.DEBUG, args.log_level - 10 * args.verbose)
    logging.basicConfig(level=level, format=fmt)
    try:
        return int(args.run(args))
    except KeyboardInterrupt:
        return 130
