"""`racecar run` on the bench: the real daemon, a subprocess, drives emulated devices through
real pseudo-terminals. Each test is a scenario, an action, and what the emulated VESC saw.

Times are measured and printed (run with -s to see them) but only bounded generously: the
functional limit is the configured stale time, and this machine is shared.
"""

from __future__ import annotations

import ast
import asyncio
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from bench import (
    ARMED_BY_SIGUSR1,
    Bench,
    Switchable,
    is_forward,
    launcher,
    servo_to_steering,
    walls,
)

from drivers.vesc import SetCurrentBrake, SetServoPos

REPO = Path(__file__).resolve().parent.parent
STALE_S = 3 * 0.025  # the default stale-scan time on a UST-10LX (3 periods at 40 Hz)
# Generous bound for "brakes within the stale time": stale time, a keep-alive tick, and a
# scheduling allowance for a loaded 2-core machine.
BRAKE_BOUND_S = STALE_S + 0.5


def run(coro):  # type: ignore[no-untyped-def]
    return asyncio.run(asyncio.wait_for(coro, 30))


def test_follows_the_wall_it_was_told_to(tmp_path: Path) -> None:
    """Scenario: a 1.6 m corridor, walls 0.8 m to each side; desired 0.5 m. Following the
    left wall steers left (toward it), following the right one steers right."""

    async def steering_for(side: str, sub: Path) -> float:
        sub.mkdir()
        source = walls(left_m=0.8, right_m=0.8, ahead_m=8.0)
        async with Bench(sub, source=source,
                         config={"drive": {"side": side, "speed_mps": 1.0}}) as bench:
            start = time.monotonic()
            # Driving, and settled for 0.3 s (a hold on a busy machine only delays this).
            await bench.wait_for(lambda: bench.driving() and time.monotonic() - start > 0.3
                                 and bench.vesc.last_servo is not None, 5, "driving")
            assert bench.vesc.last_servo is not None
            return servo_to_steering(bench.vesc.last_servo.value)

    left = run(steering_for("left", tmp_path / "left"))
    right = run(steering_for("right", tmp_path / "right"))
    print(f"steering following left {left:+.3f} rad, right {right:+.3f} rad")
    assert left > 0.05 and right < -0.05


def test_brakes_when_an_obstacle_appears_ahead(tmp_path: Path) -> None:
    """Scenario: driving straight at 1 m/s; a wall appears 0.3 m ahead of the lidar (0.09 m
    ahead of the bumper, inside the stopping distance). Outcome: a brake that holds."""

    async def scenario() -> float:
        source = Switchable(walls(left_m=0.5, ahead_m=8.0))
        async with Bench(tmp_path, source=source,
                         config={"drive": {"mode": "straight", "speed_mps": 1.0}}) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            source.source = walls(left_m=0.5, ahead_m=0.3)
            took = await bench.wait_for(bench.braking, 2, "brake for the obstacle")
            await asyncio.sleep(0.3)
            assert bench.braking(), "the stop must hold while the obstacle is there"
            assert "gate stop" in bench.log()
            return took

    took = run(scenario())
    print(f"obstacle ahead: first brake after {took * 1e3:.0f} ms")


LIDAR_FAULTS = ["stall", "unplug", "garbage", "bad_checksums", "truncated", "error_status",
                "blinded", "frozen_clock"]


