"""Run the randomized safety sweep: random scenarios in the simulator, judged by the physics.

    racecar sweep                        2600 runs of every family, seed 1
    racecar sweep --count 20000 --workers 2 --out runs.jsonl
    racecar sweep --cluster tcp://HOST:8786 --count 200000     on a Dask cluster
    racecar sweep --replay 167 1037      write those runs' scenarios, print how to replay them
    racecar sweep --families progress --count 200      does the car keep going (drawn worlds)
    racecar sweep --families progress --maps DIR       ... on the maps under DIR
    options: --seed N, --families obstacle,wall_follow,open | progress, --config PATH,
             --preset NAME, --set KEY=VALUE, --json

The config is `--config PATH`, else the car's or the repository's config.toml, else the
built-in defaults, then `--preset`, then each `--set` (a key the preset sets needs
`--preset custom`). The same seed, count and families give the same runs whatever runs them.
Rows (`--out FILE`, JSON lines) hold each run's scenario and verdict; each preventable
collision and false stop (and, in the progress family, each run parked for good) is also
written as a scenario file beside them, with the config, and the `racecar sim` command that
replays it is printed. Exit 1 if there was any. The progress family (`racecar.sweep.progress`)
runs alone; it writes its drawn worlds beside the rows (`FILE`'s stem + `-worlds/`, else
sweep-out/worlds/), or drives on the maps of `--maps DIR` (repeatable; each map that cannot be
used is named on stderr, with why).

This module owns the command line only; the sweep is `racecar.sweep.runner`.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from racecar.config import Config, default_config_path, load_file, parse_config, to_toml
from racecar.config.presets import Preset, preset_values
from racecar.errors import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK, ConfigError
from racecar.sim.scenario import with_controller
from racecar.sweep.families import FAMILIES
from racecar.sweep.lanes import PublishedMap, find_maps
from racecar.sweep.progress import PROGRESS
from racecar.sweep.progress_judge import ProgressOutcome
from racecar.sweep.runner import AnyCase, SweepResult, config_table, draw_sweep_cases, run_sweep
from racecar.sweep.summary import format_progress_table, format_summary, format_table

DEFAULT_COUNT = 2600  # the 2000 runs of the first sweeps and their 600 open-space ones
DEFAULT_REPLAY_DIR = Path("sweep-out")
SHOWN = 10  # replay commands printed per verdict; the rest are in the files


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--count", type=int, default=DEFAULT_COUNT, metavar="N",
                        help=f"runs (default {DEFAULT_COUNT})")
    parser.add_argument("--seed", type=int, default=1, help="random seed of the sweep (default 1)")
    parser.add_argument("--families", "--family", default=",".join(FAMILIES), metavar="LIST",
                        help=f"comma-separated, of {', '.join(FAMILIES)} (default these), or "
                             f"{PROGRESS} alone")
    parser.add_argument("--maps", type=Path, action="append", default=[], metavar="DIR",
                        help=f"{PROGRESS}: drive on every map YAML under DIR (repeatable) "
                             "instead of drawn worlds")
    parser.add_argument("--config", type=Path, metavar="PATH", help="the config to sweep")
    parser.add_argument("--preset", choices=[p.value for p in Preset],
                        help="override the config's preset")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a config key, e.g. safety.straight_escape=false (a TOML value); "
                             "repeat for more")
    parser.add_argument("--controller", metavar="SPEC",
                        help="sweep this controller instead of the follower and the straight "
                             "runs: 'pkg.module:Name', 'path/file.py:Name' or an entry point")
    parser.add_argument("--workers", type=int, default=2, metavar="N",
                        help="worker processes (default 2; 1 runs in this process)")
    parser.add_argument("--cluster", metavar="ADDRESS",
                        help="run on the Dask cluster whose scheduler is at ADDRESS "
                             "(tcp://host:8786; needs the 'cluster' extra)")
    parser.add_argument("--out", type=Path, metavar="FILE", help="write one JSON line a run")
    parser.add_argument("--replay", type=int, nargs="+", metavar="INDEX",
                        help=f"run nothing: write these runs' scenarios and the config into "
                             f"./{DEFAULT_REPLAY_DIR}/ (beside --out FILE if given) and print "
                             "the commands that replay them")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def with_settings(table: dict[str, Any], items: Iterable[str]) -> dict[str, Any]:
    """`table` (a config document) with each `KEY=VALUE` of `items` set in it, the value read
    as TOML. A key the table's preset sets would be overridden by it: an error."""
    preset = table.get("preset", Preset.BEST.value)
    owned = preset_values(Preset(preset)) if preset in {p.value for p in Preset} else {}
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in table.items()}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: must be KEY=VALUE")
        if key in owned:
            raise ConfigError(f"{key}: set by preset {preset}; "
                              "use --preset custom to set it")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            raise ConfigError(f"{key} = {text.strip()}: not a TOML value") from None
        *sections, name = key.split(".")
        where = out
        for section in sections:
            where = where.setdefault(section, {})
            if not isinstance(where, dict):
                raise ConfigError(f"{key}: {section} is not a table")
        where[name] = value
    return out


