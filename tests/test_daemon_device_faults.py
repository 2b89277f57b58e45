"""`racecar run` on the bench against devices that report faults of their own or talk garbage:
the lidar's II diagnosis reporting a fault, the VESC reporting a fault code, and the VESC
sending garbage instead of (or around) its replies.

Each test drives the real daemon (a subprocess) through real ptys, as tests/test_daemon.py does,
and judges only what the emulated VESC was told. Times are measured and printed (run with -s)
and bounded only generously, like tests/test_daemon.py's: the functional limit plus a
scheduling allowance for this shared machine. Every test ends with a SIGTERM (a clean exit 0)
and then decodes every byte the daemon wrote to the VESC with our codec: all of it must be valid
frames of known commands.
"""

from __future__ import annotations

import asyncio
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from bench import Bench, host_commands, is_forward, walls

from drivers.emulated.vesc import Fault
from drivers.types import Scan
from drivers.vesc import (
    Alive,
    FwVersionRequest,
    GetValuesRequest,
    SetCurrent,
    SetCurrentBrake,
    SetDuty,
    SetRpm,
    SetServoPos,
    encode,
)
from drivers.vesc_link import DEFAULT_FAULT_CLEAR_REPLIES, FaultCode, describe_fault
from racecar.car.supervisor import Health, Supervisor
from racecar.config import Config, DaemonConfig, LidarConfig

STALE_S = 3 * 0.025  # the default stale-scan time on a UST-10LX (3 periods at 40 Hz)
# As tests/test_daemon.py: the functional limit, then a keep-alive tick and a scheduling
# allowance for a loaded 2-core machine. For the lidar's II fault the functional limit is one
# status poll (the fault is seen at the next II) instead of the stale time.
BRAKE_BOUND_S = STALE_S + 0.5
II_BRAKE_BOUND_S = LidarConfig().status_poll_s + 0.5
KNOWN_COMMANDS = (FwVersionRequest, GetValuesRequest, SetDuty, SetCurrentBrake, SetServoPos,
                  SetRpm, SetCurrent, Alive)
ERPM_PER_MPS = Config().actuation.speed_to_erpm_gain


def run(coro):  # type: ignore[no-untyped-def]
    return asyncio.run(asyncio.wait_for(coro, 30))


def recording(bench: Bench) -> Bench:
    """Keep every byte the daemon writes to the VESC, from its first."""
    bench.vesc.received = bytearray()
    return bench


async def stop_and_check_every_frame(bench: Bench) -> list[object]:
    """SIGTERM (brake, centre, exit 0), then decode all the daemon wrote to the VESC."""
    await bench.signal(signal.SIGTERM)
    assert await bench.exit_code() == 0, bench.log()
    await asyncio.sleep(0.1)  # the emulator reads the last frames a moment later
    assert bench.vesc.received is not None
    commands = host_commands(bench.vesc.received, bench.vesc.firmware)
    assert commands and all(isinstance(c, KNOWN_COMMANDS) for c in commands)
    assert bench.vesc.malformed_frames == 0
    return commands  # type: ignore[return-value]


def polls_sent(bench: Bench) -> int:
    """GET_VALUES requests the daemon has written so far (`history` is bounded; this is not)."""
    assert bench.vesc.received is not None
    return bytes(bench.vesc.received).count(encode(GetValuesRequest(), bench.vesc.firmware))


def lines_between(bench: Bench, first: int, last: int, text: str) -> list[str]:
    return [line for line in bench.lines[first:last] if text in line]


def lines_with(bench: Bench, start: str, text: str = "") -> list[str]:
    return [line for line in bench.lines if line.startswith(start) and text in line]


# --- the lidar's own diagnosis ----------------------------------------------------------------


