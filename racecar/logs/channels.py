"""The channels of a run: their layout and schemas, each item encoded as its JSON message, and
`RunChannels`, the calls that publish a run (the recorder and the live view share them).

Channels (JSON encoding, JSON Schema; Foxglove's well-known schemas where one fits):

    /scan         foxglove.LaserScan   + sensor_time_s, host_time_s, seq, beams (each beam's
                                       drivers.types.Beam: 0 range, 1 no echo, 2 too near,
                                       3 error), detection_range_m; a beam without a range
                                       has range 0 (JSON has no inf or NaN for REP 117's)
    /telemetry    racecar.Telemetry    drivers.types.Telemetry's fields
    /command      racecar.Command      the gated command, the desired one, the gate's verdict, latency
    /wall         racecar.WallEstimate distance, angle, ahead, corner, points used
    /config       racecar.Config       the config in force, at start, on reload, and atop every file
    /log          foxglove.Log
    /truth/pose   foxglove.FrameTransform  world -> lidar (simulator only)
    /truth        racecar.Truth        true pose, speed, wall distance, clearance (simulator only)

A message's log time is the caller's time (`time.monotonic()` on the car, simulated time in the
simulator) plus `time_offset_s`, so the car's files show wall-clock dates in Foxglove; every
message also carries the caller's own time in its fields. Every file starts with all schemas
and channels in its first chunk and is flushed (chunk closed, fsync) every `flush_period_s`, so
a file cut short by a power loss reads, with a streaming reader, up to its last complete chunk.

Owns the encoding only: no thread, no file, no socket (`recorder` and `live_view` own those).
"""

from __future__ import annotations

import abc
import dataclasses
import enum
import json
import logging
import math
import time
from collections.abc import Callable, Mapping
from typing import Any, Self

import numpy as np

from drivers.types import Beam, Scan, Telemetry
from racecar.control.command import DriveCommand
from racecar.control.gate import GateVerdict
from racecar.control.wall_fit import WallEstimate

# ---------------------------------------------------------------------------------------------
# Schemas. Foxglove's are copied from foxglove/schemas (JSON Schema flavour); ours describe the
# JSON that `encode` writes.

_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_INT = {"type": "integer"}


def _object(title: str, description: str, **props: Any) -> dict[str, Any]:
    return {"title": title, "description": description, "type": "object", "properties": props}


_COMMAND = _object("racecar.DriveCommandValue", "a DriveCommand", speed_mps=_NUM,
                   steering_rad=_NUM, brake=_BOOL, reason=_STR)
SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.LaserScan": _object(
        "foxglove.LaserScan", "A single scan from a planar laser range-finder",
        timestamp=_TIME, frame_id=_STR,
        pose={"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}},
        start_angle=_NUM, end_angle=_NUM,
        ranges={"type": "array", "items": _NUM},
        intensities={"type": "array", "items": _NUM},
        sensor_time_s=_NUM, host_time_s=_NUM, seq=_INT,
        beams={"type": "array", "items": {"type": "integer", "enum": [int(b) for b in Beam]},
               "description": "0 range, 1 no echo, 2 too near, 3 error (drivers.types.Beam)"},
        detection_range_m={"type": "number",
                           "description": "how far a beam with no echo proves free space"}),
    "foxglove.FrameTransform": _object(
        "foxglove.FrameTransform", "A transform between two reference frames in 3D space",
        timestamp=_TIME, parent_frame_id=_STR, child_frame_id=_STR, translation=_VEC3,
        rotation=_QUAT),
    "foxglove.Log": _object(
        "foxglove.Log", "A log message", timestamp=_TIME,
        level={"type": "integer", "enum": [0, 1, 2, 3, 4, 5],
               "description": "0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
        message=_STR, name=_STR, file=_STR, line={"type": "integer", "minimum": 0}),
    "racecar.Telemetry": _object(
        "racecar.Telemetry", "One VESC COMM_GET_VALUES reply, SI units (drivers.types.Telemetry)",
        **{f.name: (_INT if f.type in ("int", int) else _NUM)
           for f in dataclasses.fields(Telemetry)}),
    "racecar.Command": _object(
        "racecar.Command", "The gated command, the desired one, and the gate's verdict",
        time_s=_NUM, command=_COMMAND, desired={"anyOf": [_COMMAND, {"type": "null"}]},
        stop=_BOOL, latency_s=_NUM_OR_NULL,
        verdict={"anyOf": [{"type": "null"}, _object(
            "racecar.GateVerdict", "racecar.control.gate.GateVerdict", reason=_STR,
            assumed_speed_mps=_NUM, stopping_distance_m=_NUM, latched=_BOOL,
            front_m=_NUM_OR_NULL, left_m=_NUM_OR_NULL, right_m=_NUM_OR_NULL, path_hits=_INT,
            steering_rad=_NUM, swept_m=_NUM, speed_cap_mps=_NUM_OR_NULL,
            lone_points=_INT)]}),
    "racecar.WallEstimate": _object(
        "racecar.WallEstimate", "The fitted wall in the lidar frame", time_s=_NUM,
        distance_m=_NUM, angle_rad=_NUM, ahead_m=_NUM, corner=_BOOL, points=_INT),
    "racecar.Config": _object(
        "racecar.Config", "The config in force", time_s=_NUM, reason=_STR,
        config={"type": "object"}),
    "racecar.Truth": _object(
        "racecar.Truth", "The simulator's truth", time_s=_NUM, x_m=_NUM, y_m=_NUM,
        heading_rad=_NUM, speed_mps=_NUM, wall_distance_m=_NUM_OR_NULL,
        clearance_m=_NUM_OR_NULL),
}

