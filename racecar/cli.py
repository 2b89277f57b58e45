"""The `racecar` command: one entry point, a subcommand per job.

Each subcommand is a module with `add_arguments(parser)` and `run(args) -> int` (and optionally
`LOG_LEVEL`); this module names them, gives each the user-facing text its `--help` shows
(`COMMANDS`: the modules' docstrings are for developers), parses the arguments and sets up
logging. The docs' command-line page is generated from `_build_parser()`.

Exit codes (`racecar.errors`): 0 success, 1 a device could not be reached or answered wrongly
(or the daemon failed), 2 a bad config or bad arguments. Errors are one line on stderr that
names the device or the key. The command modules depend only downward: on `racecar.config`,
`racecar.errors` and the rest of the package, never on this module.
"""

from __future__ import annotations

import argparse
import logging
import sys
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType

from racecar import __version__
from racecar.calibrate import cli as calibrate_cli
from racecar.car import check
from racecar.car import cli as run_cli
from racecar.report import cli as report_cli
from racecar.sim import cli as sim_cli
from racecar.sweep import cli as sweep_cli
from racecar.tune import cli as tune_cli

WIDTH = 78  # the descriptions' paragraphs are wrapped to this many columns


@dataclass(frozen=True)
class Command:
    """A subcommand: its module, the one line `racecar --help` lists, and its own help text."""

    name: str
    module: ModuleType
    summary: str
    description: str