def test_lidar_reporting_a_fault_brakes_then_recovers(tmp_path: Path) -> None:
    """Scenario: driving at 1 m/s; the lidar's II STAT line starts reporting a fault while its
    scans stay perfect. Outcome: a brake within a status poll (bounded generously), the daemon
    keeps running and keeps re-checking the sensor without streaming from it, one log line per
    fault (not per re-check) names the status text, and the car drives again only after the
    sensor is healthy and healthy scans have returned."""

    async def scenario() -> tuple[float, float]:
        async with recording(Bench(tmp_path, config={"drive": {"speed_mps": 1.0}})) as bench:
            hokuyo = bench.hokuyo
            await bench.wait_for(bench.driving, 5, "driving")
            asked = len(hokuyo.requests)
            hokuyo.inject_sensor_fault("Laser malfunction.")
            braked = await bench.wait_for(bench.braking, 3, "brake after the II fault")
            await bench.wait_for(lambda: hokuyo.requests[asked:].count("II") >= 3, 5,
                                 "the faulted sensor re-checked")
            sent = hokuyo.counters.scans
            await asyncio.sleep(0.3)
            assert bench.braking(), "the car must stay braked while the sensor reports a fault"
            assert bench.proc is not None and bench.proc.returncode is None
            assert hokuyo.counters.scans == sent, "no stream from a faulted sensor"
            assert not any(r.startswith("MD") for r in hokuyo.requests[asked:])
            log = bench.log()
            assert "held: lidar: fault" in log and "Laser malfunction." in log, log
            # One line from the driver and one from the daemon for the fault, not one per check.
            assert len(lines_with(bench, "WARNING drivers.hokuyo", "reports a fault")) == 1, log
            assert len(lines_with(bench, "WARNING racecar: held: lidar: fault")) == 1, log
            scans_before = hokuyo.counters.scans
            hokuyo.clear_faults()
            resumed = await bench.wait_for(bench.driving, 5, "driving after the fault ended")
            # At least `healthy_scans_to_arm` (10) healthy scans came before driving again.
            assert hokuyo.counters.scans - scans_before >= 10, bench.log()
            await stop_and_check_every_frame(bench)
            return braked, resumed

    braked, resumed = run(scenario())
    print(f"lidar II fault: brake after {braked * 1e3:.0f} ms, driving again "
          f"{resumed * 1e3:.0f} ms after the sensor was healthy")
    assert braked < II_BRAKE_BOUND_S


def test_lidar_faulted_from_power_on_never_moves_the_car(tmp_path: Path) -> None:
    """Scenario: the sensor reports a fault from the start. Outcome: the daemon runs, never
    commands forward motion while the fault lasts, and drives once the sensor is healthy."""

    async def scenario() -> None:
        bench = recording(Bench(tmp_path, config={"drive": {"speed_mps": 1.0}}))
        bench.hokuyo.inject_sensor_fault("Motor malfunction.")
        async with bench:
            await bench.wait_for(lambda: bench.hokuyo.requests.count("II") >= 3, 5,
                                 "the faulted sensor re-checked")
            await asyncio.sleep(0.3)
            assert bench.proc is not None and bench.proc.returncode is None
            assert bench.hokuyo.counters.scans == 0
            assert not any(is_forward(c) for _, c in bench.vesc.history), bench.log()
            assert "Motor malfunction." in bench.log()
            bench.hokuyo.clear_faults()
            await bench.wait_for(bench.driving, 5, "driving once the sensor is healthy")
            await stop_and_check_every_frame(bench)

    run(scenario())


# --- the VESC reporting a fault code ----------------------------------------------------------


VESC_FAULTS = [FaultCode.FAULT_CODE_ABS_OVER_CURRENT, FaultCode.FAULT_CODE_UNDER_VOLTAGE,
               FaultCode.FAULT_CODE_OVER_TEMP_FET]


