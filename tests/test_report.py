"""`racecar report`: a recorded run with known distances gives the seed's score and the stop
events it was built with; the truth wins over the estimates when a run has it; several files are
one table; --json and --plot; a cut-short file is reported as such; and the score of a recorded
simulated run is the one the simulator computed for it."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_recorder import PERIOD_S, record_synthetic_run

from racecar.config import Config, DriveConfig, DriveMode
from racecar.control.command import DriveCommand, StopReason
from racecar.logs.recorder import LogConfig, Recorder
from racecar.report import cli as report_cli
from racecar.report import drawing
from racecar.report import reading as report

DESIRED = Config().drive.desired_distance_m


def _record(folder: Path, name: str, **kwargs: object) -> Path:
    with Recorder(LogConfig(folder=str(folder)), run_name=name) as rec:
        record_synthetic_run(rec, **kwargs)  # type: ignore[arg-type]
    (path,) = rec.stats.files
    return path


def _main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    report_cli.add_arguments(parser)
    return report_cli.run(parser.parse_args(argv))


def test_known_distances_give_the_seeds_score_and_the_stop_events(tmp_path: Path) -> None:
    # Estimates alternate 0.1 m either side of the desired distance: mean |error| = 0.1 m.
    path = _record(tmp_path, "est", n=200, stops=((40, 60, "path"), (180, 200, "no_data")),
                   wall_m=lambda i: DESIRED + (0.1 if i % 2 else -0.1))
    s = report.summarise(report.read_run(path))
    assert s["score_source"] == "estimate"
    assert s["mean_abs_error_m"] == pytest.approx(0.1)
    assert s["score"] == pytest.approx(1.0 / (1.0 + 0.5 * 0.1), abs=1e-4)
    assert not s["truncated"] and s["scans"] == s["commands"] == 200
    first, last = s["stop_events"]
    # Times from the run's first message (the first scan at 0); commands lag scans by 2 ms.
    assert first == {"start_s": 1.002, "reason": "path", "duration_s": 0.5,
                     "speed_before_mps": 1.0, "stopping_distance_m": 0.36, "position": None,
                     "then": []}
    assert last["reason"] == "no_data" and last["duration_s"] is None  # stopped at the end
    assert last["start_s"] == pytest.approx(180 * PERIOD_S + 0.002)
    assert s["stops"] == 2
    assert s["latency"] == {"median_ms": 2.0, "p99_ms": 2.0, "max_ms": 2.0}
    # The sensor clock ticks 25 ms a scan: 40 Hz, no gaps.
    assert s["scan_rate"] == {"rate_hz": 40.0, "median_period_ms": 25.0, "max_gap_ms": 25.0,
                              "gaps": 0}



def test_a_stop_that_changes_reason_is_one_event_that_names_each_reason(tmp_path: Path) -> None:
    """Scenario: the car stops for missing data, an obstacle keeps it stopped, the data comes
    back but the obstacle stays, then the road clears. Outcome: one stop event, its first
    reason and, after it, the others in the order they came, each once."""
    path = _record(tmp_path, "mixed", n=100,
                   stops=((20, 25, "no_data"), (25, 30, "front"), (30, 33, "no_data"),
                          (33, 40, "front")))
    s = report.summarise(report.read_run(path))
    (event,) = s["stop_events"]
    assert (event["reason"], event["then"]) == ("no_data", ["front"])
    assert event["duration_s"] == pytest.approx(20 * PERIOD_S)
    (line,) = report.stops_text(s)
    assert "(no_data, then front)" in line

def test_the_true_distance_wins_over_the_estimates(tmp_path: Path) -> None:
    path = _record(tmp_path, "sim", n=100, wall_m=lambda i: DESIRED + 0.2, truth=True)
    run = report.read_run(path)
    assert report.score(run)[2] == "truth"
    assert report.summarise(run)["score"] == pytest.approx(1.0 / 1.1, abs=1e-4)


def test_no_score_in_straight_mode(tmp_path: Path) -> None:
    straight = Config(drive=DriveConfig(mode=DriveMode.STRAIGHT))
    s = report.summarise(report.read_run(_record(tmp_path, "s", n=20, config=straight)))
    assert s["score"] is None and s["score_source"] is None and s["desired_distance_m"] is None


def test_several_files_make_one_table_one_row_a_run(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    paths = [_record(tmp_path, f"run{i}", n=40 + 20 * i, wall_m=lambda j, i=i: DESIRED + 0.1 * i)
             for i in range(3)]
    assert _main([str(p) for p in paths]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:2] == ["run", "time"]
    rows = lines[1:4]
    assert [r.split()[0] for r in rows] == [p.name for p in paths]
    assert [r.split()[4] for r in rows] == ["1.0000", f"{1 / 1.05:.4f}", f"{1 / 1.1:.4f}"]
    assert [r.split()[2] for r in rows] == ["40", "60", "80"]
    assert len(lines) == 4

    assert _main([str(p) for p in paths] + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [Path(s["file"]).name for s in out] == [p.name for p in paths]


def test_plots_are_written_for_every_figure(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = _record(tmp_path, "sim", n=200, stops=((80, 100, "path"), (150, 160, "front")),
                   wall_m=lambda i: DESIRED + 0.1 * math.sin(i / 20.0), truth=True)
    figures = tmp_path / "figures"
    assert _main([str(path), "--plot", str(figures), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    names = sorted(Path(f).name for f in s["figures"])
    assert names == ["sim-000-commands.png", "sim-000-distance.png", "sim-000-path.png",
                     "sim-000-stops.png"]
    for name in names:
        data = (figures / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    # Stop positions come from the truth: the lidar is at x = 0.1 m a scan.
    assert s["stop_events"][0]["position"] == [8.0, 0.0]


def test_a_file_cut_short_is_reported_and_marked(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    path = _record(tmp_path, "cut", n=300)
    data = path.read_bytes()
    cut = tmp_path / "cut-short.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    run = report.read_run(cut)
    assert run.truncated and 0 < len(run.cmd) < 300
    assert _main([str(cut)]) == 0
    out = capsys.readouterr().out
    assert "cut-short.mcap*" in out and "cut short" in out


def test_a_file_that_is_not_mcap_is_a_one_line_error(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a run file at all")
    assert _main([str(bad)]) == 2
    assert "not an MCAP run file" in capsys.readouterr().err
    assert _main([str(tmp_path / "missing.mcap")]) == 2


def test_a_recorded_simulated_run_reproduces_the_simulators_score(tmp_path: Path) -> None:
    """The simulator's own trace recorded as the simulator will record it: same score, same stops."""
    from racecar.sim.runner import LockStep
    from racecar.sim.scenario import builtin_scenario

    scenario = builtin_scenario()
    config = scenario.config(None)
    result = LockStep(scenario, config).run()
    tr = result.trace
    assert result.score is not None and result.safety_stops >= 1
    with Recorder(LogConfig(folder=str(tmp_path)), run_name="demo") as rec:
        rec.config(config, 0.0)
        for i in range(tr.time_s.size):
            t = float(tr.time_s[i])
            rec.truth(t, (float(tr.x_m[i]), float(tr.y_m[i]), float(tr.heading_rad[i])),
                      float(tr.speed_mps[i]), float(tr.wall_distance_m[i]),
                      float(tr.clearance_m[i]))
            stop = bool(tr.stop[i])
            cmd = DriveCommand(float(tr.command_speed_mps[i]), float(tr.command_steering_rad[i]),
                               brake=stop, reason=StopReason.PATH if stop else StopReason.NONE)
            rec.command(cmd, None, None, t)
    s = report.summarise(report.read_run(rec.stats.files[0]))
    assert s["score_source"] == "truth"
    assert s["score"] == round(result.score, 4)
    errors = np.abs(tr.wall_distance_m[np.isfinite(tr.wall_distance_m)] - DESIRED)
    assert s["mean_abs_error_m"] == pytest.approx(float(errors.mean()), abs=1e-4)
    assert s["stops"] == result.safety_stops


