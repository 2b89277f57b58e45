"""End to end through real serial ports, the daemon beside the floor, and what each costs (issues 6, 18).

Two contenders take turns on the same emulated devices and ptys, in one session, alternating
A B A B for `--rounds` rounds: the floor (`benchmarks/floor.py`: blocking reads, the sums
checked and the ranges decoded by our SCIP parser, a duty and a servo frame written; no
control, no asyncio) and the daemon. Every figure is printed for both, with the ratio
daemon/floor, pooled over the rounds and per round: on this shared VM an absolute tail is not a
stable figure, a ratio measured side by side is steadier. Beside the ratios, the daemon's
median and p99 less the floor's: the floor's time moves with the host's state far more than
the daemon's extra does (docs/design/choices.md, the latency work), so the difference says more
of the daemon. The floor's servo position is a function of the range straight to the left, so its commands are
matched to scans as the daemon's are.

The real daemon (`racecar run`, a subprocess) drives the emulated Hokuyo (UST-10LX, 1081 steps,
MD at 40 Hz) and the emulated VESC, each behind a pseudo-terminal, exactly as on the bench
(tests/bench.py). Measured, per scan: from the moment the emulator's write hands the scan's last
byte to the pty (`PtyPort(on_flushed=...)`, stamped just before that `os.write`, so a
preemption by the woken daemon cannot shorten the figure) to the moment the emulated VESC's read
returns the first frame of the command computed from that scan (the motor frame, which the
daemon writes together with the servo frame; `EmulatedVesc.history` stamps it with
`time.monotonic()` as the read returns). Both ends live in this process, on one monotonic
clock; both stamps err on the long side. The daemon's own status lines (read done -> command
written) are printed beside it, which tells the daemon's share from the ptys' and wake-ups'.
While it runs, this process's garbage collector is off (the emulators keep every command).

Tagging. Every scan shows a left wall at one of K = 8 distances (0.55 .. 0.90 m, a fixed,
non-monotone cycle), a right wall at 1.5 m and a wall 8 m ahead. The daemon runs a pure
P wall follower (preset custom, `[steering] law = "pid"`, ki = kd = 0, no speed adaptation) in a temporary config, so the
steering, and with it the servo position on the wire, is a function of the scan alone: each
distance gives its own servo value, 18 thousandths apart. The benchmark learns the servo value
of each class from the run itself (majority over all commands) instead of predicting it, so a
retuned controller does not break the matching; it refuses to report if two classes share a
value. A command is then the response to the newest scan of its class written before it; one
matched to an already answered scan is a keep-alive (counted, not timed). A scan after the
warm-up with no response is skipped. A mistake would need a latency over K scan periods
(200 ms), which the figures would show. Scans the daemon answers with a brake because the
emulator itself was late (a gap over the supervisor's 75 ms, this process starved of CPU) are
counted apart from the skipped ones, with the emulator's late scans and worst gap.

`--together` runs the contenders at once instead of in turn: each round, the floor, the daemon
(and the peer) each get emulated devices and ptys of their own, served by this process, with
their scans on one grid of its clock a half (or a third) of a period apart, so that no two
send at once. Each round's figures then come from the same seconds of this VM, whose speed
drifts by a factor of two between runs minutes apart (the floor's own median moved from 0.19
to 0.44 ms between rounds on 2026-12-24); in turn, that drift lands on one contender's run and
not the other's. What it changes: the contenders' processes live side by side, so each wakes
12.5 ms (or 8.3) after the other, with the shared libraries' code a little less cold.

Cost: the child's utime + stime from /proc/PID/stat over the measured window (CPU time per scan
and share of one core), and VmHWM from /proc/PID/status (peak resident memory) at the end.

`--live-view idle` adds `[live_view] enabled = true` on a free loopback port (the server runs, no
client: the daemon's cost is one check a call); `--live-view watched` (or a bare `--live-view`)
also connects a Foxglove WebSocket client, in a process of its own, that subscribes to every
channel: the case that costs (encoding on the daemon's loop, sending on the SDK's threads). It
counts what it receives. Both need foxglove-sdk in the daemon's environment (the `live` extra),
`watched` websockets here; both take effect once the daemon serves `[live_view]`.

    .venv/bin/python benchmarks/e2e_latency.py [--scans 1000] [--rounds 3] [--no-floor]
        [--together] [--peer TREE] [--live-view [idle|watched]] [--cprofile FILE]
        [--py-spy FILE] [--dump FILE]

Prints the figures, then one JSON line: the daemon's pooled figures at the top level (the keys
`run_all.py` reads), the floor's under "floor", the ratios under "ratios", the differences
under "excess_ms", each run under "rounds". The profilers, the dump and the live view apply to
the daemon's runs (FILE.N for round N when there are several). A script, not a test.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import re
import shutil
import signal
import socket
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
from e2e_report import percentiles, report

from drivers.emulated.hokuyo import EmulatedHokuyo
from drivers.emulated.ports import PtyPort, without_gc_pauses
from drivers.emulated.vesc import EmulatedVesc
from drivers.hokuyo_models import MODELS
from drivers.vesc import GetValuesRequest, SetCurrentBrake, SetDuty, SetRpm, SetServoPos

REPO = Path(__file__).resolve().parent.parent
MODEL = "UST-10LX"
DISTANCES_M = (0.55, 0.75, 0.60, 0.85, 0.65, 0.90, 0.70, 0.80)  # the tag of scan i: i % 8
WARMUP_SCANS = 80  # start-up, arming (10 healthy scans) and settling: not counted
CLK_TCK = os.sysconf("SC_CLK_TCK")


def scene_ranges(left_m: float) -> np.ndarray:
    params = MODELS[MODEL]
    angles = np.asarray(params.step_angle_rad(np.arange(params.first_step, params.last_step + 1)))
    c, s = np.cos(angles), np.sin(angles)
    ranges = np.full(angles.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for t in (left_m / s, -1.5 / s, 8.0 / c):
            ranges = np.where(t > 0, np.minimum(ranges, t), ranges)
    return ranges


CONFIG = """\
preset = "custom"
[lidar]
port = "{lidar}"
reopen_backoff_max_s = 0.2
[vesc]
port = "{vesc}"
reopen_backoff_max_s = 0.2
[drive]
mode = "wall_follow"
side = "left"
speed_mps = 1.0
desired_distance_m = 0.5
[steering]
law = "pid"
[pid]
kp = 0.3
ki = 0.0
kd = 0.0
derivative_filter_s = 0.0
[speed]
adaptive = false
"""

LIVE_VIEW_CONFIG = """\
[live_view]
enabled = true
host = "127.0.0.1"
port = {port}
"""
# The Foxglove protocol's subprotocol as foxglove-sdk names it (older servers: the second).
LIVE_VIEW_SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def free_port() -> int:
    with socket.create_server(("127.0.0.1", 0)) as s:
        return int(s.getsockname()[1])


def watch_live_view(port: int) -> None:
    """`--watch-live-view PORT`: a Foxglove client subscribed to every channel the daemon
    advertises, reconnecting until the daemon listens; on SIGINT it prints the messages and
    bytes received as one JSON line. A process of its own: in this one, its reads would delay
    the emulators' and so the figures."""
    from websockets.exceptions import WebSocketException
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    received: Counter[str] = Counter()
    try:
        while True:
            try:
                with connect(f"ws://127.0.0.1:{port}", max_size=None,
                             subprotocols=[Subprotocol(p) for p in LIVE_VIEW_SUBPROTOCOLS]) as ws:
                    for frame in ws:
                        if isinstance(frame, bytes):
                            received["messages"] += 1
                            received["bytes"] += len(frame)
                        elif (op := json.loads(frame))["op"] == "advertise":
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": c["id"], "channelId": c["id"]} for c in op["channels"]]}))
            except (OSError, WebSocketException):
                time.sleep(0.1)
    except KeyboardInterrupt:
        print(json.dumps(received), flush=True)