@pytest.mark.parametrize("fault", LIDAR_FAULTS)
def test_lidar_fault_brakes_then_recovers(tmp_path: Path, fault: str) -> None:
    """Scenario: driving; then the lidar stalls, is unplugged, sends only corrupt frames, only
    frames with wrong checksums, only truncated frames, reports an error status (01, laser
    malfunction) instead of scans, is blinded (most points error codes) or repeats its
    timestamp. Outcome: a brake within the stale time (bounded generously), the daemon keeps
    running, and it drives again only after the fault ends and healthy scans return."""

    async def scenario() -> tuple[float, float]:
        async with Bench(tmp_path, config={"drive": {"speed_mps": 1.0}}) as bench:
            hokuyo = bench.hokuyo
            await bench.wait_for(bench.driving, 5, "driving")
            start = {"stall": hokuyo.stall, "unplug": bench.lidar_port.unplug,
                     "garbage": lambda: hokuyo.corrupt_frames(10_000),
                     "bad_checksums": lambda: hokuyo.bad_checksums(10_000),
                     "truncated": lambda: hokuyo.truncate_frames(10_000),
                     "error_status": lambda: hokuyo.inject_status("01", 10_000),
                     "blinded": lambda: hokuyo.drop_points(0.95),
                     "frozen_clock": hokuyo.freeze_timestamp}[fault]
            end = bench.lidar_port.plug if fault == "unplug" else hokuyo.clear_faults
            start()
            braked = await bench.wait_for(bench.braking, 2, f"brake after {fault}")
            await asyncio.sleep(0.5)
            assert bench.braking(), f"the car must stay braked while the fault lasts ({fault})"
            assert bench.proc is not None and bench.proc.returncode is None
            scans_before = hokuyo.counters.scans
            end()
            resumed = await bench.wait_for(bench.driving, 5, f"driving after {fault} ended")
            # At least `healthy_scans_to_arm` (10) healthy scans came before driving again.
            assert hokuyo.counters.scans - scans_before >= 10, bench.log()
            return braked, resumed

    braked, resumed = run(scenario())
    print(f"{fault}: brake after {braked * 1e3:.0f} ms, driving again {resumed * 1e3:.0f} ms "
          "after the fault ended")
    assert braked < BRAKE_BOUND_S


def test_a_burst_of_random_bytes_costs_at_most_a_short_hold(tmp_path: Path) -> None:
    """Scenario: driving; 4 KiB of random bytes arrive between two scans. Outcome: the daemon
    resynchronises on the next scan and keeps driving (or re-arms at once), and never dies."""

    async def scenario() -> None:
        async with Bench(tmp_path, config={"drive": {"speed_mps": 1.0}}) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            bench.hokuyo.send_garbage(4096)
            await asyncio.sleep(0.3)
            await bench.wait_for(bench.driving, 3, "driving after the burst")
            assert bench.proc is not None and bench.proc.returncode is None
            assert bench.vesc.malformed_frames == 0

    run(scenario())


def test_vesc_lost_and_back(tmp_path: Path) -> None:
    """Scenario: driving; the VESC's port closes, then comes back. Outcome: the daemon keeps
    running, reopens the port, and drives again; it never wrote a malformed frame."""

    async def scenario() -> None:
        async with Bench(tmp_path, config={"drive": {"speed_mps": 1.0}}) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            bench.vesc_port.unplug()
            await asyncio.sleep(0.5)
            assert bench.proc is not None and bench.proc.returncode is None
            bench.vesc.last_motor_command = None
            bench.vesc_port.plug()
            await bench.wait_for(bench.driving, 5, "driving after the VESC came back")
            assert bench.vesc.malformed_frames == 0
            assert "vesc" in bench.log().lower()

    run(scenario())


def test_vesc_lost_just_after_a_scan(tmp_path: Path) -> None:
    """Scenario: driving; the VESC's port closes just after a scan went out, five times over. The
    daemon then wakes to the scan and the hang-up together, and sometimes writes that scan's
    command into the dead port before it reads the hang-up (EIO; about half the time here).
    Outcome: the daemon keeps running, reopens the port and drives again every time. How often
    the write failed is printed, not asserted: that is the machine's timing, and the next test
    makes it fail on purpose."""
    unplugs = 5
    lidar = walls(left_m=0.5, ahead_m=5.0)
    unplug_after_next_scan = False

    def source(t: float) -> np.ndarray:
        nonlocal unplug_after_next_scan
        if unplug_after_next_scan:
            unplug_after_next_scan = False
            # After the emulator's callback that writes this scan, before the daemon can run.
            asyncio.get_running_loop().call_soon(bench.vesc_port.unplug)
        return lidar(t)

    bench = Bench(tmp_path, config={"drive": {"speed_mps": 1.0}}, source=source)

    async def scenario() -> None:
        nonlocal unplug_after_next_scan
        async with bench:
            for attempt in range(unplugs):
                await bench.wait_for(bench.driving, 5, f"driving before unplug {attempt + 1}")
                unplug_after_next_scan = True
                await bench.wait_for(lambda: not bench.vesc_port.plugged, 1, "the unplug")
                await asyncio.sleep(0.2)
                assert bench.proc is not None and bench.proc.returncode is None, bench.log()
                bench.vesc.last_motor_command = None
                bench.vesc_port.plug()
            await bench.wait_for(bench.driving, 5, "driving after the last unplug")
            assert bench.vesc.malformed_frames == 0
            failed_writes = bench.log().count("port lost during a write")
            print(f"{failed_writes} of {unplugs} unplugs failed a write")

    run(scenario())


