"""Soak: the real daemon (`racecar run`) against the emulated Hokuyo and VESC for a long run.

The devices run in this process on real pseudo-terminals (`drivers.emulated.ports.PtyPort`), the
daemon is a subprocess reading them through pyserial, exactly as on the car and as in
`tests/bench.py`. The lidar streams a UST-10LX at 40 Hz: a wall 0.5 m to the left and one 5 m
ahead, so the car is asked to drive (wall following at the configured speed) all the time.

What is measured, from outside the daemon:

- its resident memory (VmRSS in /proc/PID/status) and its open file descriptors (/proc/PID/fd),
  sampled every `--sample-s` seconds; growth is judged by comparing the first quarter of the
  samples with the last quarter (mean RSS, largest fd count);
- scans sent by the emulated lidar against what the daemon says it processed and dropped (its
  once-a-second status line: "scans N/s (replaced R)"), and the motor and servo commands the
  emulated VESC received; missed scans = scans sent during the status windows - scans processed
  - scans replaced (within +-1 at each window edge, where a scan and a status line race): a
  scan that never reached the daemon. A replaced scan did reach it, in the same wake-up as a
  newer one that took its place (newest wins); that happens when scans come in a burst, after
  the emulator's own loop was starved, and is counted apart;
- the slowest one-second window: the fewest motor commands the VESC received in any second;
- where a gap came from: rotations the emulated lidar's own loop was too late to send (this
  process starved of CPU: the daemon never saw them) and the daemon's "held:" lines (it
  braked for stale input, then re-armed).

    .venv/bin/python benchmarks/soak.py                   # 30 minutes
    .venv/bin/python benchmarks/soak.py --duration-s 300  # 5 minutes

The last line of output is one JSON object with every figure; the exit code is 1 if memory or
fds grew past the limits, scans were missed, commands stopped flowing, or the daemon died. `run_soak()` is the
same run as a function, for `tests/test_soak.py`.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import statistics
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))  # tests/bench.py: the range sources
sys.path.insert(0, str(REPO))

from bench import walls  # noqa: E402

from drivers.emulated.hokuyo import EmulatedHokuyo  # noqa: E402
from drivers.emulated.ports import PtyPort  # noqa: E402
from drivers.emulated.vesc import EmulatedVesc  # noqa: E402
from drivers.vesc import Command, SetCurrentBrake, SetDuty, SetRpm, SetServoPos  # noqa: E402
from racecar.config import to_toml  # noqa: E402
from racecar.sim.scenario import merge_tables  # noqa: E402

_STATUS_RE = re.compile(r"status: scans (?P<rate>[\d.]+)/s \(replaced (?P<replaced>\d+)\)")
STATUS_PERIOD_S = 1.0  # the daemon's status line period in this run: a count per second


class CountingVesc(EmulatedVesc):
    """The emulated VESC, counting every command it accepts (its `history` is bounded)."""

    def __init__(self) -> None:
        super().__init__()
        self.motor_commands = 0
        self.servo_commands = 0
        self.forward_commands = 0  # SetDuty > 0 or SetRpm > 0: the daemon is driving
        self.motor_per_second: dict[int, int] = {}  # whole seconds since `epoch_s` -> count
        self.epoch_s = time.monotonic()

    def _handle(self, command: Command, now: float) -> None:
        super()._handle(command, now)
        if isinstance(command, (SetDuty, SetRpm, SetCurrentBrake)):
            self.motor_commands += 1
            if isinstance(command, SetDuty) and command.duty > 0 or (
                    isinstance(command, SetRpm) and command.erpm > 0):
                self.forward_commands += 1
            second = int(now - self.epoch_s)
            self.motor_per_second[second] = self.motor_per_second.get(second, 0) + 1
        elif isinstance(command, SetServoPos):
            self.servo_commands += 1


@dataclass
class Sample:
    """One look at the daemon from outside."""

    t_s: float
    rss_kb: int
    fds: int


@dataclass
class SoakResult:
    """Every figure of a soak run; `ok` is the verdict against the limits."""

    duration_s: float
    samples: int
    rss_start_kb: int
    rss_end_kb: int
    rss_first_quarter_kb: float
    rss_last_quarter_kb: float
    rss_growth_kb: float
    fds_start: int
    fds_end: int
    fds_first_quarter_max: int
    fds_last_quarter_max: int
    fd_growth: int
    scans_sent: int
    scans_sent_in_windows: int
    scans_expected_in_windows: int  # at 40 Hz over the same time; more than sent: emulator late
    emulator_skipped_rotations: int  # scans the emulated lidar's loop was too late to send
    scans_processed: int
    scans_replaced: int
    missed_scans: int
    status_lines: int
    holds: int  # "held:" log lines: the daemon braked for stale input, then re-armed
    motor_commands: int
    forward_commands: int
    servo_commands: int
    min_motor_commands_per_s: int
    malformed_frames_at_vesc: int
    daemon_alive: bool
    errors_logged: int
    ok: bool = False
    problems: list[str] = field(default_factory=list)


def read_proc(pid: int) -> tuple[int, int]:
    """(VmRSS in kB, open fd count) of process `pid`."""
    rss = 0
    with open(f"/proc/{pid}/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                rss = int(line.split()[1])
                break
    return rss, len(os.listdir(f"/proc/{pid}/fd"))


def _quarters(values: list[float]) -> tuple[list[float], list[float]]:
    n = max(1, len(values) // 4)
    return values[:n], values[-n:]


async def run_soak(duration_s: float, *, sample_s: float = 1.0, warmup_s: float = 3.0,
                   max_rss_growth_kb: float = 4096.0, max_fd_growth: int = 0,
                   min_commands_per_s: int = 20, workdir: Path | None = None,
                   speed_mps: float = 1.0, progress: bool = False) -> SoakResult:
    """Start the devices and the daemon, let it run `duration_s` after `warmup_s` (arming,
    imports), sampling every `sample_s`; then kill it and judge the figures."""
    tmp = Path(workdir or tempfile.mkdtemp(prefix="racecar-soak-"))
    hokuyo = EmulatedHokuyo("UST-10LX", source=walls("UST-10LX", left_m=0.5, ahead_m=5.0))
    vesc = CountingVesc()
    lidar_port = PtyPort(hokuyo, link_dir=str(tmp), name="hokuyo")
    vesc_port = PtyPort(vesc, link_dir=str(tmp), name="vesc")
    lidar_port.plug()
    vesc_port.plug()
    config = tmp / "config.toml"
    config.write_text(to_toml(merge_tables(
        {"lidar": {"port": lidar_port.path}, "vesc": {"port": vesc_port.path}},
        {"drive": {"speed_mps": speed_mps}, "daemon": {"status_period_s": STATUS_PERIOD_S}})))
    status: list[tuple[int, int, int, float]] = []  # (sent when seen, processed, replaced, t)
    errors = holds = 0
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "racecar", "run", "--config", str(config),
        stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"),
        cwd=str(REPO))

    async def read_log() -> None:
        nonlocal errors, holds
        assert proc.stdout is not None
        async for raw in proc.stdout:
            line = raw.decode(errors="replace")
            found = _STATUS_RE.search(line)
            if found:
                processed = round(float(found["rate"]) * STATUS_PERIOD_S)
                status.append((hokuyo.counters.scans, processed, int(found["replaced"]),
                               time.monotonic()))
            elif line.startswith("ERROR"):
                errors += 1
            elif " held: " in line:
                holds += 1
            if progress and not found:
                print(f"daemon: {line.rstrip()}", file=sys.stderr)

    reader = asyncio.get_running_loop().create_task(read_log())
    samples: list[Sample] = []
    started = time.monotonic()
    try:
        await asyncio.sleep(warmup_s)
        first_status = len(status)
        motor_before = vesc.motor_commands
        forward_before = vesc.forward_commands
        servo_before = vesc.servo_commands
        second_before = int(time.monotonic() - vesc.epoch_s) + 1
        t0 = time.monotonic()
        next_sample = t0
        while (now := time.monotonic()) - t0 < duration_s and proc.returncode is None:
            if now >= next_sample:
                try:
                    rss, fds = read_proc(proc.pid)
                except (FileNotFoundError, ProcessLookupError):
                    break
                samples.append(Sample(now - t0, rss, fds))
                next_sample += sample_s
                if progress and len(samples) % max(1, int(60 / sample_s)) == 0:
                    print(f"{now - t0:7.0f} s  rss {rss} kB  fds {fds}  scans "
                          f"{hokuyo.counters.scans}  motor {vesc.motor_commands}", file=sys.stderr)
            await asyncio.sleep(min(0.1, max(0.0, next_sample - time.monotonic())))
        second_after = int(time.monotonic() - vesc.epoch_s)
        alive = proc.returncode is None
    finally:
        if proc.returncode is None:
            proc.kill()
        await proc.wait()
        await asyncio.wait_for(reader, 5)
        lidar_port.close()
        vesc_port.close()

    # The status line seen just before counting started is the reference: every later line
    # covers one window, and the scans sent between the two lines are what it should count.
    windows = status[max(first_status, 1) - 1:]
    sent_in_windows = windows[-1][0] - windows[0][0] if windows else 0
    # What a sensor that never paused would have sent meanwhile: the emulator's loop skips the
    # rotations it was too late for (this process starved of CPU), which the daemon never sees.
    expected = round((windows[-1][3] - windows[0][3]) / hokuyo.params.scan_period_s) \
        if windows else 0
    processed = sum(w[1] for w in windows[1:])
    replaced = sum(w[2] for w in windows[1:])
    per_second = [vesc.motor_per_second.get(s, 0) for s in range(second_before, second_after)]
    rss_values = [float(s.rss_kb) for s in samples] or [0.0]
    fd_values = [float(s.fds) for s in samples] or [0.0]
    rss_first, rss_last = _quarters(rss_values)
    fd_first, fd_last = _quarters(fd_values)
    result = SoakResult(
        duration_s=round(time.monotonic() - started, 1), samples=len(samples),
        rss_start_kb=int(rss_values[0]), rss_end_kb=int(rss_values[-1]),
        rss_first_quarter_kb=round(statistics.fmean(rss_first), 1),
        rss_last_quarter_kb=round(statistics.fmean(rss_last), 1),
        rss_growth_kb=round(statistics.fmean(rss_last) - statistics.fmean(rss_first), 1),
        fds_start=int(fd_values[0]), fds_end=int(fd_values[-1]),
        fds_first_quarter_max=int(max(fd_first)), fds_last_quarter_max=int(max(fd_last)),
        fd_growth=int(max(fd_last) - max(fd_first)),
        scans_sent=hokuyo.counters.scans, scans_sent_in_windows=sent_in_windows,
        scans_expected_in_windows=expected,
        emulator_skipped_rotations=hokuyo.counters.skipped_rotations,
        scans_processed=processed, scans_replaced=replaced,
        missed_scans=sent_in_windows - processed - replaced,
        status_lines=max(0, len(windows) - 1),
        holds=holds,
        motor_commands=vesc.motor_commands - motor_before,
        forward_commands=vesc.forward_commands - forward_before,
        servo_commands=vesc.servo_commands - servo_before,
        min_motor_commands_per_s=min(per_second, default=0),
        malformed_frames_at_vesc=vesc.malformed_frames, daemon_alive=alive, errors_logged=errors)
    if not alive:
        result.problems.append(f"daemon exited with {proc.returncode}")
    if result.rss_growth_kb > max_rss_growth_kb:
        result.problems.append(f"RSS grew {result.rss_growth_kb} kB (limit {max_rss_growth_kb})")
    if result.fd_growth > max_fd_growth:
        result.problems.append(f"open fds grew by {result.fd_growth}")
    if result.min_motor_commands_per_s < min_commands_per_s:
        result.problems.append(f"a second with only {result.min_motor_commands_per_s} motor "
                               f"commands (limit {min_commands_per_s})")
    if abs(result.missed_scans) > 2:  # +-1 at each end of the counted windows
        result.problems.append(f"{result.missed_scans} scans sent but never received")
    if result.malformed_frames_at_vesc:
        result.problems.append(f"{result.malformed_frames_at_vesc} malformed frames at the VESC")
    result.ok = not result.problems
    return result


def format_table(result: SoakResult) -> str:
    """The figures as a two-column table."""
    rows = [(k, v) for k, v in asdict(result).items() if k != "problems"]
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v}" for k, v in rows]
    lines += [f"{'problem':<{width}}  {p}" for p in result.problems]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=1800.0,
                        help="soak time after the warm-up (default 1800 = 30 minutes)")
    parser.add_argument("--sample-s", type=float, default=1.0, help="RSS/fd sampling period")
    parser.add_argument("--warmup-s", type=float, default=3.0,
                        help="time for the daemon to start and arm before counting")
    parser.add_argument("--max-rss-growth-kb", type=float, default=4096.0,
                        help="mean RSS of the last quarter minus the first (default 4 MiB)")
    parser.add_argument("--speed-mps", type=float, default=1.0, help="drive.speed_mps")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    args = parser.parse_args(argv)
    result = asyncio.run(run_soak(args.duration_s, sample_s=args.sample_s,
                                  warmup_s=args.warmup_s,
                                  max_rss_growth_kb=args.max_rss_growth_kb,
                                  speed_mps=args.speed_mps, progress=not args.quiet))
    print(format_table(result))
    print(json.dumps(asdict(result)))
    return 0 if result.ok else 1


if __name__ == "__main__":
    sys.exit(main())
