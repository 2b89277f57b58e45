"""A recorded run read back from its MCAP file, and what it did: the seed's score, the stop
events, the latency and rate statistics, and the table `racecar report` prints.

Files are read with MCAP's streaming reader, front to back, so a file cut short by a power loss
reports everything up to its last complete chunk (and says it was cut short). Files written
before the beam classes read as they were recorded: a range of 0 is an error. Needs the `mcap`
package (the `log` extra), imported when a file is read; never touches a device or a config file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.types import Beam


@dataclass(slots=True)
class StopEvent:
    """A stretch of stop commands: when it began (s from the run's start), why, how long."""

    start_s: float
    reason: str
    duration_s: float | None  # None: the run ended stopped
    speed_before_mps: float  # the last command's speed before the stop
    stopping_distance_m: float | None  # the gate's, when the gate stopped the car
    position: tuple[float, float] | None  # true (x, y) at the stop, simulator only
    # Other reasons the car stayed stopped for, in the order they came: a hold for late scans
    # that an obstacle then keeps going is one stop, and both causes belong in its story.
    then: list[str] = field(default_factory=list)
    # The path the gate tested on the stop's first command: steering (rad) and length (m,
    # racecar.control.gate.GateVerdict.swept_m); None when the gate did not test one.
    tested: tuple[float, float] | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"start_s": round(self.start_s, 3), "reason": self.reason,
                "duration_s": None if self.duration_s is None else round(self.duration_s, 3),
                "speed_before_mps": round(self.speed_before_mps, 3),
                "stopping_distance_m": _r(self.stopping_distance_m, 3),
                "position": None if self.position is None else [round(v, 3) for v in self.position],
                "then": list(self.then)}


@dataclass(slots=True)
class Run:
    """Everything `racecar report` uses from one file, as arrays over time (s, caller's clock)."""

    path: Path
    truncated: bool = False  # the file ended before its footer: cut short
    config: dict[str, Any] | None = None
    scan_time_s: list[float] = field(default_factory=list)  # host receive time
    scan_sensor_s: list[float] = field(default_factory=list)
    scan_angles: list[tuple[float, float, int]] = field(default_factory=list)
    scan_ranges: list[np.ndarray] = field(default_factory=list)  # 0 where the beam was invalid
    scan_beams: list[np.ndarray] = field(default_factory=list)  # drivers.types.Beam per beam
    scan_detection_m: list[float] = field(default_factory=list)  # 0: not recorded
    cmd: list[tuple[float, float, float, bool, str, float | None, float | None]] = field(
        default_factory=list)  # time, speed, steering, stop, reason, latency, stopping distance
    tested: list[tuple[float, float] | None] = field(
        default_factory=list)  # per command: the gate's path (see StopEvent.tested)
    wall: list[tuple[float, float]] = field(default_factory=list)  # time, distance
    truth: list[tuple[float, float, float, float, float]] = field(
        default_factory=list)  # time, x, y, heading, wall distance (NaN: none)
    telemetry_time_s: list[float] = field(default_factory=list)
    logs: int = 0
    map: dict[str, str] | None = None  # the simulator's map: "path" (the YAML), "sha256"

    @property
    def following(self) -> bool:
        return self.config is not None and self.config["drive"]["mode"] == "wall_follow"

    @property
    def desired_m(self) -> float | None:
        return self.config["drive"]["desired_distance_m"] if self.following else None

    @property
    def start_s(self) -> float:
        """The run's first instant: its first scan or command."""
        firsts = [xs[0] for xs in (self.scan_time_s, [c[0] for c in self.cmd]) if xs]
        return min(firsts) if firsts else 0.0


def _r(x: float | None, digits: int = 4) -> float | None:
    return None if x is None or not math.isfinite(x) else round(x, digits)


def read_run(path: Path) -> Run:
    """Read a run file front to back; a file cut short yields what its complete chunks hold.

    Raises McapError when the file is not MCAP at all (its first magic is wrong).
    """
    from mcap.exceptions import InvalidMagic
    from mcap.reader import NonSeekingReader

    run = Run(path)
    with open(path, "rb") as f:
        # File order, which is the order the recorder was called in; log-time order would
        # load the whole file before the first message, and lose it all at a cut.
        messages = NonSeekingReader(f).iter_messages(log_time_order=False)
        first = True
        while True:
            try:
                _schema, channel, message = next(messages)
            except StopIteration:
                break
            except InvalidMagic:
                if first:
                    raise
                run.truncated = True  # cut inside the closing magic
                break
            except Exception:  # noqa: BLE001 - a record cut short: EndOfFile, struct.error,
                # or the decompressor's own error type (zstandard, lz4) for a partial chunk
                run.truncated = True
                break
            first = False
            _add(run, channel.topic, json.loads(message.data))
    run.map = _map_metadata(path)
    return run


