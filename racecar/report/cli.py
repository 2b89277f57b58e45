"""`racecar report RUN.mcap [RUN2.mcap ...]`: what a recorded run did, from its MCAP file.

For each file: the seed's score (1 / (1 + 0.5 mean |d - desired|), report §3.1) over the wall
distance, from the simulator's true distance when the file has it, else from the recorded wall
estimates; the stop events with their reasons, start times and durations; scan-to-command
latency and scan-rate statistics. Several files print one table, one row a run (the seed team's
spreadsheet). `--json` prints the same as JSON; `--plot DIR` draws, per file, the distance to
the wall over time, the commands over time, the path from above (when the file has true poses)
and the scan at each stop: the car's footprint, the path the gate swept (the footprint with its
cushions along the tested arc over the stopping distance) and every beam by class (a range, no
echo drawn to the detection range, too near, error). Files written before the beam classes read
as they were recorded: a range of 0 is an error.

This module reads files written by `racecar.logs.recorder` and writes only figures; it needs the
`mcap` package (the `log` extra) and, for `--plot`, matplotlib (the `plot` extra), imported when
a figure is drawn. It never touches a device or a config file.

Files are read with MCAP's streaming reader, front to back, so a file cut short by a power loss
reports everything up to its last complete chunk (and says it was cut short).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from racecar.errors import EXIT_CONFIG, EXIT_OK, install_hint
from racecar.report.drawing import plot_run
from racecar.report.reading import Run, read_run, stops_text, summarise, table


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", type=Path, nargs="+", metavar="RUN.mcap",
                        help="run files written by `racecar run` or `racecar sim` ([log] section)")
    parser.add_argument("--plot", type=Path, default=None, metavar="DIR",
                        help="write each run's figures (PNG) into DIR")
    parser.add_argument("--json", action="store_true",
                        help="print the report as JSON: an object, or a list for several files")


def run(args: argparse.Namespace) -> int:

    try:
        import mcap  # noqa: F401
    except ImportError:
        print(f"racecar report: needs the mcap package ({install_hint('log')})",
              file=sys.stderr)
        return EXIT_CONFIG
    if args.plot is not None:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            print(f"racecar report: --plot needs matplotlib ({install_hint('plot')})",
                  file=sys.stderr)
            return EXIT_CONFIG
    from mcap.exceptions import McapError

    runs: list[Run] = []
    for path in args.files:
        try:
            runs.append(read_run(path))
        except OSError as err:
            print(f"racecar report: {path}: cannot read: {err.strerror}", file=sys.stderr)
            return EXIT_CONFIG
        except McapError as err:
            print(f"racecar report: {path}: not an MCAP run file: {err}", file=sys.stderr)
            return EXIT_CONFIG
    summaries = [summarise(r) for r in runs]
    if args.plot is not None:
        for r, s in zip(runs, summaries):
            s["figures"] = [str(p) for p in plot_run(r, args.plot)]
    if args.json:
        print(json.dumps(summaries if len(summaries) > 1 else summaries[0], indent=2))
        return EXIT_OK
    print(table(summaries))
    for s in summaries:
        for line in stops_text(s):
            print(line)
        for fig in s.get("figures", []):
            print(f"wrote {fig}")
    if any(s["truncated"] for s in summaries):
        print("* cut short (no footer): read up to the last complete chunk")
    return EXIT_OK