def _record_open_space_stop(folder: Path) -> Path:
    """A straight run at 1 m/s through open space (no echo beyond a pillar and a side wall,
    two beams too near behind the gate's half plane, a patch of error codes), the real gate in
    the loop, until a board appears 0.45 m ahead and the gate stops the car."""
    from synthetic_scans import wall, with_beams, world_scan

    from drivers.types import Beam
    from racecar.config import parse_config
    from racecar.control.pipeline import Pipeline

    config = parse_config({"drive": {"mode": "straight", "speed_mps": 1.0}})
    pipeline = Pipeline(config)
    with Recorder(LogConfig(folder=str(folder)), run_name="open") as rec:
        rec.config(config, 0.0)
        for i in range(40):
            t = i * PERIOD_S
            world = [wall(1.5, 0.0, length_m=3.0)] + ([((0.45, -0.5), (0.45, 0.5))] if i >= 20
                                                      else [])
            scan = world_scan(world, circles=[((3.0, 0.6), 0.1)], time_s=t, seq=i)
            a = scan.angles_rad
            scan = with_beams(with_beams(scan, np.abs(a) > 2.2, Beam.TOO_NEAR),
                              (a > -1.2) & (a < -1.0), Beam.ERROR)
            cmd = pipeline.step(scan, None, t)
            rec.scan(scan)
            rec.command(cmd, pipeline.verdict, pipeline.wall, t + 0.002)
    (path,) = rec.stats.files
    return path