def _map_metadata(path: Path) -> dict[str, str] | None:
    """The `map` metadata the simulator writes atop a run file on a map (None without)."""
    from mcap.reader import NonSeekingReader

    with open(path, "rb") as f:
        try:
            for record in NonSeekingReader(f).iter_metadata():
                if record.name == "map":
                    return dict(record.metadata)
        except Exception:  # noqa: BLE001 - a file cut short: its messages are read already
            return None
    return None


def _add(run: Run, topic: str, m: dict[str, Any]) -> None:
    if topic == "/scan":
        run.scan_time_s.append(m["host_time_s"])
        run.scan_sensor_s.append(m["sensor_time_s"])
        ranges = np.asarray(m["ranges"], dtype=np.float32)
        run.scan_angles.append((m["start_angle"], m["end_angle"], ranges.size))
        run.scan_ranges.append(ranges)
        beams = m.get("beams")  # older files: a range of 0 was every beam without one
        run.scan_beams.append(np.where(ranges > 0.0, Beam.RANGE, Beam.ERROR).astype(np.uint8)
                              if beams is None else np.asarray(beams, dtype=np.uint8))
        run.scan_detection_m.append(m.get("detection_range_m", 0.0))
    elif topic == "/command":
        c, v = m["command"], m["verdict"]
        stopping = v["stopping_distance_m"] if v is not None and v["reason"] else None
        run.cmd.append((m["time_s"], c["speed_mps"], c["steering_rad"], m["stop"], c["reason"],
                        m["latency_s"], stopping))
        run.tested.append(None if stopping is None or "swept_m" not in v
                          else (v["steering_rad"], v["swept_m"]))
    elif topic == "/wall":
        run.wall.append((m["time_s"], m["distance_m"]))
    elif topic == "/truth":
        wall = m["wall_distance_m"]
        run.truth.append((m["time_s"], m["x_m"], m["y_m"], m["heading_rad"],
                          math.nan if wall is None else wall))
    elif topic == "/telemetry":
        run.telemetry_time_s.append(m["host_time_s"])
    elif topic == "/config":
        run.config = m["config"]
    elif topic == "/log":
        run.logs += 1


def seed_score(errors_m: np.ndarray) -> float:
    """The seed's metric (report §3.1): 1 / (1 + 0.5 * mean |distance - desired|)."""
    return 1.0 / (1.0 + 0.5 * float(np.mean(errors_m)))


def score(run: Run) -> tuple[float | None, float | None, str | None]:
    """(score, mean |error| m, source): the truth when recorded, else the wall estimates."""
    desired = run.desired_m
    if desired is None:
        return None, None, None
    for source, values in (("truth", [t[4] for t in run.truth]), ("estimate", [w[1] for w in run.wall])):
        d = np.asarray(values, dtype=np.float64)
        d = d[np.isfinite(d)]
        if d.size:
            errors = np.abs(d - desired)
            return seed_score(errors), float(errors.mean()), source
    return None, None, None


def stop_events(run: Run) -> list[StopEvent]:
    """Each run of consecutive stop commands, from its first command to the next non-stop."""
    events: list[StopEvent] = []
    start = run.start_s
    truth_t = np.asarray([t[0] for t in run.truth])
    speed_before = 0.0
    current: StopEvent | None = None
    tested = run.tested if len(run.tested) == len(run.cmd) else [None] * len(run.cmd)
    for (t, speed, _steer, stop, reason, _lat, stopping), path in zip(run.cmd, tested):
        if not stop:
            if current is not None:
                current.duration_s = t - start - current.start_s
                current = None
            speed_before = speed
        elif current is None:
            pos = None
            if truth_t.size:
                i = min(int(np.searchsorted(truth_t, t, side="right")) - 1, truth_t.size - 1)
                row = run.truth[max(i, 0)]
                pos = (row[1], row[2])
            current = StopEvent(t - start, reason or "stopped", None, speed_before, stopping, pos,
                                tested=path)
            events.append(current)
        elif reason and reason != current.reason and reason not in current.then:
            current.then.append(reason)
    return events