HOLDING = "holding a write until its port hangs up"


def write_into_a_dead_port(name: str) -> str:
    """The real daemon, except that after SIGUSR1 its next write to the port whose path ends
    in `name` waits until that port has hung up and only then goes to the kernel, which fails
    it with EIO: the race of the test above, lost every time. Both drivers write through
    `drivers.serial_transport.write`. The wait is bounded, so a test gone wrong fails instead
    of hanging."""
    return launcher(ARMED_BY_SIGUSR1 + f"""
import select
import drivers.serial_transport
_write = drivers.serial_transport.write
def write(transport, data):
    global _armed
    port = transport.get_extra_info("serial")
    if _armed and port.port.endswith({"/" + name!r}) and not transport.is_closing():
        _armed = False
        print({HOLDING!r}, flush=True)
        poller = select.poll()
        poller.register(port.fd, select.POLLHUP)
        poller.poll(10_000)
    return _write(transport, data)
drivers.serial_transport.write = write
""")


@pytest.mark.parametrize("device", ["vesc", "lidar"])
def test_a_port_lost_while_the_daemon_writes_to_it(tmp_path: Path, device: str) -> None:
    """Scenario: driving; five times, the VESC's (or the lidar's) port closes while the daemon
    is about to write to it (a motor command, a telemetry poll; the lidar's II poll), so the
    write fails with EIO before the daemon could read the hang-up. Outcome: each failed write
    is logged as a lost port, never a crash; the daemon reopens the port and drives again every
    time, and every frame the VESC read was well formed."""
    unplugs = 5

    async def scenario() -> None:
        async with Bench(tmp_path, config={"drive": {"speed_mps": 1.0}},
                         launcher=write_into_a_dead_port(
                             "vesc" if device == "vesc" else "hokuyo")) as bench:
            port = bench.vesc_port if device == "vesc" else bench.lidar_port
            for attempt in range(1, unplugs + 1):
                await bench.wait_for(bench.driving, 5, f"driving before unplug {attempt}")
                await bench.signal(signal.SIGUSR1)
                await bench.wait_for(lambda: bench.log().count(HOLDING) == attempt, 5,
                                     f"the daemon holding write {attempt}")
                port.unplug()
                await bench.wait_for(
                    lambda: bench.log().count("port lost during a write") == attempt, 5,
                    f"failed write {attempt} reported")
                assert bench.proc is not None and bench.proc.returncode is None, bench.log()
                if device == "lidar":
                    await bench.wait_for(bench.braking, 5, f"a brake after unplug {attempt}")
                bench.vesc.last_motor_command = None
                port.plug()
            await bench.wait_for(bench.driving, 5, "driving after the last unplug")
            assert bench.vesc.malformed_frames == 0
            assert "unhandled error" not in bench.log()

    run(scenario())


@pytest.mark.parametrize("device", ["vesc", "lidar"])
def test_a_port_that_stops_taking_bytes_is_lost_not_a_frozen_daemon(tmp_path: Path,
                                                                     device: str) -> None:
    """Scenario: driving; the VESC (or the lidar) stops taking bytes: the daemon's writes find
    the line flow-stopped (EAGAIN), as behind an XOFF or a USB endpoint no longer drained.
    pyserial retries such a write in a busy loop without end, which froze the whole daemon.
    Outcome: the write is not tried, the port is reported lost and reopened, the daemon goes on
    reading the other device meanwhile, and drives again once the device takes bytes."""

    async def scenario() -> None:
        async with Bench(tmp_path, config={"drive": {"speed_mps": 1.0}}) as bench:
            port = bench.vesc_port if device == "vesc" else bench.lidar_port
            await bench.wait_for(bench.driving, 5, "driving")
            port.take_bytes(False)
            noticed_s = await bench.wait_for(lambda: "takes no bytes" in bench.log(), 5,
                                             "the port reported as taking no bytes")
            print(f"{device} stopped taking bytes: reported after {1000 * noticed_s:.0f} ms")
            # The loop is not stuck in a write: the healthy device is still served.
            if device == "vesc":
                polls = bench.hokuyo.requests.count("II")
                await bench.wait_for(lambda: bench.hokuyo.requests.count("II") > polls + 3, 5,
                                     "the lidar's self-test polled on")
            else:
                commands = len(bench.vesc.history)
                braked_s = await bench.wait_for(bench.braking, 5, "a brake") + noticed_s
                print(f"braked {1000 * braked_s:.0f} ms after the lidar stopped taking bytes")
                await bench.wait_for(lambda: len(bench.vesc.history) > commands + 3, 5,
                                     "the VESC fed on")
            assert bench.proc is not None and bench.proc.returncode is None, bench.log()
            port.take_bytes(True)
            bench.vesc.last_motor_command = None
            again_s = await bench.wait_for(bench.driving, 10, "driving once the device takes bytes")
            print(f"drove again {1000 * again_s:.0f} ms after it took bytes again")
            assert bench.vesc.malformed_frames == 0

    run(scenario())


