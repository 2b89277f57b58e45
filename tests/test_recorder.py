"""The run recorder: a synthetic run written as MCAP reads back with the `mcap` reader (channels,
schemas, messages); a full queue drops and counts instead of waiting; files rotate at the size
limit and the folder stays under the disk budget; a file cut short (power loss, or still being
written) reads up to its last complete chunk with the streaming reader; a write error stops
recording, not the caller."""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

import racecar.logs.recorder as recorder_module
from drivers.types import Beam, Scan, Telemetry, beams_where
from racecar.config import Config, parse_section
from racecar.control.command import DriveCommand, StopReason
from racecar.control.gate import GateVerdict
from racecar.control.wall_fit import WallEstimate
from racecar.errors import ConfigError
from racecar.logs.channels import CHANNELS, LogHandler
from racecar.logs.recorder import LogConfig, Recorder

ANGLES = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 1081)
PERIOD_S = 0.025


def scan_at(i: int, rng: np.random.Generator | None = None) -> Scan:
    """A scan of a wall 0.5 m to the left, beam 0..9 invalid; noisy when `rng` is given."""
    ranges = np.full(ANGLES.size, 3.0, dtype=np.float32)
    if rng is not None:
        ranges += rng.normal(0.0, 0.05, ANGLES.size).astype(np.float32)
    valid = np.ones(ANGLES.size, dtype=bool)
    valid[:10] = False
    ranges[:10] = np.nan
    return Scan(ranges, ANGLES, beams_where(valid), sensor_time_s=100.0 + i * PERIOD_S,
                host_time_s=i * PERIOD_S, seq=i)


def telemetry_at(t: float) -> Telemetry:
    return Telemetry(erpm=4614.0, duty=0.06, input_voltage_v=11.1, motor_current_a=1.5,
                     input_current_a=0.5, fet_temp_c=30.0, motor_temp_c=31.0, fault_code=0,
                     tachometer=10, tachometer_abs=12, host_time_s=t)


def record_synthetic_run(rec: Recorder, n: int, config: Config = Config(), *,
                         stops: tuple[tuple[int, int, str], ...] = (),
                         wall_m: Any = lambda i: 0.5, truth: bool = False,
                         rng: np.random.Generator | None = None) -> None:
    """`n` scans, each with a telemetry sample, a command and a wall estimate; the commands in
    each [first, last) of `stops` are the gate's stops for that reason."""
    rec.config(config, 0.0)
    rec.log(logging.INFO, "started", 0.0)
    for i in range(n):
        t = i * PERIOD_S
        rec.scan(scan_at(i, rng))
        rec.telemetry(telemetry_at(t))
        reason = next((r for a, b, r in stops if a <= i < b), "")
        if reason:
            cmd = DriveCommand(0.0, 0.05, brake=True, reason=StopReason(reason))
            verdict = GateVerdict(StopReason(reason), 1.0, 0.36, True, path_hits=3)
        else:
            cmd = DriveCommand(1.0, 0.05)
            verdict = GateVerdict(StopReason.NONE, 1.0, 0.36, False)
        wall = WallEstimate(wall_m(i), 0.01, wall_m(i), False, 200)
        rec.command(cmd, verdict, wall, t + 0.002, desired=DriveCommand(1.0, 0.05),
                    latency_s=0.002)
        if truth:
            rec.truth(t, (0.1 * i, 0.0, 0.0), 1.0, wall_m(i), 0.4)