def load_sweep_config(path: Path | None, preset: str | None, settings: Sequence[str],
                      controller: str | None = None) -> tuple[Config, str]:
    """The config to sweep, validated, and where it came from (for the header)."""
    path = path or default_config_path()
    table: dict[str, Any] = load_file(path, dict) if path else {}
    if preset:
        table["preset"] = preset
    config = parse_config(with_controller(with_settings(table, settings), controller))
    source = str(path) if path else "built-in defaults"
    return config, (source + "".join(f" --set {s}" for s in settings)
                    + (f" --controller {controller}" if controller else ""))


def write_replays(cases: Iterable[AnyCase], config: Config, folder: Path) -> list[str]:
    """Each case as a scenario file in `folder`, with the config; the commands replaying them."""
    folder.mkdir(parents=True, exist_ok=True)
    config_path = folder / "config.toml"
    config_path.write_text(to_toml(config_table(config)), encoding="utf-8")
    commands = []
    for case in cases:
        path = folder / f"run-{case.index}.toml"
        path.write_text(to_toml(case.table), encoding="utf-8")
        commands.append(f"racecar sim {path} --config {config_path}")
    return commands


def load_maps(folders: Sequence[Path]) -> list[PublishedMap]:
    """The maps under `folders`; each one that cannot be used named on stderr, with why."""
    maps: list[PublishedMap] = []
    for folder in folders:
        found, problems = find_maps(folder)
        for line in problems:
            print(f"racecar sweep: {line}", file=sys.stderr)
        maps += found
    if folders and not maps:
        raise ConfigError(f"--maps: no usable map under {', '.join(map(str, folders))}")
    return maps


def _sweep(args: argparse.Namespace, config: Config, families: list[str], worlds: Path,
           maps: list[PublishedMap]) -> SweepResult:
    """The sweep, its rows written to `--out` as they finish (a sweep cut short keeps them)."""
    common = dict(count=args.count, seed=args.seed, families=families, workers=args.workers,
                  cluster=args.cluster, progress=True, worlds=worlds, maps=maps)
    if args.out is None:
        return run_sweep(config, **common)
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        out = args.out.open("w", encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"--out {args.out}: cannot write: {err.strerror}") from None

    def write(rows: list[dict[str, Any]]) -> None:
        out.write("".join(json.dumps(row) + "\n" for row in rows))
        out.flush()

    with out:
        return run_sweep(config, on_rows=write, **common)


def run(args: argparse.Namespace) -> int:
    try:
        if args.count < 1 or args.workers < 1:
            raise ConfigError("--count and --workers must be at least 1")
        families = [f.strip() for f in args.families.split(",") if f.strip()]
        config, source = load_sweep_config(args.config, args.preset, args.set,
                                           args.controller)
        folder = args.out.parent / f"{args.out.stem}-replay" if args.out else DEFAULT_REPLAY_DIR
        worlds = (args.out.parent / f"{args.out.stem}-worlds" if args.out
                  else DEFAULT_REPLAY_DIR / "worlds")
        maps = load_maps(args.maps)
        if args.replay is not None:
            cases = draw_sweep_cases(args.count, args.seed, families, config, worlds, maps)
            by_index = {c.index: c for c in cases}
            missing = [i for i in args.replay if i not in by_index]
            if missing:
                raise ConfigError(f"--replay {missing[0]}: no such run in this sweep (give "
                                  "the sweep's --count, --seed and --families)")
            commands = write_replays((by_index[i] for i in args.replay), config, folder)
            print(f"wrote {len(commands)} scenario{'s' if len(commands) != 1 else ''} and "
                  f"config.toml into {folder}/")
            print("\n".join(commands))
            return EXIT_OK
        result = _sweep(args, config, families, worlds, maps)
    except ConfigError as err:
        print(f"racecar sweep: {err}", file=sys.stderr)
        return EXIT_CONFIG
    summary = result.summary
    flagged = [(c, o) for c, o in zip(result.cases, result.outcomes, strict=True)
               if o.preventable or o.false_stop
               or (isinstance(o, ProgressOutcome) and o.parked_for_good)]
    commands = write_replays((c for c, _ in flagged), config, folder) if flagged else []
    out = sys.stderr if args.json else sys.stdout
    if args.json:
        print(json.dumps({"seed": args.seed, "families": families, "config": source,
                          "preset": config.preset.value, **summary}))
    else:
        where = f"cluster {args.cluster}" if args.cluster else f"{args.workers} workers"
        print(f"racecar sweep: {summary['runs']} runs ({', '.join(families)}), seed {args.seed}, "
              f"config {source} (preset {config.preset.value}), {where}, {summary['wall_s']:.0f} s"
              "\n")
        table = format_progress_table if PROGRESS in families else format_table
        print(table(result.outcomes) + "\n")
        print(format_summary(summary))
    if args.out:
        print(f"rows: {args.out}", file=out)
    for (case, o), command in list(zip(flagged, commands, strict=True))[:SHOWN]:
        what = ("preventable collision" if o.preventable else "false stop" if o.false_stop
                else "parked for good")
        print(f"{what} (run {case.index}, {case.kind}): {command}", file=out)
    if len(flagged) > SHOWN:
        print(f"... and {len(flagged) - SHOWN} more in {folder}", file=out)
    return EXIT_FAILURE if flagged else EXIT_OK