def test_the_scan_at_a_stop_shows_the_car_its_swept_path_and_every_beam_class(
        tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from drivers.types import Beam

    run = report.read_run(_record_open_space_stop(tmp_path))
    (event,) = report.stop_events(run)
    assert event.reason == "path" and event.start_s == pytest.approx(20 * PERIOD_S + 0.002)
    # The path the gate tested: straight ahead over its stopping distance at 1 m/s.
    assert event.tested is not None
    steering, distance = event.tested
    assert steering == 0.0 and distance == pytest.approx(event.stopping_distance_m)
    beams = run.scan_beams[20]
    counts = {b: int(np.count_nonzero(beams == b)) for b in Beam}
    assert all(counts[b] > 0 for b in Beam) and run.scan_detection_m[20] == 4.0
    fig, ax = plt.subplots()
    drawing._draw_stop_scan(ax, run, 20, event, drawing._footprints(run))
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    plt.close(fig)
    assert labels == ["no echo (to 4 m)", "swept path tested", "car", "range",
                      f"too near ({counts[Beam.TOO_NEAR]})", f"error ({counts[Beam.ERROR]})"]
    assert drawing.plot_run(run, tmp_path / "figures")[-1].name == "open-000-stops.png"


def test_a_file_recorded_before_the_beam_classes_reads_a_range_of_0_as_an_error(
        tmp_path: Path) -> None:
    from mcap.writer import Writer

    from drivers.types import Beam

    path = tmp_path / "old.mcap"
    ranges = [0.0, 1.5, 0.0, 2.25]
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("foxglove.LaserScan", "jsonschema", b"{}")
        channel = writer.register_channel("/scan", "json", schema)
        old = {"start_angle": -1.0, "end_angle": 1.0, "ranges": ranges, "intensities": [],
               "sensor_time_s": 0.0, "host_time_s": 0.0, "seq": 0}
        writer.add_message(channel, log_time=0, data=json.dumps(old).encode(), publish_time=0)
        writer.finish()
    run = report.read_run(path)
    assert run.scan_beams[0].tolist() == [Beam.ERROR, Beam.RANGE, Beam.ERROR, Beam.RANGE]
    assert run.scan_detection_m == [0.0]
