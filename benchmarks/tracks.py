"""The race-track benchmark: does the car keep going on your tracks? Every map of a folder in
f1tenth_racetracks' layout (`NAME/NAME_map.yaml`, its image, `NAME/NAME_centerline.csv`),
driven from the centre line's first point heading toward the next, following either wall.

    .venv/bin/python benchmarks/tracks.py /path/to/f1tenth_racetracks
    .venv/bin/python benchmarks/tracks.py DIR --tracks Spielberg Monza --speeds 2 --duration 20
    options: --sides left right, --desired M ..., --speeds MPS ..., --duration S,
             --tracks NAME ..., --limit N (the first N tracks), --preset NAME,
             --set KEY=VALUE, --out FILE (one JSON row a run), --markdown FILE, --workers N,
             --rows FILE (report an earlier --out, run nothing)

For each track, wall, desired distance (default 0.5 0.8 1.0 m) and speed (default 2 3.5 5 m/s)
one run of `--duration` s (default 60), on `--workers` processes (default 2), judged as the
progress family's runs are (`racecar.sweep.progress_judge`: collided, parked for good and
whether a way on existed, stuck and why, stop reasons, false stops, the share of the cruise
distance driven). Each run also has its physics bound (`racecar.sweep.speed_profile`): the
most distance any car covers in the duration along that track's centre line from rest at its
first point, at the config's lateral acceleration and the simulated car's acceleration and
braking limits, never above the cruise speed; its share (driven / bound) tells a controller's
shortfall from what the track allows at that speed.

Prints a line a run (as it finishes, in order), then a table per run, then the summary as a
markdown table (a row per track, with the bound's own share of the cruise distance at each
speed, and the total), and one JSON line last. `--markdown FILE` writes the measured section of
a docs page there: the commit, the verdicts, a table by desired distance and speed, and the one
by track (the docs' Race tracks page includes it). `--rows FILE` runs nothing: it reports the
rows an earlier run wrote with `--out` (each stamped with its commit), the page included. A
map without a centre line beside it, or that cannot be read, or where the car does not fit at
the line's first point, is named on stderr and skipped. The maps are read where
they are: nothing is copied (f1tenth_racetracks is GPL-3; keep it out of the repository). The
sensor is the simulator's default (1 cm range noise, no dropouts). Exit 0 when no run collided
or parked for good, 1 when one did, 2 when there was nothing to run.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from racecar.config import Config  # noqa: E402
from racecar.errors import ConfigError  # noqa: E402
from racecar.sweep.cli import load_sweep_config  # noqa: E402
from racecar.sweep.families import LIDAR  # noqa: E402
from racecar.sweep.lanes import PublishedMap, find_maps, footprint_free, map_name  # noqa: E402
from racecar.sweep.progress import MAP_KIND, ProgressCase, lane_bound_m, progress_case  # noqa: E402
from racecar.sweep.progress_judge import ProgressOutcome  # noqa: E402
from racecar.sweep.runner import Progress, config_table, iter_outcomes  # noqa: E402
from racecar.sweep.summary import row, text_table  # noqa: E402


def track_name(chart: PublishedMap) -> str:
    return map_name(chart.yaml)


def first_pose(chart: PublishedMap) -> tuple[float, float, float]:
    """The centre line's first point, heading toward the next."""
    assert chart.lane is not None
    (x0, y0), (x1, y1) = chart.lane.points[0], chart.lane.points[1]
    return (float(x0), float(y0), math.atan2(y1 - y0, x1 - x0))


def make_cases(tracks: Sequence[PublishedMap], sides: Sequence[str], desired: Sequence[float],
               speeds: Sequence[float], duration_s: float,
               config: Config) -> list[tuple[str, ProgressCase]]:
    """One case per track, side, desired distance and speed, in that order, with its track."""
    cases: list[tuple[str, ProgressCase]] = []
    for chart in tracks:
        assert chart.lane is not None
        bounds = {v: lane_bound_m(chart.lane, 0.0, True, v, duration_s, config) for v in speeds}
        name = track_name(chart)
        for side in sides:
            for d in desired:
                for v in speeds:
                    i = len(cases)
                    header = {"name": f"{i}: {name} {side} {d} m {v} m/s",
                              "duration_s": duration_s, "lidar": LIDAR, "seed": i}
                    cases.append((name, progress_case(i, MAP_KIND, chart.yaml, first_pose(chart),
                                                      (side, d, v), bounds[v], header)))
    return cases


