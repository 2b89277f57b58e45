"""The end-to-end benchmark's report: the daemon against the floor, as ratios and as the time
the daemon takes beyond the floor's (issue 18). Synthetic runs, no devices: what is checked is
the arithmetic the benchmark's figures come from."""

from __future__ import annotations

import benchmark_scripts
import numpy as np
import pytest

e2e_report = benchmark_scripts.load("e2e_report")


def run(kind: str, round_: int, latency_ms: float, polls: bool) -> dict[str, object]:
    """One run whose 1000 scans were all answered in `latency_ms`, with 1 ms of jitter spread
    evenly over the last 1 % of them (its p99 and above)."""
    latencies = np.full(1000, latency_ms)
    latencies[990:] += np.linspace(0.0, 1.0, 10)
    return {"kind": kind, "round": round_, "latencies_ms": latencies,
            "request_age_ms": np.full(1000, 2.0) if polls else np.empty(0),
            "cpu_s": 0.5, "window_s": 25.0, "window_scans": 1000,
            "daemon_median_ms": 0.2 if polls else None, "daemon_max_ms": 0.9 if polls else None,
            "scans": 1000, "skipped": 0, "held_after_emulator_stall": 0,
            "emulator_late_scans": 0, "keepalives": 0, "unmatched_commands": 0,
            "live_view_messages": 0, "live_view_bytes": 0, "polls_per_scan": 1.0 if polls else 0.0,
            "emulator_worst_gap_ms": 26.0, "peak_rss_mb": 40.0, "load_avg": 0.1,
            "live_view": None, **e2e_report.percentiles(latencies), "cpu_ms_per_scan": 0.5,
            "core_share": 0.02}


def test_the_daemons_excess_over_the_floor_holds_still_where_the_ratio_moves(capsys):
    # Scenario: a host that slows between two rounds, the floor from 0.2 to 0.4 ms, the
    # daemon 0.1 ms behind it in both.
    runs = [run("floor", 1, 0.2, False), run("daemon", 1, 0.3, True),
            run("floor", 2, 0.4, False), run("daemon", 2, 0.5, True)]
    figures = e2e_report.report(runs, 2, 1000, "UST-10LX", 80, together=True)
    # Measured: the ratio falls from 1.5x to 1.25x, the excess stays 0.1 ms.
    assert figures["ratios"]["p50_ms_per_round"] == pytest.approx([1.5, 1.25])
    excess = figures["excess_ms"]
    assert excess["p50_ms_per_round"] == pytest.approx([0.1, 0.1])
    assert excess["p99_ms_per_round"] == pytest.approx([0.1, 0.1])
    assert excess["p50_ms"] == pytest.approx(0.1)
    assert "daemon - floor p50, ms: 0.100 (per round 0.100, 0.100)" in capsys.readouterr().out


def test_without_a_floor_there_is_no_excess():
    figures = e2e_report.report([run("daemon", 1, 0.3, True)], 1, 1000, "UST-10LX", 80)
    assert figures["excess_ms"] is None and figures["ratios"] == {}