# topic -> schema name, in the order the channels are registered.
CHANNELS: dict[str, str] = {
    "/scan": "foxglove.LaserScan",
    "/telemetry": "racecar.Telemetry",
    "/command": "racecar.Command",
    "/wall": "racecar.WallEstimate",
    "/config": "racecar.Config",
    "/log": "foxglove.Log",
    "/truth/pose": "foxglove.FrameTransform",
    "/truth": "racecar.Truth",
}

LIDAR_FRAME = "lidar"
WORLD_FRAME = "world"


def _finite(x: float) -> float | None:
    """JSON has no NaN or infinity: None stands for "no value" (a cone unused, no wall seen)."""
    return x if math.isfinite(x) else None


def _stamp(t: float) -> dict[str, int]:
    ns = max(0, round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _cmd(c: DriveCommand) -> dict[str, Any]:
    return {"speed_mps": c.speed_mps, "steering_rad": c.steering_rad, "brake": c.brake,
            "reason": str(getattr(c.reason, "value", c.reason))}


def is_stop(cmd: DriveCommand) -> bool:
    """A command that holds the car: a brake, or zero speed with a reason (as the simulator counts)."""
    return cmd.brake or (cmd.speed_mps == 0.0 and bool(cmd.reason))


def _json_value(value: Any) -> Any:
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, tuple):
        return [_json_value(v) for v in value]
    if isinstance(value, Mapping):  # a controller's options
        return {k: _json_value(v) for k, v in value.items()}
    if isinstance(value, float):
        return _finite(value)
    return value


def config_as_dict(config: Any) -> dict[str, Any]:
    """A config dataclass (sections nested) as JSON values: enums by value, tuples as lists."""
    return {f.name: (config_as_dict(v) if dataclasses.is_dataclass(v) else _json_value(v))
            for f in dataclasses.fields(config) for v in (getattr(config, f.name),)}


# Python logging levels -> foxglove.Log levels.
def _fox_level(level: int) -> int:
    if level >= logging.CRITICAL:
        return 5
    if level >= logging.ERROR:
        return 4
    if level >= logging.WARNING:
        return 3
    if level >= logging.INFO:
        return 2
    return 1 if level > logging.NOTSET else 0


def encode(topic: str, t: float, payload: tuple[Any, ...]) -> dict[str, Any]:
    """The JSON object for one queued item (runs in the writer thread)."""
    if topic == "/scan":
        (scan,) = payload
        ranges = np.where(scan.valid, np.nan_to_num(scan.ranges_m, nan=0.0), 0.0)
        msg = {"timestamp": _stamp(t), "frame_id": LIDAR_FRAME,
               "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
               "start_angle": float(scan.angles_rad[0]) if scan.angles_rad.size else 0.0,
               "end_angle": float(scan.angles_rad[-1]) if scan.angles_rad.size else 0.0,
               # Millimetres are the sensor's resolution: more digits are only bytes.
               "ranges": np.round(ranges.astype(np.float64), 4).tolist(),
               "intensities": ([] if scan.intensities is None
                               else np.asarray(scan.intensities, np.float64).tolist()),
               "sensor_time_s": scan.sensor_time_s, "host_time_s": scan.host_time_s,
               "seq": scan.seq, "beams": scan.beams.tolist(),
               "detection_range_m": scan.detection_range_m}
        return msg
    if topic == "/telemetry":
        (tel,) = payload
        return {f.name: getattr(tel, f.name) for f in dataclasses.fields(Telemetry)}
    if topic == "/command":
        cmd, verdict, desired, latency_s = payload
        v = None if verdict is None else {
            "reason": str(verdict.reason.value), "assumed_speed_mps": verdict.assumed_speed_mps,
            "stopping_distance_m": verdict.stopping_distance_m, "latched": verdict.latched,
            "front_m": _finite(verdict.front_m), "left_m": _finite(verdict.left_m),
            "right_m": _finite(verdict.right_m), "path_hits": verdict.path_hits,
            "steering_rad": verdict.steering_rad, "swept_m": verdict.swept_m,
            "speed_cap_mps": _finite(verdict.speed_cap_mps),
            "lone_points": verdict.lone_points}
        return {"time_s": t, "command": _cmd(cmd), "stop": is_stop(cmd),
                "desired": None if desired is None else _cmd(desired),
                "latency_s": latency_s, "verdict": v}
    if topic == "/wall":
        (wall,) = payload
        return {"time_s": t, "distance_m": wall.distance_m, "angle_rad": wall.angle_rad,
                "ahead_m": wall.ahead_m, "corner": wall.corner, "points": wall.points}
    if topic == "/config":
        config, reason = payload
        return {"time_s": t, "reason": reason, "config": config_as_dict(config)}
    if topic == "/log":
        level, text, name = payload
        return {"timestamp": _stamp(t), "level": _fox_level(level), "message": text,
                "name": name, "file": "", "line": 0}
    if topic == "/truth/pose":
        x, y, heading = payload
        return {"timestamp": _stamp(t), "parent_frame_id": WORLD_FRAME,
                "child_frame_id": LIDAR_FRAME, "translation": {"x": x, "y": y, "z": 0.0},
                "rotation": {"x": 0.0, "y": 0.0, "z": math.sin(heading / 2.0),
                             "w": math.cos(heading / 2.0)}}
    x, y, heading, speed, wall_m, clearance_m = payload  # /truth
    return {"time_s": t, "x_m": x, "y_m": y, "heading_rad": heading, "speed_mps": speed,
            "wall_distance_m": _finite(wall_m), "clearance_m": _finite(clearance_m)}


