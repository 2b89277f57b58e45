"""Record a run as MCAP files: every scan, telemetry sample, command, gate verdict, wall
estimate, config, log line and (in the simulator) the truth, for `racecar report` and Foxglove.

What it owns: the channel layout and schemas of a run file,
the writer thread, file rotation at `file_size_limit_mb`, and the folder's disk budget (the
oldest run files are deleted first). What it must not do: block or slow the control loop, or
change anything the car does. The calls the loop makes (`scan`, `telemetry`, `command`, `log`,
`truth`, `config`) only put a reference to an immutable value on a bounded queue; when the
queue is full the item is dropped and counted, never waited for (only the lock-step simulator,
whose time is its own, may ask to wait: `wait_when_full`). Encoding to JSON, compression
and disk I/O happen in the writer thread.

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
"""

from __future__ import annotations

import abc
import dataclasses
import enum
import json
import logging
import math
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Self

import numpy as np

from drivers.types import Beam, Scan, Telemetry
from racecar.command import DriveCommand
from racecar.config import LogConfig
from racecar.errors import ConfigError
from racecar.safety import GateVerdict
from racecar.wall_follower import WallEstimate

_LOGGER = logging.getLogger(__name__)

MB = 1_000_000  # the config's sizes are decimal megabytes, as disks are sold



# ---------------------------------------------------------------------------------------------
# Schemas. Foxglove's are copied from foxglove/schemas (JSON Schema flavour); ours describe the
# JSON that `_encode` writes.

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
            "racecar.GateVerdict", "racecar.safety.GateVerdict", reason=_STR,
            assumed_speed_mps=_NUM, stopping_distance_m=_NUM, latched=_BOOL,
            front_m=_NUM_OR_NULL, left_m=_NUM_OR_NULL, right_m=_NUM_OR_NULL, path_hits=_INT,
            steering_rad=_NUM, swept_m=_NUM, speed_cap_mps=_NUM_OR_NULL)]}),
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


def _encode(topic: str, t: float, payload: tuple[Any, ...]) -> dict[str, Any]:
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
            "speed_cap_mps": _finite(verdict.speed_cap_mps)}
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


def _json_bytes(message: dict[str, Any]) -> bytes:
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()


def encode_message(topic: str, t: float, payload: tuple[Any, ...]) -> bytes:
    """One `RunChannels` item as its channel's JSON message, byte for byte as a run file has it."""
    return _json_bytes(_encode(topic, t, payload))


