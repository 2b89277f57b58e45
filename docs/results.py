"""Measure the figures of the docs' results pages again, and stamp them with the commit.

    .venv/bin/python docs/results.py suite        # Tables I-III: racecar sim --suite seed
    .venv/bin/python docs/results.py scenarios    # each shipped scenario, lock-step
    .venv/bin/python docs/results.py settling     # the approach starts: docs/step_response.py
    .venv/bin/python docs/results.py sweep [--count N]   # racecar sweep
    .venv/bin/python docs/results.py faults       # the daemon's fault tests, their figures
    .venv/bin/python docs/results.py calibration  # racecar calibrate --sim, against the truth
    .venv/bin/python docs/results.py all

Each part runs its command from the repository's root on the repository's config.toml and
writes `docs/results/measured/PART.md`: a line naming the commit, the machine and the command,
then what the command printed (and its figures into `docs/results/figures/`). The results pages
include those files, so a page shows exactly what was measured, on which code. It refuses to
run on uncommitted changes to the code or the config (the stamp would name the wrong code);
`--dirty` runs anyway and says so in the stamp.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MEASURED = ROOT / "docs" / "results" / "measured"
FIGURES = ROOT / "docs" / "results" / "figures"
CODE = ("racecar", "drivers", "config.toml", "docs/step_response.py")
# Shipped scenarios that are experiments of their own: the approaches are the settling part's,
# the calibration lane is `racecar calibrate --sim`'s.
SCENARIOS = ("demo", "left_wall_fast", "convex_corner_urg", "open_room_pillar", "open_space",
             "wall_ends", "hall_30m")
SWEEP_COUNT = 2600  # racecar sweep's default: every family
# The hardware-in-the-loop tests that inject a fault and print how long the car took to brake.
FAULT_TESTS = ("tests/test_daemon.py", "tests/test_daemon_device_faults.py",
               "tests/test_daemon_host.py", "tests/test_daemon_joystick.py",
               "tests/test_daemon_open_space.py")


def git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()


def commit(dirty_ok: bool) -> str:
    """The commit the figures are measured on; SystemExit if the code has local changes."""
    changed = git("status", "--porcelain", "--", *CODE)
    head = git("rev-parse", "--short=10", "HEAD")
    if not changed:
        return head
    if not dirty_ok:
        raise SystemExit("docs/results.py: the code has uncommitted changes (the stamp would "
                         "name the wrong code); commit them, or give --dirty\n" + changed)
    return head + " with uncommitted changes"


def machine() -> str:
    model = "unknown CPU"
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            model = line.split(":", 1)[1].strip()
            break
    return f"{os.cpu_count()} CPUs ({model}), Python {platform.python_version()}"


def racecar(*argv: str) -> str:
    """What `racecar ARGV` printed, run from the repository's root."""
    done = subprocess.run([sys.executable, "-m", "racecar", *argv], cwd=ROOT,
                          capture_output=True, text=True)
    # A sweep that found a preventable collision or false stop exits 1: that is a result.
    if done.returncode not in (0, 1):
        raise SystemExit(f"racecar {' '.join(argv)} failed ({done.returncode}):\n{done.stderr}")
    return done.stdout


def write(part: str, stamp: str, command: str, seconds: float, body: str) -> None:
    MEASURED.mkdir(parents=True, exist_ok=True)
    path = MEASURED / f"{part}.md"
    path.write_text(f"*Measured on commit `{stamp}`, {machine()}: `{command}` "
                    f"({seconds:.0f} s).*\n\n{body.rstrip()}\n", encoding="utf-8")
    print(f"wrote {path.relative_to(ROOT)}")


def text_block(text: str) -> str:
    return f"```text\n{text.rstrip()}\n```"


def suite(stamp: str, _: argparse.Namespace) -> None:
    argv = ("sim", "--suite", "seed", "--config", "config.toml", "--plot",
            str(FIGURES.relative_to(ROOT)))
    started = time.monotonic()
    out = racecar(*argv)
    write("suite", stamp, "racecar " + " ".join(argv), time.monotonic() - started,
          text_block(out))


def scenarios(stamp: str, _: argparse.Namespace) -> None:
    folder = Path("racecar") / "sim" / "scenarios"
    columns = ("score", "travel_m", "safety_stops", "stopped", "collided", "min_clearance_m")
    rows = [f"| scenario | {' | '.join(columns)} |", "|---" * (len(columns) + 1) + "|"]
    started = time.monotonic()
    for name in SCENARIOS:
        result = json.loads(racecar("sim", str(folder / f"{name}.toml"), "--config",
                                    "config.toml", "--json"))
        cells = ["-" if result[c] is None else str(result[c]).lower() if isinstance(result[c], bool)
                 else str(result[c]) for c in columns]
        rows.append(f"| `{name}`: {result['name']} | {' | '.join(cells)} |")
    write("scenarios", stamp, f"racecar sim {folder}/NAME.toml --config config.toml --json, "
          f"for each of {', '.join(SCENARIOS)}", time.monotonic() - started, "\n".join(rows))


def settling(stamp: str, _: argparse.Namespace) -> None:
    import step_response

    started = time.monotonic()
    lines, columns = step_response.settling_table()
    from racecar.sim import plots

    plots.plot_step_responses(columns, step_response.FIGURE)
    write("settling", stamp, "python docs/step_response.py", time.monotonic() - started,
          "\n".join(lines))


def sweep(stamp: str, args: argparse.Namespace) -> None:
    argv = ("sweep", "--count", str(args.count), "--workers", "2", "--config", "config.toml")
    started = time.monotonic()
    out = racecar(*argv)
    write("sweep", stamp, "racecar " + " ".join(argv), time.monotonic() - started,
          text_block(out))


def faults(stamp: str, _: argparse.Namespace) -> None:
    argv = (sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", *FAULT_TESTS)
    started = time.monotonic()
    done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"the fault tests failed:\n{done.stdout[-3000:]}")
    # What the tests print, less pytest's progress dots and its summary line.
    lines = [line.lstrip(".") for line in done.stdout.splitlines()]
    figures = [line for line in lines if line and " passed" not in line]
    write("faults", stamp, "python -m pytest -q -s " + " ".join(FAULT_TESTS),
          time.monotonic() - started, text_block("\n".join(figures)))


def calibration(stamp: str, _: argparse.Namespace) -> None:
    argv = ("calibrate", "--sim", "racecar/sim/scenarios/calibrate_lane.toml", "--config",
            "config.toml")
    started = time.monotonic()
    out = racecar(*argv)
    write("calibration", stamp, "racecar " + " ".join(argv), time.monotonic() - started,
          text_block(out))


PARTS: dict[str, Callable[[str, argparse.Namespace], None]] = {
    "suite": suite, "scenarios": scenarios, "settling": settling, "sweep": sweep,
    "faults": faults, "calibration": calibration}


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description="Measure the figures of the docs' results pages again and write them, "
                    "stamped with the commit, into docs/results/measured/.")
    parser.add_argument("part", choices=[*PARTS, "all"])
    parser.add_argument("--count", type=int, default=SWEEP_COUNT,
                        help=f"sweep: runs (default {SWEEP_COUNT})")
    parser.add_argument("--dirty", action="store_true",
                        help="run on uncommitted code changes, and say so in the stamp")
    args = parser.parse_args(argv)
    stamp = commit(args.dirty)
    for name, part in PARTS.items():
        if args.part in (name, "all"):
            part(stamp, args)


if __name__ == "__main__":
    main()