def messages(path: Path) -> list[tuple[str, str, dict[str, Any]]]:
    """(topic, schema name, decoded JSON) of every message, with the seeking reader."""
    with open(path, "rb") as f:
        return [(ch.topic, schema.name, json.loads(m.data, parse_constant=_no_nan))
                for schema, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def _no_nan(name: str) -> float:
    raise AssertionError(f"{name} is not JSON")


def test_a_synthetic_run_reads_back_with_its_channels_schemas_and_messages(tmp_path: Path) -> None:
    with Recorder(LogConfig(enabled=True, folder=str(tmp_path)), run_name="run") as rec:
        record_synthetic_run(rec, 300, stops=((100, 120, "path"),), truth=True)
    stats = rec.stats
    assert stats.dropped == 0 and stats.error is None
    assert stats.written == stats.queued == 2 + 300 * 6
    (path,) = stats.files
    assert path == tmp_path / "run-000.mcap"

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
        assert {t: s.name for t, s in topics.items()} == CHANNELS
        for schema in topics.values():
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data)["title"] == schema.name
        assert all(ch.message_encoding == "json" for ch in summary.channels.values())
        counts = {summary.channels[cid].topic: n
                  for cid, n in summary.statistics.channel_message_counts.items()}
    assert counts == {"/config": 1, "/log": 1, "/scan": 300, "/telemetry": 300, "/command": 300,
                      "/wall": 300, "/truth/pose": 300, "/truth": 300}

    msgs = messages(path)
    scans = [m for t, _, m in msgs if t == "/scan"]
    assert [s["seq"] for s in scans] == list(range(300))
    first = scans[0]
    assert len(first["ranges"]) == ANGLES.size
    assert first["ranges"][:10] == [0.0] * 10  # invalid beams: 0, never NaN
    assert first["beams"][:11] == [Beam.ERROR] * 10 + [Beam.RANGE]  # and their class beside
    assert first["ranges"][10] == pytest.approx(3.0)
    assert first["start_angle"] == pytest.approx(ANGLES[0])
    assert first["end_angle"] == pytest.approx(ANGLES[-1])
    assert first["frame_id"] == "lidar" and first["sensor_time_s"] == 100.0
    commands = [m for t, _, m in msgs if t == "/command"]
    stop = commands[100]
    assert stop["stop"] and stop["command"]["reason"] == "path" and stop["command"]["brake"]
    assert stop["verdict"] == {"reason": "path", "assumed_speed_mps": 1.0,
                               "stopping_distance_m": 0.36, "latched": True, "front_m": None,
                               "left_m": None, "right_m": None, "path_hits": 3,
                               "steering_rad": 0.0, "swept_m": 0.0, "speed_cap_mps": None,
                               "lone_points": 0}
    assert not commands[99]["stop"] and commands[99]["latency_s"] == 0.002
    assert commands[99]["desired"]["speed_mps"] == 1.0
    (config,) = [m for t, _, m in msgs if t == "/config"]
    assert config["reason"] == "start"
    assert config["config"]["drive"]["desired_distance_m"] == Config().drive.desired_distance_m
    assert config["config"]["safety"]["method"] == Config().safety.method.value
    pose = [m for t, _, m in msgs if t == "/truth/pose"][20]
    assert pose["translation"]["x"] == pytest.approx(2.0) and pose["rotation"]["w"] == 1.0
    assert pose["parent_frame_id"] == "world" and pose["child_frame_id"] == "lidar"
    tel = [m for t, _, m in msgs if t == "/telemetry"][5]
    assert tel["erpm"] == 4614.0 and tel["host_time_s"] == 5 * PERIOD_S
    (log,) = [m for t, _, m in msgs if t == "/log"]
    assert log["level"] == 2 and log["message"] == "started"


def test_log_time_is_the_callers_clock_plus_the_offset(tmp_path: Path) -> None:
    with Recorder(LogConfig(folder=str(tmp_path)), time_offset_s=1000.0) as rec:
        rec.scan(scan_at(4))
    with open(rec.stats.files[0], "rb") as f:
        ((_, _, m),) = make_reader(f).iter_messages()
    assert m.log_time == round((1000.0 + 4 * PERIOD_S) * 1e9)


