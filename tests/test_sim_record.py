"""`racecar sim --record`: a simulated run recorded as MCAP, read back, and reported.

Scenario: the built-in demo (a left wall, a person steps in). Action: run it lock-step with a
recorder. Outcome: the file opens with the `mcap` reader, every channel carries its schema and
the expected number of messages, and `racecar report` gives the score the simulator printed.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from racecar.report import reading as report
from racecar.sim.runner import run_scenario
from racecar.sim.scenario import builtin_scenario

REPO = Path(__file__).resolve().parent.parent


def test_a_recorded_demo_reads_back_and_reports_the_simulators_score(tmp_path: Path) -> None:
    result = run_scenario(builtin_scenario(), record_dir=tmp_path)
    (path,) = sorted(tmp_path.glob("*.mcap"))
    scans = len(result.trace.time_s)

    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {ch.topic: summary.schemas[ch.schema_id].name
                   for ch in summary.channels.values()}
        counts = Counter(channel.topic for _, channel, _ in reader.iter_messages())
        stream.seek(0)
        first_scan = next(json.loads(m.data) for _, ch, m in make_reader(stream).iter_messages()
                          if ch.topic == "/scan")
    assert schemas["/scan"] == "foxglove.LaserScan"
    assert schemas["/truth/pose"] == "foxglove.FrameTransform"
    assert schemas["/log"] == "foxglove.Log"
    assert counts["/scan"] == counts["/command"] == counts["/truth"] == scans
    assert counts["/config"] == 1 and counts["/telemetry"] > 0
    assert len(first_scan["ranges"]) == 1081  # the demo's UST-10LX, every beam

    run = report.read_run(path)
    value, _, source = report.score(run)
    assert source == "truth"
    assert value == pytest.approx(result.score, abs=1e-4)
    assert len(report.stop_events(run)) == result.safety_stops


def test_racecar_sim_record_then_racecar_report(tmp_path: Path) -> None:
    sim = subprocess.run([sys.executable, "-m", "racecar", "sim", "--json", "--record",
                          str(tmp_path)], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert sim.returncode == 0, sim.stderr
    printed = json.loads(sim.stdout)
    files = [str(p) for p in sorted(tmp_path.glob("*.mcap"))]
    rep = subprocess.run([sys.executable, "-m", "racecar", "report", "--json", *files],
                         capture_output=True, text=True, timeout=120, cwd=REPO)
    assert rep.returncode == 0, rep.stderr
    row = json.loads(rep.stdout)  # one file: one object
    assert row["file"] == files[0]
    assert row["score"] == pytest.approx(printed["score"], abs=1e-4)