@pytest.mark.parametrize("code", VESC_FAULTS, ids=lambda c: c.name)
def test_vesc_fault_code_brakes_distrusts_its_telemetry_then_recovers(
        tmp_path: Path, code: FaultCode) -> None:
    """Scenario: driving straight at 1 m/s; the VESC's GET_VALUES starts reporting a fault code
    (the firmware has cut the motor and ignores commands for a while) with an ERPM of 5 m/s.
    Outcome: a brake within the stale time (bounded generously); the faulted telemetry is never
    taken as the measured speed (the status lines go on showing the last trusted one); a log
    line names the fault; the daemon keeps polling and keeps the brake fresh; it drives again
    once the VESC has been fault-free for a while and a run of healthy scans has arrived."""

    async def scenario() -> tuple[float, float]:
        config = {"drive": {"mode": "straight", "speed_mps": 1.0},
                  "daemon": {"status_period_s": 0.1}}
        bench = recording(Bench(tmp_path, source=walls(left_m=0.5, ahead_m=8.0), config=config))
        async with bench:
            vesc = bench.vesc
            await bench.wait_for(bench.driving, 5, "driving")
            first_line, polls = len(bench.lines), polls_sent(bench)
            faulted_at = time.monotonic()
            vesc.set_values(fault_code=int(code), erpm=5.0 * ERPM_PER_MPS)
            braked = await bench.wait_for(bench.braking, 2, f"brake after {code.name}")
            await asyncio.sleep(0.5)
            assert bench.braking(), "the car must stay braked while the VESC is in fault"
            assert bench.proc is not None and bench.proc.returncode is None
            brakes = [c for t, c in bench.motor_commands_since(faulted_at + braked)]
            assert len(brakes) >= 5 and all(isinstance(c, SetCurrentBrake) for c in brakes)
            assert polls_sent(bench) >= polls + 10  # it keeps asking
            last_line = len(bench.lines)
            log = bench.log()
            assert describe_fault(code) in log, log
            status = lines_between(bench, first_line, last_line, "status:")
            assert status, log
            assert not any("measured 5.00" in line for line in status), status
            vesc.set_values(fault_code=0, erpm=0.0)
            polls, scans_at_clear = polls_sent(bench), bench.hokuyo.counters.scans
            resumed = await bench.wait_for(bench.driving, 5, "driving after the fault cleared")
            assert polls_sent(bench) - polls >= DEFAULT_FAULT_CLEAR_REPLIES, bench.log()
            # ... and then a run of `healthy_scans_to_arm` (10) scans with the VESC up.
            assert bench.hokuyo.counters.scans - scans_at_clear >= 10, bench.log()
            assert "fault cleared" in bench.log()
            await stop_and_check_every_frame(bench)
            return braked, resumed

    braked, resumed = run(scenario())
    print(f"VESC {code.name}: brake after {braked * 1e3:.0f} ms, driving again "
          f"{resumed * 1e3:.0f} ms after the fault cleared")
    assert braked < BRAKE_BOUND_S


# --- the VESC sending garbage -----------------------------------------------------------------

# Driving straight at 2 m/s, capped at 1 m/s while telemetry cannot be trusted: the duty halves.
STRAIGHT_AT_2_MPS = {"drive": {"mode": "straight", "speed_mps": 2.0},
                     "daemon": {"stale_telemetry_speed_mps": 1.0}}


async def full_duty(bench: Bench) -> float:
    """Once the car drives, the duty it is given with trusted telemetry."""
    await bench.wait_for(bench.driving, 5, "driving")
    await asyncio.sleep(0.2)
    assert bench.vesc.last_duty is not None
    return bench.vesc.last_duty.value


@pytest.mark.parametrize("fault", [Fault.NOISE, Fault.BAD_CRC, Fault.TRUNCATED],
                         ids=lambda f: f.value)
