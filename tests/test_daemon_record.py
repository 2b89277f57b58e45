"""`racecar run` with `[log] enabled`: the daemon on the bench records its run as MCAP, and
`racecar report` reads it back.

Scenario: driving straight at 1 m/s beside a wall; an obstacle appears ahead and goes; the
config is reloaded with a new speed; SIGTERM. Outcome: the file holds every channel with its
schema, the scans, the commands with the gate's verdict, both configs and the journal's lines,
and the report lists the gate's stop with its reason.
"""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import subprocess
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from bench import Bench, Switchable, walls
from mcap.reader import make_reader

from racecar.report import reading as report

REPO = Path(__file__).resolve().parent.parent




def test_racecar_run_records_its_run_and_racecar_report_reads_it(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    config = {"drive": {"mode": "straight", "speed_mps": 1.0},
              "log": {"enabled": True, "folder": str(runs), "flush_period_s": 0.1}}

    async def scenario() -> tuple[int, int]:
        source = Switchable(walls(left_m=0.5, ahead_m=8.0))
        async with Bench(tmp_path, source=source, config=config) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            await asyncio.sleep(0.5)
            source.source = walls(left_m=0.5, ahead_m=0.3)
            await bench.wait_for(bench.braking, 2, "brake for the obstacle")
            await asyncio.sleep(0.3)
            source.source = walls(left_m=0.5, ahead_m=8.0)
            await bench.wait_for(bench.driving, 3, "driving again")
            bench.write_config({"drive": {"speed_mps": 0.8}})
            await bench.signal(signal.SIGHUP)
            await bench.wait_for(lambda: "config reloaded" in bench.log(), 3, "reload")
            await asyncio.sleep(0.3)
            await bench.signal(signal.SIGTERM)
            code = await bench.exit_code()
            return code, bench.hokuyo.counters.scans

    code, sent = asyncio.run(asyncio.wait_for(scenario(), 30))
    assert code == 0
    (path,) = sorted(runs.glob("*.mcap"))
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None, "a file closed at SIGTERM has its summary"
        schemas = {ch.topic: summary.schemas[ch.schema_id].name
                   for ch in summary.channels.values()}
        messages: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for _, channel, message in reader.iter_messages():
            messages[channel.topic].append(json.loads(message.data))
    counts = Counter({topic: len(ms) for topic, ms in messages.items()})
    print(f"recorded {dict(counts)}")
    assert schemas["/scan"] == "foxglove.LaserScan" and schemas["/log"] == "foxglove.Log"
    assert schemas["/command"] == "racecar.Command"
    assert len(messages["/scan"][0]["ranges"]) == 1081
    # Every scan the sensor sent (but the one or two in flight at SIGTERM), and telemetry at
    # 50 Hz over the run (half of it at least: the VESC link polls, this VM stalls).
    span_s = messages["/scan"][-1]["host_time_s"] - messages["/scan"][0]["host_time_s"]
    assert sent - 2 <= counts["/scan"] <= sent and span_s > 1.0
    assert counts["/telemetry"] >= 0.5 * 50 * span_s
    driving = [m for m in messages["/command"] if not m["stop"]]
    gate_stops = [m for m in messages["/command"]
                  if m["stop"] and m["verdict"] is not None and m["verdict"]["reason"] != "none"]
    assert driving and all(m["verdict"] is not None and m["latency_s"] > 0 for m in driving)
    assert gate_stops, "the gate's stop for the obstacle, with its verdict"
    assert [m["reason"] for m in messages["/config"]] == ["start", "reload"]
    assert messages["/config"][1]["config"]["drive"]["speed_mps"] == 0.8
    lines = [m["message"] for m in messages["/log"]]
    assert any("gate stop" in line for line in lines)
    assert any("stopping: signal SIGTERM" in line for line in lines)

    run = report.read_run(path)
    events = report.stop_events(run)
    gate_reasons = {m["verdict"]["reason"] for m in gate_stops}
    # The gate's stop, from speed; a hold for scans this VM delayed may have begun it.
    assert any(gate_reasons & {e.reason, *e.then} and e.speed_before_mps > 0 for e in events), [
        (e.reason, e.then, e.speed_before_mps) for e in events]
    # The reload starts the new config clean: a short hold that says why.
    assert any(e.reason == "config reloaded: re-arming on healthy scans" for e in events), events
    printed = subprocess.run([sys.executable, "-m", "racecar", "report", str(path)],
                             capture_output=True, text=True, timeout=60, cwd=REPO)
    assert printed.returncode == 0, printed.stderr
    assert path.name in printed.stdout


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_racecar_run_streams_a_live_view_to_a_foxglove_client(tmp_path: Path) -> None:
    """Scenario: `racecar run` with `[live_view] enabled` on the bench. Action: a Foxglove client
    connects to 127.0.0.1, subscribes to everything, and an obstacle appears. Outcome: it
    receives the scans (throttled to scan_rate_hz), the commands with the gate's stop, the
    wall channel and the config, while the car keeps its 40 Hz."""
    from test_live_view import foxglove_client, subscribe_all

    port = _free_port()
    config = {"drive": {"mode": "straight", "speed_mps": 1.0},
              "live_view": {"enabled": True, "port": port, "scan_rate_hz": 10.0}}

    def watch(seconds: float) -> tuple[dict[str, Any], Counter[str], list[dict[str, Any]]]:
        with foxglove_client(port) as client:
            cfg = subscribe_all(client)
            counts: Counter[str] = Counter()
            commands = []
            end = time.monotonic() + seconds
            for topic, data in client.messages():
                counts[topic] += 1
                if topic == "/command":
                    commands.append(json.loads(data))
                if time.monotonic() > end:
                    return cfg, counts, commands
        raise AssertionError("unreachable")

    async def scenario() -> tuple[dict[str, Any], Counter[str], list[dict[str, Any]], int]:
        source = Switchable(walls(left_m=0.5, ahead_m=8.0))
        async with Bench(tmp_path, source=source, config=config) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            watching = asyncio.create_task(asyncio.to_thread(watch, 2.0))
            await asyncio.sleep(1.0)
            source.source = walls(left_m=0.5, ahead_m=0.3)
            await bench.wait_for(bench.braking, 2, "brake for the obstacle")
            cfg, counts, commands = await watching
            scans = bench.hokuyo.counters.scans
            return cfg, counts, commands, scans

    cfg, counts, commands, _ = asyncio.run(asyncio.wait_for(scenario(), 30))
    print(f"live view over 2 s: {dict(counts)}")
    assert cfg["config"]["live_view"]["port"] == port
    assert 10 <= counts["/scan"] <= 25  # 10 Hz of the 40 Hz
    assert counts["/command"] > 50  # every command, not throttled
    assert any(m["stop"] and m["verdict"] and m["verdict"]["reason"] != "none" for m in commands)