def test_startup_waits_for_healthy_scans(tmp_path: Path) -> None:
    """Scenario: a fresh start. Outcome: no forward command before both devices answered and
    `healthy_scans_to_arm` healthy scans arrived."""

    async def scenario() -> None:
        async with Bench(tmp_path, config={"daemon": {"healthy_scans_to_arm": 20}}) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            first_forward = next(t for t, c in bench.vesc.history
                                 if not isinstance(c, (SetCurrentBrake, SetServoPos))
                                 and getattr(c, "duty", 0) > 0)
            assert bench.hokuyo.counters.scans >= 20
            # Everything written before the first forward command was a brake.
            before = [c for t, c in bench.motor_commands_since(0.0) if t < first_forward]
            assert all(isinstance(c, SetCurrentBrake) for c in before)

    run(scenario())


def test_sighup_applies_a_valid_file_and_keeps_the_config_on_an_invalid_one(tmp_path: Path) -> None:
    async def scenario() -> None:
        async with Bench(tmp_path, config={"drive": {"speed_mps": 1.0}}) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            assert bench.vesc.last_duty is not None
            slow_duty = bench.vesc.last_duty.value
            bench.write_config({"drive": {"speed_mps": 2.0}, "daemon": {"stale_telemetry_speed_mps": 3.0}})
            await bench.signal(signal.SIGHUP)
            await bench.wait_for(lambda: "config reloaded" in bench.log(), 3, "reload")
            await bench.wait_for(lambda: bench.vesc.last_duty is not None
                                 and bench.vesc.last_duty.value > slow_duty, 3, "faster duty")
            fast_duty = bench.vesc.last_duty.value
            bench.config_path.write_text("[drive]\nspeed_mps = 'fast'\n")
            await bench.signal(signal.SIGHUP)
            await bench.wait_for(lambda: "reload rejected" in bench.log(), 3, "rejection")
            assert "drive.speed_mps" in bench.log()
            await asyncio.sleep(0.2)
            # Still driving on the config that was running (a hold would only delay this).
            await bench.wait_for(lambda: bench.driving() and bench.vesc.last_duty is not None
                                 and bench.vesc.last_duty.value == pytest.approx(fast_duty),
                                 3, "driving on the running config")

    run(scenario())


def test_sigterm_brakes_centres_and_exits_0(tmp_path: Path) -> None:
    async def scenario() -> None:
        async with Bench(tmp_path, source=walls(left_m=0.9, ahead_m=8.0)) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            await bench.signal(signal.SIGTERM)
            assert await bench.exit_code() == 0
            assert bench.braking()
            assert bench.vesc.last_servo is not None
            assert servo_to_steering(bench.vesc.last_servo.value) == pytest.approx(0.0, abs=0.002)
            assert bench.vesc.malformed_frames == 0

    run(scenario())


STOP_WITH_A_SCAN_PENDING = launcher(ARMED_BY_SIGUSR1 + """
from racecar.car.daemon import Daemon
_on_scan = Daemon._on_scan
def on_scan(self, scan):
    global _armed
    _on_scan(self, scan)
    if _armed:
        _armed = False
        self._finish(0, "signal SIGTERM, a scan pending")
Daemon._on_scan = on_scan
""")


def test_a_stop_with_a_scan_pending_stays_braked(tmp_path: Path) -> None:
    """Scenario: driving; the stop (a signal, the end of a directed run) comes while a scan is
    waiting for its control step: the launcher stops the daemon right after the next scan is
    queued, the order a signal arriving between the two would give. Outcome: the queued scan
    is never turned into a motor command: the last thing the VESC hears is the stop's brake,
    and the daemon exits 0."""

    async def scenario() -> None:
        async with Bench(tmp_path, source=walls(left_m=0.9, ahead_m=8.0),
                         launcher=STOP_WITH_A_SCAN_PENDING) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            armed_s = time.monotonic()
            await bench.signal(signal.SIGUSR1)
            assert await bench.exit_code() == 0
            assert "a scan pending" in bench.log()
            after = [c for _, c in bench.motor_commands_since(armed_s)]
            first_brake = next(i for i, c in enumerate(after) if isinstance(c, SetCurrentBrake))
            assert not any(is_forward(c) for c in after[first_brake:]), after[first_brake:]
            assert bench.vesc.malformed_frames == 0

    run(scenario())