class RunChannels(abc.ABC):
    """The calls that publish a run, shared by the recorder and the live view (racecar.live_view)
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


@dataclass(frozen=True, slots=True)
class RecorderStats:
    """What the recorder has done so far (read from any thread; a snapshot)."""

    queued: int  # accepted onto the queue
    dropped: int  # refused because the queue was full (or after a write error)
    written: int  # messages written to files
    files: tuple[Path, ...]  # every file this recorder opened, oldest first (some may be deleted)
    deleted: tuple[Path, ...]  # files removed to keep the disk budget
    error: str | None  # the write error that stopped recording, if any


_STOP = object()  # the queue's end marker


class Recorder(RunChannels):
    """Records one run. Thread-safe, non-blocking producers; one writer thread.

    Use as a context manager, or call `close()`: it drains what is queued, finishes the file
    (its summary makes it seekable) and joins the writer.
    """

    def __init__(self, config: LogConfig, *, run_name: str | None = None,
                 time_offset_s: float = 0.0, wall_clock: Callable[[], float] = time.time,
                 wait_when_full: bool = False, world: dict[str, str] | None = None) -> None:
        """`wait_when_full` is for the lock-step simulator only, whose time is not the wall
        clock's: there a full queue waits for the writer, so the record is complete. A loop
        that drives a car must leave it False (full: drop and count). `world` is the
        simulator's map ("path", "sha256"), written atop every file as the `map` metadata."""
        try:
            import mcap.writer  # noqa: F401 - fail here, in the caller, not in the thread
        except ImportError as err:  # pragma: no cover - depends on the install
            raise ConfigError("log.enabled: recording needs the mcap package "
                              "(pip install 'racecar[log]')") from err
        self._cfg = config
        self._folder = Path(config.folder)
        self._folder.mkdir(parents=True, exist_ok=True)
        self.run_name = run_name or time.strftime("run-%Y%m%d-%H%M%S", time.gmtime(wall_clock()))
        self._offset_ns = round(time_offset_s * 1e9)
        self._limit_bytes = int(config.file_size_limit_mb * MB)
        self._budget_bytes = int(config.disk_budget_mb * MB)
        # Rotation is checked when a chunk closes, so a chunk is a small part of a file.
        self._chunk_bytes = max(4096, min(256 * 1024, self._limit_bytes // 8))
        self._wait = wait_when_full
        self._world = dict(world or {})
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=config.queue_size)
        self._lock = threading.Lock()  # guards the counters below against torn snapshots
        self._queued = self._dropped = self._written = 0
        self._files: list[Path] = []
        self._deleted: list[Path] = []
        self._error: str | None = None
        self._closed = False
        # The last config, written again atop every new file so each file stands alone.
        self._last_config: tuple[float, tuple[Any, ...]] | None = None
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    # --- the producers' API (RunChannels' calls and `truth`): never blocks -----------------

    def truth(self, time_s: float, pose: tuple[float, float, float], speed_mps: float,
              wall_distance_m: float, clearance_m: float) -> None:
        """The simulator's truth: the lidar's pose (x m, y m, heading rad) in the world, the
        true speed, distance to the followed wall (inf/NaN: none) and footprint clearance."""
        x, y, heading = pose
        self._put("/truth/pose", time_s, pose)
        self._put("/truth", time_s, (x, y, heading, speed_mps, wall_distance_m, clearance_m))

    @property
    def stats(self) -> RecorderStats:
        with self._lock:
            return RecorderStats(self._queued, self._dropped, self._written, tuple(self._files),
                                 tuple(self._deleted), self._error)

    def close(self, timeout_s: float = 10.0) -> RecorderStats:
        """Write what is queued, finish the file and stop the writer. Idempotent."""
        if not self._closed:
            self._closed = True
            # The writer is draining, so room appears; a wedged disk must not hang shutdown.
            try:
                self._queue.put(_STOP, timeout=timeout_s)
            except queue.Full:
                pass
            self._thread.join(timeout_s)
        return self.stats

    def _put(self, topic: str, time_s: float, payload: tuple[Any, ...]) -> None:
        if self._closed or self._error is not None:
            with self._lock:
                self._dropped += 1
            return
        try:
            self._queue.put((topic, time_s, payload), block=self._wait)
        except queue.Full:
            with self._lock:
                self._dropped += 1
            return
        with self._lock:
            self._queued += 1

    # --- the writer thread -----------------------------------------------------------------

    def _run(self) -> None:
        file: _RunFile | None = None
        next_flush = time.monotonic() + self._cfg.flush_period_s
        try:
            while True:
                timeout = max(0.0, next_flush - time.monotonic())
                try:
                    item = self._queue.get(timeout=timeout)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None:
                    if file is None:
                        file = self._open(len(self._files))
                    topic, t, payload = item
                    file.write(topic, round(t * 1e9) + self._offset_ns, _encode(topic, t, payload))
                    with self._lock:
                        self._written += 1
                    if file.size() >= self._limit_bytes:
                        file.close()
                        file = None
                if time.monotonic() >= next_flush:
                    if file is not None:
                        file.flush()
                    next_flush = time.monotonic() + self._cfg.flush_period_s
        except Exception as err:  # noqa: BLE001 - a full disk must not take the car down
            with self._lock:
                self._error = f"{type(err).__name__}: {err}"
            _LOGGER.error("recording stopped: %s", self._error)
            self._discard_queue()
        finally:
            if file is not None:
                try:
                    file.close()
                except Exception as err:  # noqa: BLE001 - as above
                    _LOGGER.error("recording: could not finish %s: %s", file.path, err)

    def _discard_queue(self) -> None:
        """After a write error: count what was queued as dropped and let close() through."""
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            if item is not _STOP:
                with self._lock:
                    self._dropped += 1

    def _open(self, index: int) -> _RunFile:
        self._enforce_budget()
        path = self._folder / f"{self.run_name}-{index:03d}.mcap"
        file = _RunFile(path, self._chunk_bytes, self.run_name, index, self._world)
        with self._lock:
            self._files.append(path)
        if index > 0 and self._last_config is not None:
            t, payload = self._last_config
            file.write("/config", round(t * 1e9) + self._offset_ns,
                       _encode("/config", t, payload[:1] + ("rotation",)))
        return file

    def _enforce_budget(self) -> None:
        """Delete the oldest run files until they and a full new file fit in the budget."""
        files = sorted((p for p in self._folder.glob("*.mcap") if p.is_file()),
                       key=lambda p: (p.stat().st_mtime, p.name))
        total = sum(p.stat().st_size for p in files)
        for p in files:
            if total + self._limit_bytes <= self._budget_bytes:
                break
            size = p.stat().st_size
            p.unlink()
            total -= size
            with self._lock:
                self._deleted.append(p)
            _LOGGER.info("recording: deleted %s to keep %s under %.0f MB", p.name, self._folder,
                         self._budget_bytes / MB)


class _RunFile:
    """One MCAP file with every channel registered up front (writer thread only)."""

    def __init__(self, path: Path, chunk_bytes: int, run_name: str, index: int,
                 world: dict[str, str]) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = path
        self._stream: IO[bytes] = open(path, "wb")
        self._writer = Writer(self._stream, chunk_size=chunk_bytes,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="racecar")
        schema_ids = {name: self._writer.register_schema(
            name, "jsonschema", json.dumps(schema).encode()) for name, schema in SCHEMAS.items()}
        self._channels = {topic: self._writer.register_channel(topic, "json", schema_ids[name])
                          for topic, name in CHANNELS.items()}
        self._writer.add_metadata("racecar", {"run": run_name, "file_index": str(index)})
        if world:
            self._writer.add_metadata("map", world)
        self._seq = 0
        # Schemas and channels in a complete chunk of their own, on disk before any message.
        self.flush()

    def write(self, topic: str, log_time_ns: int, message: dict[str, Any]) -> None:
        data = _json_bytes(message)
        self._writer.add_message(self._channels[topic], log_time=log_time_ns, data=data,
                                 publish_time=log_time_ns, sequence=self._seq)
        self._seq += 1

    def size(self) -> int:
        """Bytes written so far. The chunk being built is not counted, so a file ends at most one
        (compressed) chunk past the limit."""
        return self._stream.tell()

    def flush(self) -> None:
        self._writer.flush()
        os.fsync(self._stream.fileno())

    def close(self) -> None:
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()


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