def _stats_ms(values: list[float]) -> dict[str, float | None]:
    a = np.asarray(values, dtype=np.float64) * 1e3
    if not a.size:
        return {"median_ms": None, "p99_ms": None, "max_ms": None}
    return {"median_ms": round(float(np.median(a)), 3),
            "p99_ms": round(float(np.percentile(a, 99)), 3), "max_ms": round(float(a.max()), 3)}


def rate_stats(times_s: list[float]) -> dict[str, float | int | None]:
    """Mean rate, median and longest interval, and the gaps longer than 1.5 median intervals."""
    t = np.asarray(times_s, dtype=np.float64)
    if t.size < 2 or t[-1] <= t[0]:
        return {"rate_hz": None, "median_period_ms": None, "max_gap_ms": None, "gaps": 0}
    dt = np.diff(t)
    median = float(np.median(dt))
    return {"rate_hz": round((t.size - 1) / float(t[-1] - t[0]), 3),
            "median_period_ms": round(median * 1e3, 3), "max_gap_ms": round(float(dt.max()) * 1e3, 3),
            "gaps": int(np.count_nonzero(dt > 1.5 * median))}


def summarise(run: Run) -> dict[str, Any]:
    """The report of one run as JSON-ready values."""
    value, error, source = score(run)
    stops = stop_events(run)
    times = [xs for xs in (run.scan_time_s, [c[0] for c in run.cmd]) if xs]
    duration = max(x[-1] for x in times) - run.start_s if times else 0.0
    return {
        "file": str(run.path), "truncated": run.truncated, "duration_s": round(duration, 3),
        "scans": len(run.scan_time_s), "commands": len(run.cmd),
        "telemetry": len(run.telemetry_time_s), "logs": run.logs,
        "desired_distance_m": run.desired_m, "score": _r(value), "mean_abs_error_m": _r(error),
        "score_source": source, "stops": len(stops), "stop_events": [s.as_dict() for s in stops],
        "latency": _stats_ms([c[5] for c in run.cmd if c[5] is not None]),
        # The sensor's own clock: the scan rate without the host's scheduling jitter.
        "scan_rate": rate_stats(run.scan_sensor_s),
        "command_rate": rate_stats([c[0] for c in run.cmd]),
    }


_COLUMNS = (  # header, width, how to get it from a summary
    ("run", 28, lambda s: Path(s["file"]).name + ("*" if s["truncated"] else "")),
    ("time s", 8, lambda s: f"{s['duration_s']:.1f}"),
    ("scans", 7, lambda s: str(s["scans"])),
    ("scan Hz", 8, lambda s: _fmt(s["scan_rate"]["rate_hz"], 1)),
    ("score", 7, lambda s: _fmt(s["score"], 4)),
    ("|err| m", 8, lambda s: _fmt(s["mean_abs_error_m"], 3)),
    ("from", 8, lambda s: s["score_source"] or "-"),
    ("stops", 6, lambda s: str(s["stops"])),
    ("lat med ms", 11, lambda s: _fmt(s["latency"]["median_ms"], 2)),
    ("lat p99 ms", 11, lambda s: _fmt(s["latency"]["p99_ms"], 2)),
)


def _fmt(x: float | None, digits: int) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def table(summaries: list[dict[str, Any]]) -> str:
    """One row a run; `*` marks a file cut short."""
    lines = ["  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w, _) in enumerate(_COLUMNS))]
    for s in summaries:
        lines.append("  ".join(get(s).rjust(w) if i else get(s).ljust(w)
                               for i, (_, w, get) in enumerate(_COLUMNS)))
    return "\n".join(lines)


def stops_text(summary: dict[str, Any]) -> list[str]:
    name = Path(summary["file"]).name
    out = []
    for e in summary["stop_events"]:
        lasted = "to the end" if e["duration_s"] is None else f"for {e['duration_s']:.3f} s"
        extra = ("" if e["stopping_distance_m"] is None
                 else f", stopping distance {e['stopping_distance_m']:.3f} m")
        why = ", then ".join([e["reason"], *e["then"]])
        out.append(f"{name}: stop at {e['start_s']:.3f} s ({why}) {lasted}, "
                   f"from {e['speed_before_mps']:.2f} m/s{extra}")
    return out