def test_sd_notify_ready_and_watchdog(tmp_path: Path) -> None:
    async def scenario() -> None:
        async with Bench(tmp_path, notify=True) as bench:
            await bench.wait_for(lambda: any("READY=1" in n for n in bench.notifications), 5, "READY=1")
            await bench.wait_for(lambda: any("WATCHDOG=1" in n for n in bench.notifications), 2, "WATCHDOG=1")
            await bench.signal(signal.SIGTERM)
            assert await bench.exit_code() == 0
            assert any("STOPPING=1" in n for n in bench.notifications)

    run(scenario())


def test_bad_config_exits_2_naming_the_key(tmp_path: Path) -> None:
    import subprocess
    import sys
    bad = tmp_path / "bad.toml"
    bad.write_text("[safety]\nfront_cone_deg = -3\n")
    result = subprocess.run([sys.executable, "-m", "racecar", "run", "--config", str(bad)],
                            capture_output=True, text=True, timeout=30, cwd=REPO)
    assert result.returncode == 2
    assert "safety.front_cone_deg" in result.stderr


def test_only_the_motor_module_writes_to_the_vesc() -> None:
    """Structure: the VESC's command classes and its write method are reachable from one module
    only, `racecar/car/motor.py`, whose only forward-motion write is the gate's output."""
    writers = {"SetDuty", "SetRpm", "SetCurrent", "SetCurrentBrake", "SetServoPos", "Alive"}
    offenders = []
    for path in sorted((REPO / "racecar").rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        rel = path.relative_to(REPO).as_posix()
        for node in ast.walk(tree):
            names: set[str] = set()
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("drivers.vesc"):
                names = {a.name for a in node.names} & (writers | {"VescLink", "VescSession"})
            elif isinstance(node, ast.Attribute) and node.attr == "send":
                names = {"send"}
            if names and rel != "racecar/car/motor.py" \
                    and not (rel == "racecar/car/daemon.py" and names == {"VescLink"}) \
                    and not (rel == "racecar/car/check.py" and names == {"VescSession"}):
                offenders.append(f"{rel}:{node.lineno} {sorted(names)}")
    assert offenders == []
    motor = (REPO / "racecar" / "car" / "motor.py").read_text()
    # The one forward write is the pipeline's (gated) step, inside MotorOutput.drive.
    assert motor.count("pipeline.step(") == 1


def test_loop_timing_uses_the_monotonic_clock() -> None:
    """No interval in the daemon's path is measured on the wall clock."""
    for rel in ("racecar/car/daemon.py", "racecar/car/motor.py", "racecar/car/supervisor.py",
                "drivers/hokuyo.py", "drivers/vesc_link.py"):
        text = (REPO / rel).read_text()
        assert "time.time(" not in text and "datetime.now" not in text, rel
    assert time.get_clock_info("monotonic").monotonic


def test_stale_telemetry_caps_the_speed_until_it_returns(tmp_path: Path) -> None:
    """Scenario: driving straight at 2 m/s; the VESC stops answering GET_VALUES. Outcome: the
    commanded speed drops to the stale-telemetry cap (1 m/s) and comes back with telemetry."""
    from drivers.emulated.vesc import Fault

    async def scenario() -> tuple[float, float, float]:
        config = {"drive": {"mode": "straight", "speed_mps": 2.0},
                  "daemon": {"stale_telemetry_speed_mps": 1.0}}
        async with Bench(tmp_path, source=walls(left_m=0.5, ahead_m=8.0), config=config) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            await asyncio.sleep(0.2)
            assert bench.vesc.last_duty is not None
            fresh = bench.vesc.last_duty.value
            bench.vesc.inject(Fault.SILENT)
            await bench.wait_for(lambda: bench.vesc.last_duty.value < 0.75 * fresh, 3, "capped duty")
            await asyncio.sleep(0.2)
            await bench.wait_for(bench.driving, 3, "driving while capped")
            capped = bench.vesc.last_duty.value
            bench.vesc.clear_faults()
            await bench.wait_for(lambda: bench.vesc.last_duty.value == pytest.approx(fresh), 3,
                                 "full duty again")
            return fresh, capped, bench.vesc.last_duty.value

    fresh, capped, again = run(scenario())
    print(f"duty with telemetry {fresh:.3f}, stale {capped:.3f}, back {again:.3f}")
    assert capped == pytest.approx(fresh / 2.0, rel=0.05)  # duty is proportional to speed


def test_sigkill_leaves_nothing_that_keeps_the_car_moving(tmp_path: Path) -> None:
    """Scenario: driving; the daemon is killed with SIGKILL (no chance to brake). Outcome:
    nothing is written after the kill, so the VESC's own timeout expires the last command."""
    from drivers.emulated.vesc import MotorState

    async def scenario() -> float:
        async with Bench(tmp_path) as bench:
            await bench.wait_for(bench.driving, 5, "driving")
            bench.vesc.timeout_ms = 200  # as docs/car.md tells the user to set it in VESC Tool
            await bench.signal(signal.SIGKILL)
            await bench.exit_code()
            killed = time.monotonic()
            assert bench.vesc.motor_state() is MotorState.DRIVEN
            await asyncio.sleep(0.35)
            assert bench.vesc.motor_state() in (MotorState.TIMED_OUT_COAST,
                                                MotorState.TIMED_OUT_BRAKE)
            assert bench.vesc.last_timeout_reset_s is not None
            return killed - bench.vesc.last_timeout_reset_s

    since = run(scenario())
    print(f"last command reached the VESC {since * 1e3:.1f} ms before the kill was seen")
    assert since >= 0.0


def test_an_unhandled_error_brakes_first_then_exits_1(tmp_path: Path) -> None:
    """Scenario: the daemon (in-process here, so the test can plant the fault) is driving when
    a callback in its event loop raises. Outcome: a brake is written, then run() returns 1,
    which makes systemd restart the service."""
    from drivers.emulated.hokuyo import EmulatedHokuyo
    from drivers.emulated.ports import PtyPort
    from drivers.emulated.vesc import EmulatedVesc
    from racecar.car.daemon import Daemon
    from racecar.config import parse_config

    def boom() -> None:
        raise RuntimeError("planted fault")

    async def scenario() -> tuple[int, object, object]:
        vesc = EmulatedVesc()
        lidar_port = PtyPort(EmulatedHokuyo(source=walls(left_m=0.5, ahead_m=8.0)),
                             link_dir=str(tmp_path), name="hokuyo")
        vesc_port = PtyPort(vesc, link_dir=str(tmp_path), name="vesc")
        async with lidar_port, vesc_port:
            config = parse_config({"lidar": {"port": lidar_port.path},
                                   "vesc": {"port": vesc_port.path}})
            daemon = asyncio.get_running_loop().create_task(Daemon(config, None).run())
            start = time.monotonic()
            while not (vesc.last_motor_command and is_forward(vesc.last_motor_command[1])):
                assert time.monotonic() - start < 5 and not daemon.done()
                await asyncio.sleep(0.01)
            asyncio.get_running_loop().call_soon(boom)
            code = await asyncio.wait_for(daemon, 5)
            assert vesc.last_motor_command is not None
            return code, vesc.last_motor_command[1], vesc.last_servo

    code, last, servo = run(scenario())
    assert code == 1
    assert isinstance(last, SetCurrentBrake)


def test_a_config_with_a_removed_key_starts_the_car_with_one_warning(tmp_path: Path) -> None:
    """Scenario: the car's config still has `[daemon] rehearse_lead_s` (removed in 0.2.0) when
    the service starts. Outcome: the daemon arms and drives, and its log names the key once,
    as removed and ignored."""
    async def scenario() -> str:
        async with Bench(tmp_path, config={"drive": {"speed_mps": 1.0},
                                           "daemon": {"rehearse_lead_s": 0.003}}) as bench:
            await bench.wait_for(bench.driving, 20, "driving")
            await bench.signal(signal.SIGHUP)  # a reload reads the same file again
            await bench.wait_for(lambda: "config reloaded" in bench.log(), 20, "the reload")
            await bench.signal(signal.SIGTERM)
            assert await bench.exit_code() == 0
            return bench.log()

    log = run(scenario())
    named = [line for line in log.splitlines() if "daemon.rehearse_lead_s" in line]
    assert len(named) == 1 and "removed and ignored" in named[0], log