async def stop_watcher(watcher: asyncio.subprocess.Process) -> Counter[str]:
    """What the watcher received; nothing if it died or does not answer SIGINT."""
    if watcher.returncode is None:
        watcher.send_signal(signal.SIGINT)
    try:
        out, _ = await asyncio.wait_for(watcher.communicate(), 10)
    except TimeoutError:
        watcher.kill()
        await watcher.wait()
        return Counter()
    lines = out.decode().splitlines()
    return Counter(json.loads(lines[-1]) if lines else {})


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime


def peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


class Tagged:
    """The emulator's range source: scan i shows the left wall at DISTANCES_M[i % K]."""

    def __init__(self) -> None:
        self.frames = [scene_ranges(d) for d in DISTANCES_M]
        self.calls = 0

    def __call__(self, _sensor_time_s: float) -> np.ndarray:
        ranges = self.frames[self.calls % len(self.frames)]
        self.calls += 1
        return ranges


class Session:
    """The emulated devices and their ptys, served once for every run of the session: the
    floor and the daemon take turns on the same ports (each stops the stream, QT, as it
    exits, and the next one's start-up stops it again). `sent_s[i]` is when scan i's last
    byte was written, over the whole session; scan i shows tag i % K."""

    def __init__(self, workdir: Path, scans: int, phase_s: float | None = None) -> None:
        self.workdir = workdir
        self.hokuyo = EmulatedHokuyo(MODEL, source=Tagged(), phase_s=phase_s)
        self.vesc = EmulatedVesc(history_len=20 * (scans + WARMUP_SCANS) + 1000)
        self.sent_s: list[float] = []
        self.lidar = PtyPort(self.hokuyo, link_dir=str(workdir), name="hokuyo",
                             on_flushed=self._flushed)
        self.vport = PtyPort(self.vesc, link_dir=str(workdir), name="vesc")

    def _flushed(self, t: float) -> None:
        while len(self.sent_s) < self.hokuyo.counters.scans:
            self.sent_s.append(t)

    def plug(self) -> None:
        self.lidar.plug()
        self.vport.plug()

    def close(self) -> None:
        self.lidar.close()
        self.vport.close()

    async def measure(self, kind: str, scans: int, peer: Path | None = None,
                      py_spy: str | None = None,
                      dump: str | None = None, cprofile: str | None = None,
                      live_view: str | None = None) -> dict[str, object]:
        """One run of `kind` ("floor", "daemon", or "peer": the daemon of the tree `peer`):
        warm-up, then `scans` scans measured."""
        workdir, hokuyo, vesc = self.workdir, self.hokuyo, self.vesc
        vesc.history.clear()
        base = hokuyo.counters.scans  # scans before this run's: not its own
        log_path = workdir / f"{kind}.log"
        log = open(log_path, "wb")
        live_port = None
        if kind == "floor":
            argv = [str(REPO / "benchmarks" / "floor.py"), "--lidar", self.lidar.path,
                    "--vesc", self.vport.path, "--model", MODEL]
        else:
            config = workdir / "config.toml"
            config_text = CONFIG.format(lidar=self.lidar.path, vesc=self.vport.path)
            live_port = free_port() if live_view else None
            if live_port is not None:
                config_text += LIVE_VIEW_CONFIG.format(port=live_port)
            config.write_text(config_text)
            profile = ["-m", "cProfile", "-o", cprofile] if cprofile else []  # deterministic, slower
            argv = [*profile, "-m", "racecar", "run", "--config", str(config)]
        tree = peer if kind == "peer" and peer is not None else REPO
        proc = await asyncio.create_subprocess_exec(
            sys.executable, *argv, stdin=asyncio.subprocess.DEVNULL, stdout=log, stderr=log,
            # The car lock in the session's folder: `--together` runs two daemons at once.
            env=dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(tree),
                     RACECAR_LOCK_DIR=str(workdir)), cwd=str(tree))
        spy = None
        if py_spy:  # profile the process (py-spy from the venv; the cost figures then include it)
            spy = await asyncio.create_subprocess_exec(
                str(Path(sys.executable).parent / "py-spy"), "record", "--pid", str(proc.pid),
                "--rate", "1000", "--format", "raw", "--output", py_spy,
                stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL)
        received: Counter[str] = Counter()
        watcher = None
        if live_port is not None and live_view == "watched":
            watcher = await asyncio.create_subprocess_exec(
                sys.executable, __file__, "--watch-live-view", str(live_port),
                stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE)
        first, total = base + WARMUP_SCANS, base + WARMUP_SCANS + scans
        cpu0 = wall0 = None
        deadline = time.monotonic() + (total - base) * 0.025 + 30.0
        try:
            while hokuyo.counters.scans < total:
                if proc.returncode is not None:
                    raise RuntimeError(f"{kind} exited {proc.returncode}: "
                                       + log_path.read_text()[-2000:])
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{kind} timed out: " + log_path.read_text()[-2000:])
                if cpu0 is None and hokuyo.counters.scans >= first:
                    cpu0, wall0, scans0 = cpu_s(proc.pid), time.monotonic(), hokuyo.counters.scans
                await asyncio.sleep(0.01)
            await asyncio.sleep(0.1)  # the last scan's command
            cpu1, wall1, scans1 = cpu_s(proc.pid), time.monotonic(), hokuyo.counters.scans
            rss = peak_rss_mb(proc.pid)
        finally:
            if watcher is not None:
                received = await stop_watcher(watcher)
            if spy is not None and spy.returncode is None:
                spy.send_signal(signal.SIGINT)
                await spy.wait()
            if proc.returncode is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    await asyncio.wait_for(proc.wait(), 5)
                except TimeoutError:
                    proc.kill()
                    await proc.wait()
            log.close()
        assert cpu0 is not None and wall0 is not None
        figures = self._latencies(first, total, list(vesc.history), dump)
        # The daemon's own view (its status line, once a second): from the read that completed
        # a scan to the command written, so the rest of the e2e figure is the ptys and wake-ups.
        status = re.findall(r"latency median ([0-9.]+) ms, max ([0-9.]+) ms", log_path.read_text())
        cpu = cpu1 - cpu0
        return {
            "kind": kind, **figures, **percentiles(figures["latencies_ms"]),  # type: ignore[arg-type]
            "cpu_s": cpu, "window_scans": scans1 - scans0,
            "cpu_ms_per_scan": cpu * 1e3 / (scans1 - scans0), "core_share": cpu / (wall1 - wall0),
            "peak_rss_mb": rss, "window_s": wall1 - wall0,
            "daemon_median_ms": float(np.median([float(m) for m, _ in status])) if status else None,
            "daemon_max_ms": max(float(x) for _, x in status) if status else None,
            "load_avg": os.getloadavg()[0],
            "live_view": live_view, "live_view_messages": received["messages"],
            "live_view_bytes": received["bytes"],
        }

    def _latencies(self, first: int, total: int, history: list[tuple[float, object]],
                   dump: str | None) -> dict[str, object]:
        """Match the run's commands to the scans they answer (see the module docstring)."""
        # Command = (first frame's read time, servo position); the motor frame comes first.
        commands: list[tuple[float, float]] = []
        motor_s: float | None = None
        for t, command in history:
            if isinstance(command, (SetDuty, SetRpm, SetCurrentBrake)):
                motor_s = t
            elif isinstance(command, SetServoPos) and motor_s is not None:
                commands.append((motor_s, round(command.pos, 3)))
                motor_s = None
        sent = np.asarray(self.sent_s)
        tags = np.arange(sent.size) % len(DISTANCES_M)

        def newest_before(t: float) -> int:
            return int(np.searchsorted(sent, t, side="right")) - 1

        votes: dict[float, Counter[int]] = {}
        for t, servo in commands:
            i = newest_before(t)
            if i >= first:
                votes.setdefault(servo, Counter())[int(tags[i])] += 1
        servo_class = {servo: c.most_common(1)[0][0] for servo, c in votes.items()
                       if c.most_common(1)[0][1] >= 3}
        if sorted(Counter(servo_class.values()).values(), reverse=True)[:1] != [1] or \
                len(servo_class) != len(DISTANCES_M):
            raise RuntimeError(f"scans are not told apart by their command: {votes}")
        answered: dict[int, float] = {}
        keepalives = unmatched = 0
        for t, servo in commands:
            klass = servo_class.get(servo)
            i = newest_before(t)
            if klass is None or i < 0:
                unmatched += i >= first  # before that: arming, brakes, no tag yet
                continue
            while i >= 0 and tags[i] != klass:
                i -= 1
            if i < first:
                continue
            if i in answered:
                keepalives += 1
                continue
            answered[i] = t - sent[i]
        measured = range(first, min(sent.size, total))
        latencies = np.array([answered[i] for i in measured if i in answered]) * 1e3
        # A scan that came over 3 periods (75 ms) after the one before it is stale to the
        # daemon's supervisor, which brakes and re-arms after 10 healthy scans: the scans of
        # that window are answered by a brake, by design. Such gaps are the emulator's (this
        # process starved of CPU), so those scans are counted apart, as "held", not skipped.
        gaps = np.diff(sent, prepend=sent[0]) if sent.size else sent
        held_until = -1
        held = skipped = 0
        for i in measured:
            if gaps[i] > 3 * 0.025:
                held_until = i + 12
            if i not in answered:
                if i <= held_until:
                    held += 1
                else:
                    skipped += 1
        if dump:
            Path(dump).write_text(json.dumps({"sent_s": sent[first:total].tolist(), "history": [
                (t, type(c).__name__, str(c)) for t, c in history], "latency_s": {
                str(i): answered[i] for i in measured if i in answered}}))
        # How old the newest GET_VALUES request was when each scan was sent: the telemetry the
        # step then reads is that old, less the reply's own time (the daemon's, not the floor's).
        polls = np.array([t for t, c in history if isinstance(c, GetValuesRequest)])
        scan_s = sent[first:total]
        newest = np.searchsorted(polls, scan_s, side="right") - 1
        request_age_ms = (scan_s[newest >= 0] - polls[newest[newest >= 0]]) * 1e3
        in_window = np.count_nonzero((polls >= scan_s[0]) & (polls <= scan_s[-1])) if scan_s.size else 0
        window = gaps[first:total]
        return {
            "polls_per_scan": in_window / max(1, scan_s.size - 1),
            "request_age_ms": request_age_ms,
            "scans": len(measured), "latencies_ms": latencies, "skipped": skipped,
            "held_after_emulator_stall": held,
            "emulator_late_scans": int((window > 1.5 * 0.025).sum()),
            "emulator_worst_gap_ms": float(window.max() * 1e3),
            "keepalives": keepalives, "unmatched_commands": unmatched,
        }


