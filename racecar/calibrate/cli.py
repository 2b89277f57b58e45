"""Measure the car's own gains, delays and braking with its lidar, and write them into the config.

    racecar calibrate --config PATH [--write] [--only speed,brake,steering] [--max-speed M/S]
    racecar calibrate --sim SCENARIO.toml [--json] [--config PATH --write]
                                                  the same against the simulated car (HIL)

The car needs a straight lane with a wall across its end, and for steering a straight wall on
the `[drive] side`; it checks both with the lidar before it moves and says what is missing.
The procedure (`racecar.calibrate.procedure`) runs inside the daemon (`racecar.car.daemon.Daemon`, the
procedure deciding in the wall follower's place, and with `[joystick] enabled` only while the
dead-man is held): every drive command goes through the same pipeline step and safety gate as
`racecar run`, the run is recorded by `[log]` like any other, and a stop,
a device fault or Ctrl-C ends it braked, with what was measured so far.

Output: a table (old value, measured, uncertainty, samples) and a TOML snippet; `--json` one
object keyed by config key. `--write` puts the measured values into the config file
(`racecar.config.edit`: comments kept, a backup, validated, replaced atomically), only after a
complete calibration. The daemon picks them up on `systemctl reload racecar`. The measured
`[safety]` keys are the car's (`racecar.config.presets.CAR_KEYS`): no preset overrides them.

Exit codes: 0 a complete calibration, 1 it could not run or ended early (the car is in use by
another process, the lane is not enough, a stop), 2 a bad config or argument.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import math
import sys
import tempfile
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from drivers import port_lock
from drivers.types import Scan, Telemetry
from racecar.calibrate.procedure import (
    DEFAULT_MAX_SPEED_MPS,
    PHASES,
    Calibration,
    Estimate,
    drive_config,
)
from racecar.car.joystick import Decision, Mode
from racecar.config import default_config_path, load_config
from racecar.config import edit as config_edit
from racecar.control.command import DriveCommand
from racecar.errors import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK, ConfigError

LOG_LEVEL = logging.INFO  # the daemon's state lines: armed, holds, the gate's stops
_LOGGER = logging.getLogger("racecar")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None,
                        help="config file (default /etc/racecar/config.toml, else the repo's)")
    parser.add_argument("--write", action="store_true",
                        help="write the measured values into the config file (a backup first)")
    parser.add_argument("--only", default=",".join(PHASES), metavar="PARTS",
                        help=f"which parts, comma-separated: {', '.join(PHASES)} (default all)")
    parser.add_argument("--max-speed", type=float, default=DEFAULT_MAX_SPEED_MPS, metavar="M/S",
                        help=f"speed cap of the runs (default {DEFAULT_MAX_SPEED_MPS:g} m/s)")
    parser.add_argument("--sim", type=Path, metavar="SCENARIO.toml",
                        help="calibrate the scenario's simulated car instead (hardware in the loop)")
    parser.add_argument("--json", action="store_true", help="print one JSON object, not a table")
    # For --sim: the calibrating daemon hands its result to the simulator through this file.
    parser.add_argument("--result-file", type=Path, help=argparse.SUPPRESS)


class _Director:
    """The procedure in the joystick's place: its requests as the daemon's `Decision`s."""

    def __init__(self, calibration: Calibration) -> None:
        self.calibration = calibration
        self.finished = False

    def decide(self, scan: Scan, telemetry: Telemetry | None, written: DriveCommand | None,
               may_drive: bool, now_s: float) -> Decision:
        request = self.calibration.step(scan, telemetry, written, may_drive, now_s)
        self.finished = self.calibration.done
        if request.command is None:
            return Decision(Mode.STOP, reason=request.reason)
        return Decision(Mode.TELEOP, command=request.command)


def run(args: argparse.Namespace) -> int:

    phases = [p.strip() for p in args.only.split(",") if p.strip()]
    bad = sorted(set(phases) - set(PHASES))
    if bad or not phases:
        print(f"racecar calibrate: --only {args.only!r}: parts are {', '.join(PHASES)}",
              file=sys.stderr)
        return EXIT_CONFIG
    if not 0.1 <= args.max_speed <= 5.0:
        print("racecar calibrate: --max-speed: must be between 0.1 and 5 m/s", file=sys.stderr)
        return EXIT_CONFIG
    if args.write:
        try:
            config_edit.tomlkit_module()  # before the runs, not after them
        except ConfigError as err:
            print(f"racecar calibrate: --write: {err}", file=sys.stderr)
            return EXIT_CONFIG
    if args.sim is not None:
        return _run_sim(args, phases)
    path = args.config or default_config_path()
    if path is None:
        print("racecar calibrate: no config file (--config PATH)", file=sys.stderr)
        return EXIT_CONFIG
    try:
        config = load_config(path)
    except ConfigError as err:
        print(f"racecar calibrate: config: {err}", file=sys.stderr)
        return EXIT_CONFIG
    from racecar.car.daemon import Daemon
    from racecar.car.lock import car_lock

    calibration = Calibration(config, phases, args.max_speed)
    try:
        with car_lock("racecar calibrate", config) as lock:
            asyncio.run(Daemon(drive_config(config, phases), path,
                               director=_Director(calibration), lock=lock).run())
    except port_lock.CarBusyError as err:
        print(f"racecar calibrate: {err}", file=sys.stderr)
        return EXIT_FAILURE
    complete = calibration.done and not calibration.failed
    outcome = calibration.outcome or "interrupted"
    estimates = calibration.estimates()
    result = {"outcome": outcome, "complete": complete,
              "values": {e.key: _as_json(e) for e in estimates},
              "timed_brakes": calibration.timed_brakes()}
    if args.result_file is not None:
        args.result_file.write_text(json.dumps(result))
    if args.json:
        print(json.dumps(result["values"] if complete else result, indent=2))
    else:
        print(f"calibration: {outcome}")
        print(table(estimates))
        print(snippet(estimates))
    if args.write and not _write(path, {e.key: _rounded(e) for e in estimates}, complete):
        return EXIT_FAILURE
    return EXIT_OK if complete else EXIT_FAILURE


def _write(path: Path | None, values: dict[str, float], complete: bool) -> bool:
    """--write: the measured values into the config file; False (and one line) if not."""
    if not complete or path is None:
        why = "the calibration did not finish" if not complete else "no config file (--config)"
        print(f"racecar calibrate: not written: {why}", file=sys.stderr)
        return False
    try:
        backup = config_edit.set_values(path, values)
    except (ConfigError, OSError) as err:
        print(f"racecar calibrate: not written, {path} unchanged: {err}", file=sys.stderr)
        return False
    print(f"written to {path} (the old file is {backup}); `systemctl reload racecar` applies it",
          file=sys.stderr)
    return True


def _rounded(e: Estimate) -> float:
    """Two significant digits of the uncertainty: the digits beyond it are noise."""
    if e.uncertainty <= 0 or not math.isfinite(e.uncertainty):
        return e.measured
    return round(e.measured, max(0, 1 - math.floor(math.log10(e.uncertainty))))


def _as_json(e: Estimate) -> dict[str, Any]:
    return {"before": e.before, "measured": _rounded(e), "uncertainty": float(f"{e.uncertainty:.2g}"),
            "samples": e.samples}


def table(estimates: Sequence[Estimate]) -> str:
    rows = [("key", "before", "measured", "uncertainty", "samples")]
    rows += [(e.key, f"{e.before:g}", f"{_rounded(e):g}", f"{e.uncertainty:.2g}", str(e.samples))
             for e in estimates]
    return _columns(rows)


def _columns(rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows)


def snippet(estimates: Sequence[Estimate]) -> str:
    """The measured values as TOML, section by section, for a person to paste."""
    lines: list[str] = []
    for section in ("car", "actuation", "safety"):
        keys = [e for e in estimates if e.key.startswith(section + ".")]
        if not keys:
            continue
        lines.append(f"[{section}]")
        if section == "safety":
            lines.append("# the car's measured physics: no preset overrides these "
                         "(racecar/config/presets.py CAR_KEYS)")
        lines += [f"{e.key.split('.', 1)[1]} = {_rounded(e)!r}" for e in keys]
        lines.append("")
    return "\n".join(lines)


def _run_sim(args: argparse.Namespace, phases: Sequence[str]) -> int:
    from racecar.sim import hil
    from racecar.sim.scenario import load_scenario, merge_tables

    try:
        scenario = load_scenario(args.sim)
        path = args.config or default_config_path()
        base = tomllib.loads(path.read_text()) if path is not None else {}
        table_ = merge_tables(base, scenario.config_overrides)
        config = scenario.config(base)
    except (ConfigError, OSError, tomllib.TOMLDecodeError) as err:
        print(f"racecar calibrate: {err}", file=sys.stderr)
        return EXIT_CONFIG
    with tempfile.TemporaryDirectory(prefix="racecar-calibrate-") as tmp:
        result_file = Path(tmp) / "result.json"
        command = ("calibrate", "--only", ",".join(phases), "--max-speed", str(args.max_speed),
                   "--result-file", str(result_file))
        sim = hil.Hil(scenario, config, table_, command)
        try:
            run = asyncio.run(sim.run())
        except hil.HilError as err:
            print(f"racecar calibrate: {err}", file=sys.stderr)
            return EXIT_FAILURE
        if not result_file.is_file():
            print(f"racecar calibrate: the calibration gave no result; its log ends:\n"
                  + "\n".join(sim.log), file=sys.stderr)
            return EXIT_FAILURE
        result = json.loads(result_file.read_text())
    truth = true_values(sim, result["timed_brakes"])
    for key, value in result["values"].items():
        value["true"] = truth.get(key)
    if args.json:
        print(json.dumps(result["values"] if result["complete"] else result, indent=2))
    else:
        print(f"calibration of the simulated car: {result['outcome']} "
              f"(travelled {run.travel_m:.2f} m, ended {run.end_distance_m:.2f} m from the wall)")
        rows = [("key", "before", "measured", "uncertainty", "samples", "true")]
        rows += [(k, f"{v['before']:g}", f"{v['measured']:g}", f"{v['uncertainty']:g}",
                  str(v["samples"]), f"{v['true']:g}") for k, v in result["values"].items()]
        print(_columns(rows))
    values = {key: value["measured"] for key, value in result["values"].items()}
    if args.write and not _write(path, values, result["complete"]):
        return EXIT_FAILURE
    return EXIT_OK if result["complete"] else EXIT_FAILURE


def true_values(sim: Any, timed_brakes: Sequence[Sequence[float]]) -> dict[str, float]:
    """The simulated car's true value of each key the calibration measures. Its delay from
    a brake decided to the braking is the vehicle's plus how long the brakes took to reach the
    emulated VESC (this machine's latency is the HIL car's), averaged over the brakes the
    calibration timed (`timed_brakes`: when each was decided, its weight in the estimate)."""
    act, vehicle = sim.true_actuation, sim.scenario.vehicle
    brakes = [t for t, cmd in sim.arrivals if cmd.brake]
    waits = [(next(b for b in brakes if b >= t) - t, w) for t, w in timed_brakes
             if any(b >= t for b in brakes)]
    total = sum(w for _, w in waits)
    transport = sum(x * w for x, w in waits) / total if total > 0 else 0.0
    return {"car.max_steering_deg": math.degrees(vehicle.max_steering_rad),
            "actuation.speed_to_erpm_gain": act.speed_to_erpm_gain,
            "actuation.duty_per_mps": act.duty_per_mps,
            "actuation.steering_to_servo_gain": act.steering_to_servo_gain,
            "actuation.steering_to_servo_offset": act.steering_to_servo_offset,
            "safety.max_accel_mps2": vehicle.max_accel_mps2,
            "safety.brake_decel_mps2": vehicle.max_decel_mps2,
            "safety.actuation_delay_s": vehicle.actuation_delay_s + transport}