def json_bytes(message: dict[str, Any]) -> bytes:
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()


def encode_message(topic: str, t: float, payload: tuple[Any, ...]) -> bytes:
    """One `RunChannels` item as its channel's JSON message, byte for byte as a run file has it."""
    return json_bytes(encode(topic, t, payload))


class RunChannels(abc.ABC):
    """The calls that publish a run, shared by the recorder and the live view (racecar.logs.live_view)
    so that the daemon calls both the same way and both carry the same channels.

    Each call becomes (topic, time_s, payload) items for `_put`, payloads being references to
    the caller's immutable values; `encode_message` turns an item into its channel's JSON.
    """

    # The config last given to `config()`, with its time: what a new file or client starts with.
    _last_config: tuple[float, tuple[Any, ...]] | None

    def scan(self, scan: Scan) -> None:
        """A raw scan, stamped with its host receive time."""
        self._put("/scan", scan.host_time_s, (scan,))

    def telemetry(self, telemetry: Telemetry) -> None:
        self._put("/telemetry", telemetry.host_time_s, (telemetry,))

    def command(self, cmd: DriveCommand, verdict: GateVerdict | None, wall: WallEstimate | None,
                time_s: float, *, desired: DriveCommand | None = None,
                latency_s: float | None = None) -> None:
        """A command sent to the motor at `time_s`, with what led to it.

        `verdict` and `desired` are the gate's (None for a stop that did not come from the
        pipeline, e.g. the supervisor's); `wall` the wall follower's estimate of the same step
        (None in straight mode or when the fit failed); `latency_s` scan arrival to command.
        """
        self._put("/command", time_s, (cmd, verdict, desired, latency_s))
        if wall is not None:
            self._put("/wall", time_s, (wall,))

    def config(self, config: Any, time_s: float, reason: str = "start") -> None:
        """The config now in force (`racecar.config.Config`): at start and after each reload."""
        payload = (config, reason)
        self._last_config = (time_s, payload)
        self._put("/config", time_s, payload)

    def log(self, level: int, text: str, time_s: float, name: str = "racecar") -> None:
        """A log line; `level` is a Python logging level."""
        self._put("/log", time_s, (level, text, name))

    @abc.abstractmethod
    def close(self) -> object:
        """Finish; later calls are dropped. Idempotent; returns the stats so far."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @abc.abstractmethod
    def _put(self, topic: str, time_s: float, payload: tuple[Any, ...]) -> None:
        """Take one item, never blocking the caller."""


def monotonic_to_wall_s() -> float:
    """The offset that turns `time.monotonic()` into wall-clock time, read once at the start of
    a run: log times then follow the monotonic clock, so a wall-clock jump mid-run cannot make
    them go backwards."""
    return time.time() - time.monotonic()


class LogHandler(logging.Handler):
    """Forwards log records to the /log channel of a recorder or a live view (non-blocking, like
    every producer)."""

    def __init__(self, sink: RunChannels, clock: Callable[[], float] = time.monotonic,
                 level: int = logging.INFO) -> None:
        super().__init__(level)
        self._sink = sink
        self._clock = clock

    def emit(self, record: logging.LogRecord) -> None:
        self._sink.log(record.levelno, record.getMessage(), self._clock(), record.name)
