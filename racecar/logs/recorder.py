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

The channels and their encoding are `racecar.logs.channels`'; this module owns the files.
A message's log time is the caller's time (`time.monotonic()` on the car, simulated time in the
simulator) plus `time_offset_s`, so the car's files show wall-clock dates in Foxglove. Every
file starts with all schemas and channels in its first chunk and is flushed (chunk closed,
fsync) every `flush_period_s`, so a file cut short by a power loss reads, with a streaming
reader, up to its last complete chunk.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from racecar.config import LogConfig
from racecar.errors import ConfigError, install_hint
from racecar.logs.channels import CHANNELS, SCHEMAS, RunChannels, encode, json_bytes

_LOGGER = logging.getLogger(__name__)

MB = 1_000_000  # the config's sizes are decimal megabytes, as disks are sold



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
                              f"({install_hint('log')})") from err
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
                    file.write(topic, round(t * 1e9) + self._offset_ns, encode(topic, t, payload))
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
                       encode("/config", t, payload[:1] + ("rotation",)))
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
        data = json_bytes(message)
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