def print_round(run: dict[str, object], round_: int, note: str = "") -> None:
    """Number a run by its round, and print its line as it ends."""
    run["round"] = round_
    print(f"  round {round_} {run['kind']:6s} p50 {run['p50_ms']:.3f} ms, "
          f"p99 {run['p99_ms']:.3f} ms, p99.9 {run['p999_ms']:.3f} ms, "
          f"{run['cpu_ms_per_scan']:.3f} ms CPU/scan ({run['core_share']:.1%}), "
          f"load {run['load_avg']:.2f}{note}", file=sys.stderr, flush=True)


async def alternate(workdir: Path, rounds: int, scans: int, floor: bool, peer: Path | None,
                    py_spy: str | None, dump: str | None, cprofile: str | None,
                    live_view: str | None) -> list[dict[str, object]]:
    """`rounds` rounds of the floor then the daemon (A B A B ...) on one session's devices,
    and the peer tree's daemon after them if there is one (A B C A B C ...); the profilers,
    the dump and the live view are the daemon's (FILE.N for round N)."""
    session = Session(workdir, scans)
    session.plug()
    runs = []
    # The emulators keep every command they hear (hundreds of thousands of objects by the
    # end): the collector's full passes over them would stall this process's loop, and so the
    # emulated lidar, by tens of ms. The instrument must not stall: no collection while it runs.
    try:
        with without_gc_pauses():
            for n in range(rounds):
                suffix = "" if rounds == 1 else f".{n + 1}"
                if floor:
                    runs.append(await session.measure("floor", scans))
                runs.append(await session.measure(
                    "daemon", scans, py_spy=py_spy and py_spy + suffix,
                    dump=dump and dump + suffix, cprofile=cprofile and cprofile + suffix,
                    live_view=live_view))
                if peer is not None:
                    runs.append(await session.measure("peer", scans, peer))
                for r in runs[-(1 + floor + (peer is not None)):]:
                    print_round(r, n + 1)
    finally:
        session.close()
    return runs