def test_vesc_garbage_caps_the_speed_until_it_talks_sense(tmp_path: Path, fault: Fault) -> None:
    """Scenario: driving straight at 2 m/s; every GET_VALUES reply is replaced by random bytes,
    sent with a broken CRC, or cut in half. Outcome: no telemetry is trusted, so the speed is
    capped at `stale_telemetry_speed_mps` (1 m/s: the duty halves) and the car keeps driving
    under the cap; the daemon keeps polling and runs at full speed again once replies are
    valid; everything it wrote was a valid frame."""

    async def scenario() -> tuple[float, float, float, float]:
        bench = recording(Bench(tmp_path, source=walls(left_m=0.5, ahead_m=8.0),
                                config=STRAIGHT_AT_2_MPS))
        async with bench:
            vesc = bench.vesc
            fresh = await full_duty(bench)
            vesc.inject(fault)
            polls = polls_sent(bench)
            took = await bench.wait_for(lambda: vesc.last_duty.value < 0.75 * fresh, 3,
                                        f"capped duty under {fault.value}")
            await asyncio.sleep(0.3)
            await bench.wait_for(bench.driving, 3, "driving while capped")
            capped = vesc.last_duty.value
            assert polls_sent(bench) >= polls + 10  # it keeps asking
            assert bench.proc is not None and bench.proc.returncode is None
            vesc.clear_faults()
            await bench.wait_for(lambda: vesc.last_duty.value == pytest.approx(fresh), 3,
                                 "full duty again")
            await stop_and_check_every_frame(bench)
            return fresh, capped, vesc.last_duty.value, took

    fresh, capped, again, took = run(scenario())
    print(f"VESC {fault.value}: duty {fresh:.3f} -> capped {capped:.3f} after "
          f"{took * 1e3:.0f} ms -> back {again:.3f}")
    assert capped == pytest.approx(fresh / 2.0, rel=0.05)  # duty is proportional to speed


def test_vesc_garbage_around_good_replies_costs_nothing(tmp_path: Path) -> None:
    """Scenario: driving straight at 2 m/s; false frame starts and stray bytes come before every
    GET_VALUES reply, which itself is intact. Outcome: the replies are still read, so the car
    keeps its full speed throughout, and nothing it wrote was malformed."""

    async def scenario() -> None:
        bench = recording(Bench(tmp_path, source=walls(left_m=0.5, ahead_m=8.0),
                                config=STRAIGHT_AT_2_MPS))
        async with bench:
            vesc = bench.vesc
            fresh = await full_duty(bench)
            since = time.monotonic()
            vesc.inject(Fault.GARBAGE)

            def duties() -> list[float]:
                return [c.duty for t, c in vesc.commands(SetDuty) if t >= since]

            await bench.wait_for(lambda: len(duties()) >= 30, 5, "30 duty commands")
            # Full duty throughout; a VM stall longer than the telemetry timeout (0.1 s) would
            # make a reply late and cap a command or two legitimately, hence not "all".
            at_full = [d for d in duties() if d == pytest.approx(fresh)]
            assert len(at_full) >= 0.9 * len(duties()), duties()
            await stop_and_check_every_frame(bench)

    run(scenario())


# --- the supervisor's rule, alone -------------------------------------------------------------


def test_scans_while_the_vesc_is_in_fault_do_not_count_towards_arming() -> None:
    """The supervisor re-arms only after `healthy_scans_to_arm` healthy scans that arrived
    while both devices were up: a VESC back from a fault (or a reconnect) gets a fresh run."""
    cfg = DaemonConfig()
    sup = Supervisor(cfg, 0.025)
    beams = np.ones(1081, dtype=np.float32)
    angles = np.linspace(-2.36, 2.36, 1081)
    clock = iter(range(1, 1_000_000))

    def feed(count: int) -> None:
        for _ in range(count):
            t = next(clock) * 0.025
            sup.scan(Scan(beams, angles, np.zeros(1081, dtype=np.uint8), t, t), t)
            sup.verdict(t)

    sup.lidar(True, "streaming")
    sup.vesc(True, "ready")
    feed(cfg.healthy_scans_to_arm)
    assert sup.health is Health.ARMED
    sup.vesc(False, describe_fault(FaultCode.FAULT_CODE_ABS_OVER_CURRENT))
    sup.telemetry(False)
    assert sup.health is Health.HELD and "FAULT_CODE_ABS_OVER_CURRENT" in sup.reason
    assert sup.speed_limit_mps() == cfg.stale_telemetry_speed_mps
    feed(3 * cfg.healthy_scans_to_arm)  # perfect scans, but the VESC is in fault
    assert sup.health is Health.HELD
    sup.vesc(True, "fault cleared")
    sup.telemetry(True)
    feed(cfg.healthy_scans_to_arm - 1)
    assert sup.health is Health.HELD
    feed(1)
    assert sup.health is Health.ARMED and sup.speed_limit_mps() is None