def test_a_full_queue_drops_and_counts_without_waiting(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    gate = threading.Event()
    real = recorder_module.encode

    def slow_encode(*args: Any) -> dict[str, Any]:
        gate.wait(10.0)  # a wedged disk, as the producers see it
        return real(*args)

    monkeypatch.setattr(recorder_module, "encode", slow_encode)
    rec = Recorder(LogConfig(folder=str(tmp_path), queue_size=16))
    scan = scan_at(0)
    started = time.perf_counter()
    for _ in range(200):
        rec.scan(scan)
    elapsed = time.perf_counter() - started
    stats = rec.stats
    gate.set()
    final = rec.close()
    assert elapsed < 0.1  # 200 calls, none waited for the writer
    assert stats.queued + stats.dropped == 200
    assert stats.queued <= 17  # the queue's 16 and the one the writer holds
    assert final.written == final.queued == stats.queued
    assert len([t for t, _, _ in messages(final.files[0]) if t == "/scan"]) == final.written
    rec.scan(scan)  # after close: dropped, not an error
    assert rec.stats.dropped == stats.dropped + 1


def test_the_simulators_recorder_waits_instead_of_dropping(tmp_path: Path) -> None:
    rec = Recorder(LogConfig(folder=str(tmp_path), queue_size=16), wait_when_full=True)
    for i in range(300):  # far faster than the writer encodes them
        rec.scan(scan_at(i))
    stats = rec.close()
    assert stats.dropped == 0 and stats.written == stats.queued == 300


def test_files_rotate_at_the_size_limit_and_each_stands_alone(tmp_path: Path) -> None:
    cfg = LogConfig(folder=str(tmp_path), file_size_limit_mb=0.1, disk_budget_mb=100.0)
    with Recorder(cfg, run_name="run") as rec:
        record_synthetic_run(rec, 200, rng=np.random.default_rng(1))
    files = rec.stats.files
    assert len(files) >= 3
    assert [p.name for p in files] == [f"run-{i:03d}.mcap" for i in range(len(files))]
    total = 0
    for i, path in enumerate(files):
        # The limit is checked when a chunk closes: a file ends at most one chunk past it.
        assert path.stat().st_size <= 0.1e6 + 0.1e6 / 8 + 20_000
        msgs = messages(path)
        total += len(msgs) - (1 if i else 0)
        # Every file carries the config in force, so a report on it alone knows the task.
        assert msgs[0][0] == "/config"
        assert msgs[0][2]["reason"] == ("start" if i == 0 else "rotation")
    assert total == rec.stats.written  # the repeated configs are not counted as written


def test_the_folder_is_kept_under_the_disk_budget_oldest_first(tmp_path: Path) -> None:
    old = []
    for i in range(4):  # earlier runs, 300 kB each, oldest first
        p = tmp_path / f"old-{i}.mcap"
        p.write_bytes(b"\0" * 300_000)
        os.utime(p, (1000.0 + i, 1000.0 + i))
        old.append(p)
    keep = tmp_path / "notes.txt"  # not a run file: never touched
    keep.write_text("x")
    cfg = LogConfig(folder=str(tmp_path), file_size_limit_mb=0.1, disk_budget_mb=0.8)
    with Recorder(cfg, run_name="run") as rec:
        record_synthetic_run(rec, 300, rng=np.random.default_rng(2))
    deleted = rec.stats.deleted
    assert deleted[:3] == tuple(old[:3])  # the oldest go first
    assert old[3] in deleted  # and then this run's own oldest files, after the older run's
    assert rec.stats.files[0] in deleted and rec.stats.files[-1].exists()
    remaining = sorted(tmp_path.glob("*.mcap"))
    slack = 0.1e6 / 8 + 20_000  # the newest file may run one chunk past its limit
    assert sum(p.stat().st_size for p in remaining) <= 0.8e6 + slack
    assert keep.exists()
    for p in remaining:
        assert messages(p)  # what is left reads


def _chunk_message_counts(path: Path) -> list[tuple[int, int]]:
    """(end offset, messages) of each chunk in a complete file, from its chunk index."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    with open(path, "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(indexes) == len(chunks) >= 4
    return [(ix.chunk_start_offset + ix.chunk_length,
             sum(isinstance(r, Message) for r in breakup_chunk(chunk)))
            for ix, chunk in zip(indexes, chunks)]


@pytest.mark.parametrize("keep", [0.35, 0.6, 0.97, 0.9999])
def test_a_file_cut_short_reads_up_to_its_last_complete_chunk(tmp_path: Path, keep: float) -> None:
    cfg = LogConfig(folder=str(tmp_path), file_size_limit_mb=0.4, disk_budget_mb=10.0)
    with Recorder(cfg, run_name="run") as rec:
        record_synthetic_run(rec, 120, rng=np.random.default_rng(3))
    (path,) = rec.stats.files
    data = path.read_bytes()
    full = [m.data for _, _, m in make_reader(open(path, "rb")).iter_messages(log_time_order=False)]
    cut = int(len(data) * keep)
    expected = sum(n for end, n in _chunk_message_counts(path) if end <= cut)
    cut_path = tmp_path / "cut.mcap"
    cut_path.write_bytes(data[:cut])

    got: list[bytes] = []
    with open(cut_path, "rb") as f:
        with pytest.raises(Exception):  # noqa: B017 - the reader's own error for a cut record
            for _, _, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                got.append(m.data)
    assert expected > 0
    assert len(got) == expected
    assert got == full[:expected]


def test_a_file_still_open_reads_up_to_the_last_flush(tmp_path: Path) -> None:
    """A power loss mid-run: no footer, no summary; every message flushed before it reads."""
    from racecar.report.reading import read_run

    rec = Recorder(LogConfig(folder=str(tmp_path), flush_period_s=0.05), run_name="run")
    try:
        record_synthetic_run(rec, 150)
        deadline = time.monotonic() + 5.0
        while rec.stats.written < rec.stats.queued and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.2)  # > flush_period_s: the last chunk is closed and fsynced
        snapshot = tmp_path / "snapshot.mcap"
        snapshot.write_bytes(rec.stats.files[0].read_bytes())
    finally:
        rec.close()
    run = read_run(snapshot)
    assert run.truncated
    assert len(run.scan_time_s) == 150 and len(run.cmd) == 150
    assert run.config is not None


def test_a_write_error_stops_recording_and_not_the_caller(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    def full_disk(self: Any, topic: str, log_time_ns: int, message: dict[str, Any]) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(recorder_module._RunFile, "write", full_disk)
    rec = Recorder(LogConfig(folder=str(tmp_path)))
    rec.scan(scan_at(0))
    deadline = time.monotonic() + 5.0
    while rec.stats.error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    for i in range(10):
        rec.scan(scan_at(i))
    stats = rec.close(timeout_s=2.0)
    assert stats.error is not None and "No space left" in stats.error
    assert stats.written == 0 and stats.dropped >= 10


def test_the_log_handler_forwards_records_to_the_log_channel(tmp_path: Path) -> None:
    logger = logging.getLogger("test_recorder.handler")
    logger.propagate = False
    with Recorder(LogConfig(folder=str(tmp_path))) as rec:
        handler = LogHandler(rec, clock=lambda: 7.5)
        logger.addHandler(handler)
        try:
            logger.warning("gate stop: %s", "path")
            logger.debug("not recorded: below the handler's level")
        finally:
            logger.removeHandler(handler)
    ((topic, schema, m),) = messages(rec.stats.files[0])
    assert (topic, schema) == ("/log", "foxglove.Log")
    assert m == {"timestamp": {"sec": 7, "nsec": 500_000_000}, "level": 3,
                 "message": "gate stop: path", "name": "test_recorder.handler", "file": "",
                 "line": 0}


def test_the_log_section_parses_with_bounds_and_its_cross_check() -> None:
    cfg = parse_section(LogConfig, {"enabled": True, "folder": "/tmp/runs",
                                    "file_size_limit_mb": 50, "disk_budget_mb": 500}, "log")
    assert cfg.enabled and cfg.file_size_limit_mb == 50.0
    with pytest.raises(ConfigError, match="log.queue_size"):
        parse_section(LogConfig, {"queue_size": 1}, "log")
    with pytest.raises(ConfigError, match="log.disk_budget_mb"):
        parse_section(LogConfig, {"file_size_limit_mb": 100, "disk_budget_mb": 10}, "log")
    assert LogConfig().enabled is False  # recording is opt-in