# Paragraphs are separated by blank lines and wrapped; lines indented by two spaces (examples)
# are kept as written.
COMMANDS = (
    Command("check", check, "open the lidar and the VESC, print what they answer, exit", """\
Open the lidar and the VESC named in the config and print what each answers: the lidar's
version, its parameters and one scan; the VESC's firmware and one telemetry sample. It never
sends a drive or servo command.

Without a car, --emulated starts an emulated Hokuyo and VESC on pseudo-terminals and checks
those through the same drivers. On the car, stop the service first (it holds both devices) and
run it with sudo.

  racecar check --emulated
  sudo racecar check --config /etc/racecar/config.toml

Exit status: 0 both devices answered; 1 a device could not be reached, answered wrongly, or is
in use (the message names it and who holds it); 2 a bad config."""),
    Command("run", run_cli, "drive the car (what the systemd service runs)", """\
Drive the car: read the config, take the car's lock, open the lidar and the VESC, and follow
the wall, every command through the safety gate, until SIGTERM or SIGINT (then it brakes,
centres the servo and exits). SIGHUP, which `systemctl reload racecar` sends, applies an edited
config between two scans, or keeps the running one if the file is invalid. It logs one line per
state change and a status line a second.

The systemd service runs this; to run it by hand, stop the service first.

Exit status: 0 after a signal; 1 the daemon failed or the car is in use; 2 a bad config."""),
    Command("sim", sim_cli, "run the simulator: the demo, a scenario, or the seed suite", f"""\
Run the simulator. With no scenario: the built-in demo, in which the car follows a wall and a
person steps in front of it; its result is printed and its figure written to
./{sim_cli.DEFAULT_PLOT_DIR}/demo.png. With a SCENARIO.toml: that scenario, lock-step (as fast as the
machine allows) or, with --hil, driven by the real daemon through emulated devices on
pseudo-terminals, in real time. --suite seed runs the lab report's experiments (Tables I to III)
with the seed and best presets.

The config is --config PATH, else /etc/racecar/config.toml, else the clone's config.toml, else
the built-in defaults; a scenario's own sections are merged over it for that run.

  racecar sim
  racecar sim racecar/sim/scenarios/wall_ends.toml --plot out
  racecar sim --suite seed --plot out

Exit status: 0 done; 1 a --hil run failed; 2 a bad scenario, config or argument."""),
    Command("report", report_cli, "score and summarise recorded runs (MCAP files)", """\
Summarise runs recorded by `racecar run` ([log] enabled) or `racecar sim --record`: the lab
report's wall-following score, each stop with its reason and duration, the latency from scan to
command and the scan rate, one row a file. --plot DIR draws each run: the distance to the wall
and the commands over time, the path from above (simulated runs), and at each stop the scan the
gate saw with the path it tested. A file cut short by a power loss is read up to its last
complete chunk. Needs the log extra (mcap); --plot also the plot extra (matplotlib).

Exit status: 0 done; 2 a file could not be read, or a package is missing."""),
    Command("calibrate", calibrate_cli, "measure the car's gains, braking and delay", """\
Measure the car's actuation gains, steering limit, braking, acceleration and delay with its own
lidar and VESC, in runs toward a flat wall across the end of a straight lane, and print each
key's old value, the measured one, its uncertainty and sample count, then a TOML snippet.
--write puts the values into the config file (a backup is kept; needs the calibrate extra).

Before it moves it checks with the lidar that the lane is there and long enough, and says what
is missing. Every command goes through the safety gate; a stop it did not ask for, something
entering the lane, or Ctrl-C ends it braked, with nothing written. On the car, stop the service
first and run it with sudo. --sim SCENARIO.toml calibrates a simulated car instead.

  sudo racecar calibrate --config /etc/racecar/config.toml --write
  racecar calibrate --sim racecar/sim/scenarios/calibrate_lane.toml

Exit status: 0 a complete calibration; 1 it could not run or ended early; 2 a bad config or
argument."""),
    Command("sweep", sweep_cli, "the randomized safety sweep, and its bound", f"""\
Run the randomized safety sweep: random scenarios in the lock-step simulator (obstacles, wall
following, open space), each judged by the physics, counting collisions braking could have
prevented and stops nothing called for, then the statistical bound on each rate. The same
--seed, --count and --families give the same runs, in one process, in a pool or on a Dask
cluster.

Each flagged run is written as a scenario file with the swept config, beside --out FILE (in
FILE's stem + "-replay/") or else in ./{sweep_cli.DEFAULT_REPLAY_DIR}/, and the racecar sim command
that replays it is printed. --replay INDEX ... writes given runs there the same way, without
running the sweep.

The config is --config PATH, else the usual config file, then --preset, then each --set.

  racecar sweep --count 20000 --workers 2 --out runs.jsonl
  racecar sweep --replay 167 1037

Exit status: 0 no flagged run; 1 at least one; 2 a bad config or argument."""),
    Command("tune", tune_cli, "search config keys with Optuna (the tune extra)", """\
Search config keys with Optuna for the highest worst score of Table I while the safety
constraints hold: no preventable collision or false stop in a fixed subset of the sweep, and
every row of Tables II and III within its bound. SPACE.toml names the keys and their ranges
(racecar/sim/tune_spaces/ has two). Trial 0 of a new study is the best preset itself. The study
is kept in --storage, so running the command again continues it. At the end it prints best's
figures and the best feasible searched trial, as a config snippet and as a diff against best.
Needs the tune extra; --plot also the plot extra.

  racecar tune racecar/sim/tune_spaces/steering.toml --trials 30 --plot tune-out

Exit status: 0 a feasible searched trial exists; 1 none does; 2 a bad space or argument."""),
)

DESCRIPTION = """\
Wall following with a safety gate for a 1/10-scale car: a Hokuyo lidar over SCIP 2.0 and a VESC
over serial, no ROS. The same control code drives the car, the lock-step simulator and the
hardware-in-the-loop tests.

Without a car, start with `racecar sim` (the demo) and `racecar check --emulated`."""

EPILOG = """\
Every command exits 0 on success, 1 when a device could not be reached or answered wrongly (or
the run failed), and 2 for a bad config or argument; `racecar COMMAND --help` says more."""


def _wrapped(text: str) -> str:
    """`text` with each paragraph wrapped to WIDTH; lines indented by two spaces kept as they
    are."""
    out = []
    for paragraph in text.split("\n\n"):
        if paragraph.startswith("  "):
            out.append(paragraph)
        else:
            out.append(textwrap.fill(" ".join(paragraph.split()), WIDTH))
    return "\n\n".join(out)


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="racecar", description=_wrapped(DESCRIPTION),
                                     epilog=_wrapped(EPILOG),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"racecar {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (repeat for more)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        p = sub.add_parser(command.name, help=command.summary,
                           description=_wrapped(command.description),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        command.module.add_arguments(p)
        p.set_defaults(run=command.module.run,
                       log_level=getattr(command.module, "LOG_LEVEL", logging.WARNING))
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