def _share(travel: float, of: float) -> float:
    return round(travel / of, 4) if of > 0 else math.nan


def figures(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Runs, collisions, runs parked for good (and of those, with a way on), stuck, false
    stops, and the shares of the cruise distance and of the bound driven, over all of `runs`
    (rows as `--out` writes them) together."""
    travel = sum(r["travel_m"] for r in runs)
    return {"runs": len(runs), "collisions": sum(r["collided"] for r in runs),
            "parked_for_good": sum(r["parked_for_good"] for r in runs),
            "parked_with_a_way_on": sum(r["parked_for_good"] and r["way_on"] for r in runs),
            "stuck": sum(r["stuck"] for r in runs),
            "false_stops": sum(r["false_stop"] for r in runs),
            "share_of_cruise_distance": _share(travel, sum(r["speed_mps"] * r["duration_s"]
                                                           for r in runs)),
            "share_of_bound": _share(travel, sum(r["bound_m"] for r in runs))}


def row_track(row_: dict[str, Any]) -> str:
    """The track a row ran on (its scenario's name: "INDEX: TRACK SIDE ...")."""
    return str(row_["scenario"]["name"]).split(": ", 1)[1].split()[0]


def per_track_figures(rows: Sequence[dict[str, Any]],
                      speeds: Sequence[float]) -> dict[str, dict[str, Any]]:
    """`figures` per track, in the rows' order, with the bound's share of the cruise distance
    at each speed (the same for every run of a track at that speed)."""
    names = list(dict.fromkeys(row_track(r) for r in rows))
    out = {}
    for name in names:
        mine = [r for r in rows if row_track(r) == name]
        bound = {str(v): _share(next(r["bound_m"] for r in mine if r["speed_mps"] == round(v, 4)),
                                v * mine[0]["duration_s"]) for v in speeds}
        out[name] = figures(mine) | {"bound_of_cruise": bound}
    return out


def run_name(case: ProgressCase) -> str:
    return str(case.table["name"]).split(": ", 1)[1]


def _parked(o: ProgressOutcome) -> str:
    if not o.parked_for_good:
        return "-"
    way = "a way on" if o.way_on else "boxed in"
    return f"{o.parked_at_s:.1f} s at ({o.parked_x_m:.1f}, {o.parked_y_m:.1f}), {way}"


def _stuck(o: ProgressOutcome) -> str:
    return f"yes: {o.stuck_why}" if o.stuck_why else "yes" if o.stuck else "-"


def run_line(case: ProgressCase, o: ProgressOutcome) -> str:
    """One run, as it finishes: collided, parked for good, stuck, the share of the cruise
    distance driven."""
    return (f"{run_name(case)}: collided {'yes' if o.collided else 'no'}, parked for good "
            f"{_parked(o) if o.parked_for_good else 'no'}, stuck {_stuck(o)}, "
            f"{o.cruise_share:.2f} of cruise ({o.travel_m:.1f} m)")


def run_table(cases: Sequence[ProgressCase], outcomes: Sequence[ProgressOutcome]) -> str:
    rows = [[run_name(c), f"{o.travel_m:.1f}", f"{o.cruise_share:.2f}", f"{o.bound_share:.2f}",
             "yes" if o.collided else "-", _parked(o), _stuck(o), o.end_reason or "-",
             ",".join(f"{k} {n}" for k, n in o.stop_reasons.items()) or "-"]
            for c, o in zip(cases, outcomes, strict=True)]
    return text_table(["run", "driven m", "of cruise", "of bound", "collided",
                       "parked for good", "stuck", "end reason", "stops"], rows)


def markdown_table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub markdown table: text columns left, figures right."""
    right = [all(r[i].replace(".", "").replace("-", "").isdigit() or r[i] == "-" for r in rows)
             for i in range(len(head))]
    lines = ["| " + " | ".join(head) + " |",
             "|" + "|".join("---:" if r else "---" for r in right) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _summary_row(name: str, f: dict[str, Any]) -> list[str]:
    return [name, str(f["runs"]), str(f["collisions"]), str(f["parked_for_good"]),
            str(f["parked_with_a_way_on"]), str(f["stuck"]), str(f["false_stops"]),
            f"{f['share_of_cruise_distance']:.3f}", f"{f['share_of_bound']:.3f}"]


def summary_table(per_track: dict[str, dict[str, Any]], total: dict[str, Any],
                  speeds: Sequence[float]) -> str:
    """A row per track and the total: runs, collided, parked for good (with a way on), stuck,
    false stops, the shares of the cruise distance and of the bound driven, and the bound's
    share of the cruise distance at each speed."""
    head = ["track", "runs", "collided", "parked for good", "parked, way on", "stuck",
            "false stops", "of cruise", "of bound", *(f"bound at {v:g} m/s" for v in speeds)]
    rows = [_summary_row(n, f) + [f"{f['bound_of_cruise'][str(v)]:.2f}" for v in speeds]
            for n, f in per_track.items()]
    rows.append(_summary_row("**total**", total) + ["-"] * len(speeds))
    return markdown_table(head, rows)


def by_speed_table(rows: Sequence[dict[str, Any]]) -> str:
    """A row per desired distance and speed: the verdicts, the share of the cruise distance
    (mean and lowest), the runs at 0.9 of it or more, and the bound's own share."""
    head = ["desired, m", "speed, m/s", "runs", "collided", "parked for good", "stuck",
            "false stops", "of cruise, mean", "lowest", "at 0.90 or more",
            "the bound's share, mean"]
    out = []
    for d, v in sorted({(r["desired_m"], r["speed_mps"]) for r in rows}):
        mine = [r for r in rows if (r["desired_m"], r["speed_mps"]) == (d, v)]
        f, shares = figures(mine), [r["cruise_share"] for r in mine]
        out.append([f"{d:g}", f"{v:g}", str(f["runs"]), str(f["collisions"]),
                    str(f["parked_for_good"]), str(f["stuck"]), str(f["false_stops"]),
                    f"{sum(shares) / len(shares):.3f}", f"{min(shares):.3f}",
                    str(sum(x >= 0.9 for x in shares)),
                    f"{sum(r['bound_m'] / (v * r['duration_s']) for r in mine) / len(mine):.3f}"])
    return markdown_table(head, out)


def commit() -> str:
    """The short commit of the checkout the benchmark runs from ("unknown" outside git)."""
    try:
        done = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=Path(__file__).resolve().parent, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return done.stdout.strip() or "unknown"


def page(rows: Sequence[dict[str, Any]], preset: str, speeds: Sequence[float],
         stamp: str) -> str:
    """The measured section of a docs page: what was run, at which commit, the verdicts, a
    table by desired distance and speed, and the table by track."""
    per_track, total = per_track_figures(rows, speeds), figures(rows)
    seconds = "/".join(f"{d:g}" for d in sorted({r["duration_s"] for r in rows}))
    what = (f"Measured at commit `{stamp}`, preset `{preset}`, {seconds} s a run, from each "
            f"centre line's first point heading along it: {len(per_track)} tracks, "
            f"{total['runs']} runs. The bound is the distance a car could cover along the "
            "centre line at its lateral-acceleration and braking limits "
            "(`racecar/sweep/speed_profile.py`).")
    verdicts = (f"{total['runs']} runs: {total['collisions']} collided, "
                f"{total['parked_for_good']} parked for good ({total['parked_with_a_way_on']} "
                f"with a way on), {total['stuck']} stuck, {total['false_stops']} with a false "
                f"stop; driven {total['share_of_cruise_distance']:.3f} of the cruise distance, "
                f"{total['share_of_bound']:.3f} of the bound.")
    return "\n".join([what, "", verdicts, "", by_speed_table(rows), "",
                      "By track, every wall, distance and speed together:", "",
                      summary_table(per_track, total, speeds), ""])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="f1tenth_racetracks' layout: NAME/NAME_map.yaml"
                                                  " and NAME/NAME_centerline.csv")
    parser.add_argument("--sides", nargs="+", default=["left", "right"], choices=["left", "right"])
    parser.add_argument("--desired", nargs="+", type=float, default=[0.5, 0.8, 1.0], metavar="M")
    parser.add_argument("--speeds", nargs="+", type=float, default=[2.0, 3.5, 5.0], metavar="MPS")
    parser.add_argument("--duration", type=float, default=60.0, metavar="S")
    parser.add_argument("--tracks", nargs="+", metavar="NAME", help="only these tracks")
    parser.add_argument("--limit", type=int, metavar="N", help="only the first N tracks")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--preset", choices=["best", "seed", "custom"])
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", type=Path, metavar="FILE", help="write one JSON row a run")
    parser.add_argument("--markdown", type=Path, metavar="FILE",
                        help="also write the docs page's measured section there")
    parser.add_argument("--rows", type=Path, metavar="FILE",
                        help="run nothing: report the rows a run wrote with --out")
    args = parser.parse_args(argv)
    if args.rows is not None:
        rows = [json.loads(line) for line in args.rows.read_text(encoding="utf-8").splitlines()
                if line.strip()]
        if not rows:
            print(f"tracks: {args.rows}: no rows", file=sys.stderr)
            return 2
        speeds = sorted({r["speed_mps"] for r in rows})
        return report(rows, speeds, args.preset or "best", args.markdown, {"rows": str(args.rows)})
    try:
        if args.workers < 1 or (args.limit is not None and args.limit < 1):
            raise ConfigError("--workers and --limit must be at least 1")
        config, source = load_sweep_config(None, args.preset, args.set)
        found, skipped = find_maps(args.folder, True, args.tracks or (), args.limit)
        unknown = set(args.tracks or ()) - {track_name(t) for t in found}
        if unknown:
            raise ConfigError(f"--tracks: no usable track {', '.join(sorted(unknown))} "
                              f"under {args.folder}")
        tracks = []
        for chart in found:
            grid = chart.grid
            if footprint_free(grid.occupied, grid.resolution_m, grid.origin, first_pose(chart),
                              0.0):
                tracks.append(chart)
            else:
                skipped.append(f"{chart.yaml}: skipped: the car does not fit at the centre "
                               "line's first point")
        if not tracks:
            raise ConfigError(f"{args.folder}: no track with a centre line to drive")
    except ConfigError as err:
        print(f"tracks: {err}", file=sys.stderr)
        return 2
    for line in skipped:
        print(f"tracks: {line}", file=sys.stderr)
    named = make_cases(tracks, args.sides, args.desired, args.speeds, args.duration, config)
    cases = [c for _, c in named]
    started, stamp = time.perf_counter(), commit()
    progress = Progress(len(cases))
    outcomes: list[ProgressOutcome] = []
    rows: list[dict[str, Any]] = []  # as --out writes them, each stamped with the commit
    out = args.out.open("w", encoding="utf-8") if args.out else None
    for chunk in iter_outcomes(cases, config_table(config), args.workers):
        done = cases[len(outcomes):len(outcomes) + len(chunk)]
        for c, o in zip(done, chunk, strict=True):
            print(run_line(c, o), flush=True)  # type: ignore[arg-type]
        fresh = [{"commit": stamp, **row(c, o)} for c, o in zip(done, chunk, strict=True)]
        if out:
            out.write("".join(json.dumps(r) + "\n" for r in fresh))
        rows += fresh
        outcomes += chunk  # type: ignore[arg-type]
        progress(len(outcomes))
    if out:
        out.close()
    seconds = round(time.perf_counter() - started, 1)
    print(f"\ntracks: {len(tracks)} tracks under {args.folder}, {len(cases)} runs of "
          f"{args.duration:g} s ({', '.join(args.sides)} wall; {args.desired} m; "
          f"{args.speeds} m/s), config {source} (preset {config.preset.value}), "
          f"{args.workers} workers, {seconds:.0f} s\n")
    print(run_table(cases, outcomes) + "\n")
    return report(rows, args.speeds, config.preset.value, args.markdown,
                  {"folder": str(args.folder), "set": args.set, "duration_s": args.duration,
                   "sides": args.sides, "desired_m": args.desired, "skipped": skipped,
                   "seconds": seconds})


def report(rows: Sequence[dict[str, Any]], speeds: Sequence[float], preset: str,
           markdown: Path | None, extra: dict[str, Any]) -> int:
    """Print the table by track and the total, write the docs page's section to `markdown`,
    print the JSON line; exit 0 when no run collided or parked for good, else 1."""
    per_track, total = per_track_figures(rows, speeds), figures(rows)
    print(summary_table(per_track, total, speeds) + "\n")
    if markdown:
        stamp = str(rows[0].get("commit", "unknown"))
        markdown.write_text(page(rows, preset, speeds, stamp), encoding="utf-8")
    print(f"total: {total['runs']} runs, {total['collisions']} collided, "
          f"{total['parked_for_good']} parked for good ({total['parked_with_a_way_on']} with a "
          f"way on), {total['stuck']} stuck, {total['false_stops']} with a false stop; driven "
          f"{total['share_of_cruise_distance']:.3f} of the cruise distance, "
          f"{total['share_of_bound']:.3f} of the bound")
    print(json.dumps({**extra, "preset": preset, "speeds_mps": list(speeds), **total,
                      "tracks": per_track}))
    return 0 if total["collisions"] == total["parked_for_good"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
