"""Run the five benchmarks and print one table beside the goals.

    .venv/bin/python benchmarks/run_all.py [--scans 2000] [--json FILE]

It takes more than five minutes: the end-to-end part alone is six runs of `--scans` scans at
40 Hz (the floor's and the daemon's, three rounds), 300 s of scans at the default 2000.

1. e2e_latency.py   the daemon through real ptys: last scan byte -> first VESC command byte
2. (the same run)   the daemon's CPU per scan, share of one core at 40 Hz, peak RSS
3. decode_peer.py   our SCIP decoder against hokuyolx's on the same 1081-step frame
4. control_step.py  Pipeline.step at 683, 1081, 1440 and 4320 beams
   (the same run)   the daemon against the floor beside it: median, p99, CPU ratios
5. sim_speed.py     the lock-step simulator's real-time factor, 10 / 50 / 200 wall segments,
                    and on a 1700 x 1300 cell map

Each runs in its own process (a clean interpreter, and sim_speed patches the runner) and ends
with a JSON line, which this script reads. The table names the machine (`nproc`, the CPU model
from /proc/cpuinfo, the load average at the start) and the date: on a shared machine the
tail latencies depend on what else runs, so read them with the load beside them.
Needs the `bench` extra (`.venv/bin/pip install -e '.[bench]'`) for hokuyolx, which
decode_peer.py races.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent


def run(script: str, *args: str) -> tuple[dict[str, Any], float]:
    started = time.monotonic()
    proc = subprocess.run([sys.executable, str(HERE / script), *args], capture_output=True,
                          text=True, cwd=HERE.parent, timeout=600)
    elapsed = time.monotonic() - started
    sys.stderr.write(proc.stdout)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"{script} failed ({proc.returncode})")
    return json.loads(proc.stdout.strip().splitlines()[-1]), elapsed


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def verdict(ok: bool, text: str) -> str:
    return f"{'met' if ok else 'MISSED'} ({text})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=2000, help="e2e scans measured")
    parser.add_argument("--json", metavar="FILE", help="also write every figure as JSON")
    args = parser.parse_args()
    started = time.monotonic()
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    load = os.getloadavg()

    print(f"[1+2/5] e2e_latency ({args.scans} scans at 40 Hz) ...", file=sys.stderr)
    e2e, t_e2e = run("e2e_latency.py", "--scans", str(args.scans))
    print("[3/5] decode_peer ...", file=sys.stderr)
    dec, t_dec = run("decode_peer.py", "--frames", "20000", "--peer-frames", "1000")
    print("[4/5] control_step ...", file=sys.stderr)
    ctl, t_ctl = run("control_step.py", "--steps", "2000", "--rounds", "3",
                     "--beams", "683,1081,1440,4320", "--presets", "best")
    print("[5/5] sim_speed ...", file=sys.stderr)
    sim, t_sim = run("sim_speed.py")
    total = time.monotonic() - started

    rows: list[tuple[str, str, str]] = []
    p99 = e2e["p99_ms"]
    rows.append(("1 e2e latency, last scan byte -> first command byte",
                 f"p50 {e2e['p50_ms']:.3f} / p99 {p99:.3f} / p99.9 {e2e['p999_ms']:.3f} / "
                 f"max {e2e['max_ms']:.3f} ms; skipped {e2e['skipped']} of {e2e['scans']} "
                 f"(+{e2e['held_after_emulator_stall']} braked after {e2e['emulator_late_scans']} "
                 f"late emulator scans, worst gap {e2e['emulator_worst_gap_ms']:.0f} ms); "
                 f"daemon's own median {e2e['daemon_median_ms']} ms",
                 verdict(p99 < 2.0 and e2e["skipped"] == 0,
                         f"p99 < 2 ms: {p99 / 2.0:.2f}x the goal; none skipped: {e2e['skipped']}")))
    share = e2e["core_share"] * 100
    rows.append(("2 daemon cost at 40 Hz",
                 f"{e2e['cpu_ms_per_scan']:.3f} ms CPU/scan, {share:.2f} % of a core, "
                 f"peak RSS {e2e['peak_rss_mb']:.1f} MB",
                 verdict(share < 5.0 and e2e["peak_rss_mb"] < 80.0,
                         f"< 5 %: {share / 5.0:.2f}x; < 80 MB: {e2e['peak_rss_mb'] / 80.0:.2f}x")))
    ratios = e2e["ratios"]
    rows.append(("2b the daemon against the floor",
                 f"median {ratios['p50_ms']:.2f}x, p99 {ratios['p99_ms']:.2f}x, "
                 f"CPU per scan {ratios['cpu_ms_per_scan']:.2f}x the floor's "
                 f"({e2e['floor']['p50_ms']:.3f} / {e2e['floor']['p99_ms']:.3f} ms, "
                 f"{e2e['floor']['cpu_ms_per_scan']:.3f} ms CPU/scan)",
                 verdict(ratios["p50_ms"] <= 1.5 and ratios["p99_ms"] <= 1.2,
                         "median <= 1.5x; p99 <= 1.2x, in a quiet run")))
    rows.append(("3 SCIP decode, 1081 steps, median per frame",
                 f"ours {dec['ours_median_us']:.1f} us, hokuyolx {dec['hokuyolx_median_us']:.1f} us, "
                 f"ratio {dec['ratio']:.1f}x",
                 verdict(dec["ratio"] >= 50.0, f">= 50x: {dec['ratio'] / 50.0:.2f} of it")))
    for beams in (683, 1081, 1440, 4320):
        parts = []
        for scene in ("corridor", "corner"):
            r = ctl["results"][f"best/{scene}/{beams}"]
            parts.append(f"{scene} {r['median_us']:.0f} / {r['p99_us']:.0f}")
        rows.append((f"4 control step, {beams} beams (median / p99 us)", ", ".join(parts),
                     "no goal"))
    factors = sim["segments"]
    rows.append(("5 simulator, 1081 beams, real-time factor",
                 ", ".join(f"{n} segments {factors[n]:.1f}x" for n in ("10", "50", "200")),
                 verdict(factors["50"] >= 50.0, ">= 50x with 50 segments")))
    rows.append((f"5b simulator on a 1700 x 1300 cell map ({sim['map_segments']} outline segments)",
                 f"{sim['map']:.1f}x real time, {sim['map_vs_50_segments']:.2f}x the 50-segment "
                 "wall's in turn with it",
                 verdict(sim["map"] >= 50.0, ">= 50x")))

    width = max(len(r[0]) for r in rows)
    print(f"racecar benchmarks, {when}: {os.cpu_count()} CPUs (nproc), {cpu_model()}, "
          f"Python {platform.python_version()}, load average at start "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; ran in {total:.0f} s "
          f"(e2e {t_e2e:.0f}, decode {t_dec:.0f}, control {t_ctl:.0f}, sim {t_sim:.0f})")
    print(f"| {'benchmark':{width}s} | figures | goal |")
    print(f"|{'-' * (width + 2)}|---------|------|")
    for name, figures, goal in rows:
        print(f"| {name:{width}s} | {figures} | {goal} |")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "date": when, "cpus": os.cpu_count(), "cpu_model": cpu_model(), "load": load,
            "e2e": e2e, "decode_peer": dec, "control_step": ctl, "sim_speed": sim,
            "seconds": total}, indent=1))


if __name__ == "__main__":
    main()
