"""A short soak: `racecar run` against the emulated devices for ~5 s, measured from outside.

The long run is `benchmarks/soak.py` (30 minutes by default); this is the same harness, short
enough for every CI run. Scenario: a UST-10LX streaming at 40 Hz, a wall to the left, free road
ahead. Measured: the daemon's open file descriptors and RSS over time (/proc/PID), motor
commands received by the emulated VESC in every second, scans sent vs scans the daemon says it
processed.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import benchmark_scripts
from bench import BRAKED_COMMANDS_PER_HOLD

soak = benchmark_scripts.load("soak")


def test_short_soak_no_fd_growth_and_commands_keep_flowing(tmp_path: Path) -> None:
    result = asyncio.run(asyncio.wait_for(
        soak.run_soak(5.0, sample_s=0.5, warmup_s=2.0, workdir=tmp_path), 40))
    print(soak.format_table(result))
    assert result.daemon_alive, result.problems
    assert result.samples >= 8
    # Open fds: the same count at the end as at the start (no per-scan or per-write leak).
    assert result.fd_growth == 0, (result.fds_start, result.fds_end)
    assert result.fds_end == result.fds_start
    # Commands keep flowing: every whole second the VESC heard a motor command at least 20
    # times (40 Hz scans, each answered by one), and the daemon was driving: its only brakes
    # are its holds, each for a gap in the scans.
    assert result.min_motor_commands_per_s >= 20, result.problems
    braked = result.motor_commands - result.forward_commands
    assert braked <= BRAKED_COMMANDS_PER_HOLD * result.holds + 5, (braked, result.holds)
    # A hold needs 75 ms without a healthy scan. This VM stalls whole (36 to 50 ms, several
    # times in 15 s on the idle machine), which the emulated lidar sees as rotations it was too
    # late to send; a hold with none skipped would be the daemon's own doing. One is allowed
    # for a stall of the daemon alone, which the emulator cannot see.
    assert result.holds <= result.emulator_skipped_rotations + 1, (
        f"{result.holds} holds, {result.emulator_skipped_rotations} rotations skipped")
    # Scans: the daemon processed what the lidar sent, +-1 at each status-window edge.
    assert result.status_lines >= 3
    assert abs(result.missed_scans) <= 2 + result.scans_sent_in_windows // 100
    assert result.malformed_frames_at_vesc == 0
    assert result.errors_logged == 0