async def together(workdir: Path, rounds: int, scans: int, peer: Path | None,
                   live_view: str | None) -> list[dict[str, object]]:
    """`rounds` rounds of the floor, the daemon (and the peer) all running at once, each on
    devices and ptys of its own, their scans on one grid of this process's clock a third or
    half of a period apart: every figure of a round is measured over the same seconds, so
    the host's drift between runs cannot tilt a ratio."""
    kinds = ["floor", "daemon"] + (["peer"] if peer is not None else [])
    period = MODELS[MODEL].scan_period_s
    sessions = []
    for i, kind in enumerate(kinds):
        (workdir / kind).mkdir()
        sessions.append(Session(workdir / kind, scans, phase_s=i * period / len(kinds)))
    for session in sessions:
        session.plug()
    runs: list[dict[str, object]] = []
    try:
        with without_gc_pauses():
            for n in range(rounds):
                done = await asyncio.gather(*(
                    session.measure(kind, scans, peer if kind == "peer" else None,
                                    live_view=live_view if kind == "daemon" else None)
                    for kind, session in zip(kinds, sessions)))
                for r in done:
                    print_round(r, n + 1, " (together)")
                runs.extend(done)
    finally:
        for session in sessions:
            session.close()
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=1000, help="measured scans per run (after warm-up)")
    parser.add_argument("--rounds", type=int, default=3, help="rounds of floor then daemon")
    parser.add_argument("--no-floor", action="store_true", help="the daemon's runs only")
    parser.add_argument("--together", action="store_true",
                        help="run the floor, the daemon (and the peer) at once, each on its own "
                             "devices, scans interleaved, instead of in turn")
    parser.add_argument("--peer", type=Path, metavar="TREE",
                        help="also run the daemon of another source tree each round (a lever's "
                             "before and after, alternating in one session)")
    parser.add_argument("--keep", action="store_true", help="keep the work folder (the logs)")
    parser.add_argument("--py-spy", metavar="FILE", help="record a py-spy profile (raw) of the daemon")
    parser.add_argument("--cprofile", metavar="FILE", help="run the daemon under cProfile")
    parser.add_argument("--dump", metavar="FILE", help="write every scan's send time and latency (JSON)")
    parser.add_argument("--live-view", nargs="?", const="watched", choices=("idle", "watched"),
                        help="serve the live view (idle: no client; watched, the default: a "
                             "client subscribed to every channel)")
    parser.add_argument("--watch-live-view", type=int, metavar="PORT", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.watch_live_view is not None:
        watch_live_view(args.watch_live_view)
        return
    workdir = Path(tempfile.mkdtemp(prefix="racecar-e2e-"))
    if args.together:
        if args.no_floor or args.py_spy or args.dump or args.cprofile:
            parser.error("--together runs the floor beside the daemon, without profilers or dump")
        runs = asyncio.run(together(workdir, args.rounds, args.scans, args.peer, args.live_view))
    else:
        runs = asyncio.run(alternate(workdir, args.rounds, args.scans, not args.no_floor,
                                     args.peer, args.py_spy, args.dump, args.cprofile,
                                     args.live_view))
    figures = report(runs, args.rounds, args.scans, MODEL, WARMUP_SCANS, args.together)
    if args.keep:
        print(f"  logs: {workdir}")
    else:
        shutil.rmtree(workdir)
    print(json.dumps({"benchmark": "e2e_latency", **figures, "together": args.together,
                      "cpus": os.cpu_count(),
                      "python": platform.python_version()}))


if __name__ == "__main__":
    main()
