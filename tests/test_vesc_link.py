"""The VESC driver through real pyserial against the emulated VESC, on a pty and on loopback TCP.

Nothing is mocked on the driver side: `VescSession` / `VescLink` open the pty's path (or a
`socket://` URL) with serial_asyncio_fast exactly as they would open /dev/ttyACM0. Timeouts are
injected small; time bounds are generous and only check that things happen, not how fast.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import AsyncIterator, Callable, Coroutine
from typing import Any

import pytest

from drivers.emulated.ports import PtyPort, TcpPort
from drivers.emulated.vesc import GARBAGE, EmulatedVesc, Fault, MotorState
from drivers.errors import DeviceInitError, DeviceLostError, DeviceTimeoutError
from drivers.types import Telemetry
from drivers.vesc import (
    Alive,
    Command,
    FrameDecoder,
    GetValuesRequest,
    SetCurrent,
    SetCurrentBrake,
    SetDuty,
    SetRpm,
    SetServoPos,
    Values,
    encode,
    frame,
    parse_reply,
)
from drivers.vesc_link import FaultCode, LinkState, VescLink, VescSession, describe_fault

ANSWER_TIMEOUT_S = 0.3
TELEMETRY_TIMEOUT_S = 0.15


def run(coro: Coroutine[Any, Any, None]) -> None:
    asyncio.run(asyncio.wait_for(coro, 10.0))


async def until(condition: Callable[[], bool], timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.005)


class Recorder:
    """Collects a VescLink's callbacks with their arrival times."""

    def __init__(self) -> None:
        self.states: list[tuple[float, LinkState, str]] = []
        self.telemetry: list[Telemetry] = []

    def on_state(self, state: LinkState, reason: str) -> None:
        self.states.append((time.monotonic(), state, reason))

    def on_telemetry(self, telemetry: Telemetry) -> None:
        self.telemetry.append(telemetry)

    def last_state(self) -> LinkState | None:
        return self.states[-1][1] if self.states else None

    def link(self, url: str, **kwargs: Any) -> VescLink:
        options: dict[str, Any] = dict(telemetry_timeout_s=TELEMETRY_TIMEOUT_S, answer_timeout_s=ANSWER_TIMEOUT_S,
                                       backoff_initial_s=0.02, backoff_max_s=0.1)
        options.update(kwargs)
        return VescLink(url, on_state=self.on_state, on_telemetry=self.on_telemetry, **options)


@contextlib.asynccontextmanager
async def running(link: VescLink) -> AsyncIterator[VescLink]:
    task = asyncio.create_task(link.run())
    try:
        await until(lambda: link.state == LinkState.READY)
        yield link
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


# --- one-shot sessions ---------------------------------------------------------------------------


@pytest.mark.parametrize("firmware", [(5, 3), (6, 0), (3, 40), (2, 18)], ids=str)
def test_session_detects_firmware_and_reads_its_layout(firmware: tuple[int, int]) -> None:
    async def main() -> None:
        vesc = EmulatedVesc(firmware=firmware, hw_name="410")
        vesc.set_values(erpm=-4614.0, input_voltage_v=16.5, motor_current_a=3.25, tachometer=1234, fault_code=0)
        async with (
            PtyPort(vesc) as port,
            await VescSession.open(port.path, answer_timeout_s=ANSWER_TIMEOUT_S) as session,
        ):
            assert session.firmware.version == firmware
            assert session.firmware.hw_name == "410"
            before = time.monotonic()
            telemetry = await session.get_values()
            assert (telemetry.erpm, telemetry.input_voltage_v) == (-4614.0, 16.5)
            assert (telemetry.motor_current_a, telemetry.tachometer) == (3.25, 1234)
            assert before <= telemetry.host_time_s <= time.monotonic()
            # The servo id is 11 before 3.07 and 12 after: the emulator only sees the value
            # if the driver picked the right table for this firmware.
            session.send(SetServoPos(0.25))
            await until(lambda: vesc.last_servo is not None)
            assert vesc.last_servo is not None and vesc.last_servo.value == 0.25
            assert vesc.malformed_frames == 0
    run(main())


def test_session_commands_arrive_decoded() -> None:
    async def main() -> None:
        vesc = EmulatedVesc()
        sent: list[Command] = [SetDuty(0.1), SetCurrent(5.0), SetCurrentBrake(20.0), SetRpm(-4614),
                               SetServoPos(0.53), Alive()]
        async with (
            PtyPort(vesc) as port,
            await VescSession.open(port.path, answer_timeout_s=ANSWER_TIMEOUT_S) as session,
        ):
            for message in sent:
                session.send(message)
            await until(lambda: len(vesc.history) == 1 + len(sent))
        assert [command for _, command in vesc.history][1:] == sent
        assert vesc.last_duty is not None and vesc.last_duty.value == 0.1
        assert vesc.last_current is not None and vesc.last_current.value == 5.0
        assert vesc.last_brake_current is not None and vesc.last_brake_current.value == 20.0
        assert vesc.last_rpm is not None and vesc.last_rpm.value == -4614
        times = [t for t, _ in vesc.history]
        assert times == sorted(times)
        assert vesc.malformed_frames == 0 and vesc.skipped_bytes == 0
    run(main())


def test_session_errors_are_typed_and_name_the_port() -> None:
    async def main() -> None:
        async with PtyPort(asyncio.Protocol()) as mute:  # a port with nothing answering
            with pytest.raises(DeviceInitError, match="FW_VERSION") as init:
                await VescSession.open(mute.path, answer_timeout_s=0.1)
            assert mute.path in str(init.value)
        with pytest.raises(DeviceLostError, match="cannot open"):
            await VescSession.open("/nonexistent/vesc", answer_timeout_s=0.1)
        vesc = EmulatedVesc()
        async with PtyPort(vesc) as port:
            session = await VescSession.open(port.path, answer_timeout_s=0.1)
            vesc.inject(Fault.SILENT)
            with pytest.raises(DeviceTimeoutError, match="Values"):
                await session.get_values()
            await session.close()
            with pytest.raises(DeviceLostError):
                session.send(SetDuty(0.0))
    run(main())


# --- the supervised link -------------------------------------------------------------------------


def test_link_polls_at_the_configured_rate() -> None:
    async def main() -> None:
        vesc = EmulatedVesc(firmware=(3, 40))
        vesc.set_values(erpm=2000.0, input_voltage_v=12.6, fault_code=0)
        rec = Recorder()
        async with PtyPort(vesc) as port, running(rec.link(port.path, poll_rate_hz=40.0)) as link:
            assert link.firmware is not None and link.firmware.version == (3, 40)
            start, n0 = time.monotonic(), len(vesc.commands(GetValuesRequest))
            await asyncio.sleep(0.5)
            polls = len(vesc.commands(GetValuesRequest)) - n0
            elapsed = time.monotonic() - start
            assert 0.5 * 40 * elapsed <= polls <= 1.5 * 40 * elapsed + 2
            assert link.latest is not None and link.latest.erpm == 2000.0
            assert rec.telemetry[-1] == link.latest
            assert link.stats.replies >= polls - 2
            assert link.stats.crc_errors == link.stats.resyncs == 0
        assert [s for _, s, _ in rec.states][:2] == [LinkState.CONNECTING, LinkState.READY]
        assert vesc.malformed_frames == 0
    run(main())


def test_poll_at_moves_the_next_poll_and_the_beat_resumes_from_it() -> None:
    # Scenario: a 4 Hz beat (a poll every 0.25 s) and a 2 s timeout, so poll_at may leave up to
    # 1 s between polls. Action: move the next poll 0.7 s past the last one (later than the
    # beat), then ask for one 1.5 s past (beyond the gap). Outcome: the first goes out no
    # sooner than asked and the beat follows it; the second is ignored, the beat's poll comes.
    async def main() -> None:
        vesc = EmulatedVesc()
        rec = Recorder()
        async with PtyPort(vesc) as port, running(rec.link(port.path, poll_rate_hz=4.0,
                                                           telemetry_timeout_s=2.0)) as link:
            def polls() -> list[float]:
                return [t for t, _ in vesc.commands(GetValuesRequest)]

            await until(lambda: len(polls()) >= 1)
            n, last = len(polls()), polls()[-1]
            asked = last + 0.7
            link.poll_at(asked)
            await until(lambda: len(polls()) > n, timeout_s=3.0)
            assert polls()[n] >= asked  # not early; a stall can only make it later
            # The beat resumes from the moved poll: the next comes without any call (if it did
            # not, none would come at all).
            await until(lambda: len(polls()) > n + 1, timeout_s=3.0)
            n, last = len(polls()), polls()[-1]
            link.poll_at(last + 1.5)  # beyond the 1 s gap: ignored
            # The beat's poll 0.25 s on comes long before the ignored 1.5 s one would have.
            await until(lambda: len(polls()) > n, timeout_s=1.2)
            assert link.state == LinkState.READY
    run(main())


def test_link_reports_stale_then_resumed() -> None:
    async def main() -> None:
        vesc = EmulatedVesc()
        rec = Recorder()
        async with PtyPort(vesc) as port, running(rec.link(port.path)) as link:
            # Telemetry flowing first: a stalled VM may not have had a reply in yet.
            await until(lambda: bool(rec.telemetry))
            vesc.inject(Fault.SILENT)
            silenced = time.monotonic()
            await until(lambda: link.state == LinkState.STALE)
            stale_at = rec.states[-1][0]
            assert stale_at - rec.telemetry[-1].host_time_s >= TELEMETRY_TIMEOUT_S * 0.9
            assert stale_at - silenced <= TELEMETRY_TIMEOUT_S + 0.5
            assert link.stats.poll_timeouts > 0
            vesc.clear_faults()
            await until(lambda: link.state == LinkState.READY)
            assert rec.states[-1][2] == "telemetry resumed"
    run(main())


def test_link_unplug_is_lost_at_once_and_replug_resumes(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG, logger="drivers.vesc_link")

    async def main() -> None:
        vesc = EmulatedVesc()
        rec = Recorder()
        async with PtyPort(vesc) as port, running(rec.link(port.path, telemetry_timeout_s=2.0)) as link:
            unplugged = time.monotonic()
            port.unplug()
            await until(lambda: LinkState.LOST in [s for _, s, _ in rec.states])
            lost_at = next(t for t, s, _ in rec.states if s == LinkState.LOST)
            assert lost_at - unplugged < 1.0  # long before the 2 s telemetry timeout
            with pytest.raises(DeviceLostError):
                link.send(SetDuty(0.1))
            await asyncio.sleep(0.2)  # a few failed attempts while the cable is out
            replies = link.stats.replies
            port.plug()
            await until(lambda: link.state == LinkState.READY)
            await until(lambda: link.stats.replies > replies + 3)
            assert link.stats.connects == 2
            link.send(SetDuty(0.1))
            await until(lambda: vesc.last_duty is not None)
        states = [s for _, s, _ in rec.states]
        assert states == [LinkState.CONNECTING, LinkState.READY, LinkState.LOST, LinkState.CONNECTING, LinkState.READY]
        assert vesc.connections == 2 and vesc.malformed_frames == 0
    run(main())
    # One WARNING for the outage's first failed attempt, the repeats at DEBUG.
    failed = [r for r in caplog.records if "cannot open" in r.getMessage()]
    assert [r.levelno for r in failed][:1] == [logging.WARNING]
    assert len(failed) >= 2 and all(r.levelno == logging.DEBUG for r in failed[1:])


@pytest.mark.parametrize("fault", [Fault.BAD_CRC, Fault.GARBAGE, Fault.TRUNCATED, Fault.NOISE],
                         ids=lambda f: f.value)
def test_link_counts_corrupt_replies_and_recovers(fault: Fault) -> None:
    async def main() -> None:
        vesc = EmulatedVesc()
        rec = Recorder()
        async with PtyPort(vesc) as port, running(rec.link(port.path, telemetry_timeout_s=1.0)) as link:
            await until(lambda: link.stats.replies >= 3)
            polls = len(vesc.commands(GetValuesRequest))
            vesc.set_values(erpm=777.0, tachometer=3)
            vesc.inject(fault, replies=3)
            await until(lambda: len(vesc.commands(GetValuesRequest)) >= polls + 4)
            replies = link.stats.replies
            await until(lambda: link.stats.replies >= replies + 2)
            stats = link.stats
            if fault is Fault.GARBAGE:
                # Garbage in front of a good reply costs nothing but the skipped bytes.
                assert stats.skipped_bytes == 3 * len(GARBAGE) and stats.resyncs == 3
            elif fault is Fault.NOISE:
                assert stats.skipped_bytes > 0 and stats.resyncs >= 1
            else:
                assert stats.crc_errors >= (3 if fault is Fault.BAD_CRC else 0)
                assert stats.crc_errors + stats.framing_errors >= 1 and stats.resyncs >= 1
            assert link.latest is not None and (link.latest.erpm, link.latest.tachometer) == (777.0, 3)
            assert link.state == LinkState.READY
            assert vesc.malformed_frames == 0
    run(main())


def test_fault_names_follow_the_firmware() -> None:
    assert describe_fault(4) == "FAULT_CODE_ABS_OVER_CURRENT (4)"
    assert describe_fault(2) == "FAULT_CODE_UNDER_VOLTAGE (2)"
    assert describe_fault(200) == "unknown fault code 200"
    assert FaultCode.FAULT_CODE_OVER_TEMP_FET == 5 and FaultCode.FAULT_CODE_LV_OUTPUT_FAULT == 29


@pytest.mark.parametrize("code", [FaultCode.FAULT_CODE_ABS_OVER_CURRENT, FaultCode.FAULT_CODE_UNDER_VOLTAGE,
                                  FaultCode.FAULT_CODE_OVER_TEMP_FET, 77], ids=str)
def test_a_fault_code_is_reported_and_its_telemetry_withheld(
        code: int, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG, logger="drivers.vesc_link")

    async def main() -> None:
        vesc = EmulatedVesc()
        rec = Recorder()
        async with PtyPort(vesc) as port, running(rec.link(port.path, fault_clear_replies=4)) as link:
            await until(lambda: len(rec.telemetry) >= 3)
            vesc.set_values(erpm=23070.0, fault_code=int(code))  # 5 m/s: a speed not to believe
            await until(lambda: link.state == LinkState.FAULT)
            assert describe_fault(code) in link.reason and link.fault_code == code
            passed_on = len(rec.telemetry)
            await until(lambda: link.stats.fault_replies >= 5)
            assert link.latest is not None and link.latest.fault_code == code  # kept for diagnosis
            assert len(rec.telemetry) == passed_on  # ... but never passed on
            assert all(t.fault_code == 0 and t.erpm != 23070.0 for t in rec.telemetry)
            link.send(SetCurrentBrake(10.0))  # the link still writes: a brake gets through
            await until(lambda: vesc.last_brake_current is not None)
            vesc.set_values(erpm=0.0, fault_code=0)
            await until(lambda: link.state == LinkState.READY)
            assert "fault cleared" in link.reason
            await until(lambda: len(rec.telemetry) > passed_on)
            assert rec.telemetry[passed_on].fault_code == 0
            states = [s for _, s, _ in rec.states]
            assert states[-2:] == [LinkState.FAULT, LinkState.READY]
            assert vesc.malformed_frames == 0
    run(main())
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING and "fault" in r.getMessage()]
    assert len(warnings) == 1 and describe_fault(code) in warnings[0].getMessage()


def test_a_flapping_fault_is_logged_rate_limited(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG, logger="drivers.vesc_link")

    async def main() -> None:
        vesc = EmulatedVesc()
        rec = Recorder()
        async with PtyPort(vesc) as port, running(rec.link(port.path, fault_clear_replies=2)) as link:
            for _ in range(4):
                vesc.set_values(fault_code=int(FaultCode.FAULT_CODE_UNDER_VOLTAGE))
                await until(lambda: link.state == LinkState.FAULT)
                vesc.set_values(fault_code=0)
                await until(lambda: link.state == LinkState.READY)
        states = [s for _, s, _ in rec.states]
        assert states.count(LinkState.FAULT) == 4  # every fault is told to on_state ...
    run(main())
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING and "fault" in r.getMessage()]
    assert len(warnings) == 1  # ... but the journal gets one WARNING


def test_link_over_loopback_tcp() -> None:
    async def main() -> None:
        vesc = EmulatedVesc(firmware=(3, 40))
        rec = Recorder()
        async with TcpPort(vesc) as port, running(rec.link(port.url)) as link:
            assert link.firmware is not None and link.firmware.version == (3, 40)
            await until(lambda: len(rec.telemetry) >= 3)
            link.send(SetRpm(4614))
            await until(lambda: vesc.last_rpm is not None)
            assert vesc.last_rpm is not None and vesc.last_rpm.value == 4614
            port.drop_client()
            await until(lambda: LinkState.LOST in [s for _, s, _ in rec.states])
            await until(lambda: link.state == LinkState.READY and link.stats.connects == 2)
        assert vesc.malformed_frames == 0
    run(main())


def test_link_rejects_bad_settings() -> None:
    with pytest.raises(ValueError, match="poll_rate_hz"):
        VescLink("/dev/null", poll_rate_hz=0)
    with pytest.raises(ValueError, match="fault_clear_replies"):
        VescLink("/dev/null", fault_clear_replies=0)
    with pytest.raises(ValueError, match="backoff_max_s"):
        VescLink("/dev/null", backoff_initial_s=1.0, backoff_max_s=0.5)


# --- the emulator on its own ---------------------------------------------------------------------


class _Capture(asyncio.Transport):
    """An in-memory transport that keeps what the emulator writes."""

    def __init__(self) -> None:
        super().__init__()
        self.data = bytearray()

    def write(self, data: bytes | bytearray | memoryview) -> None:
        self.data += data

    def is_closing(self) -> bool:
        return False


def _emulator(**kwargs: Any) -> tuple[EmulatedVesc, _Capture]:
    vesc = EmulatedVesc(**kwargs)
    capture = _Capture()
    vesc.connection_made(capture)
    return vesc, capture


def test_emulator_models_the_command_timeout() -> None:
    vesc, _ = _emulator(timeout_ms=1000)
    assert vesc.motor_state() == MotorState.IDLE
    vesc.data_received(encode(SetDuty(0.2), vesc.firmware))
    t = vesc.last_duty.time_s if vesc.last_duty else 0.0
    assert vesc.motor_state(t + 0.999) == MotorState.DRIVEN
    assert vesc.motor_state(t + 1.001) == MotorState.TIMED_OUT_COAST
    vesc.data_received(encode(SetServoPos(0.5), vesc.firmware))  # does not reset the timeout
    assert vesc.is_timed_out(t + 1.001)
    vesc.data_received(encode(Alive(), vesc.firmware))  # does
    assert vesc.last_timeout_reset_s is not None and vesc.last_timeout_reset_s > t
    assert not vesc.is_timed_out(vesc.last_timeout_reset_s + 0.5)
    braking, _ = _emulator(timeout_ms=50, timeout_brake_current_a=5.0)
    braking.data_received(encode(SetRpm(3000), braking.firmware))
    assert braking.motor_state(time.monotonic() + 0.06) == MotorState.TIMED_OUT_BRAKE
    disabled, _ = _emulator(timeout_ms=0)
    disabled.data_received(encode(SetDuty(0.2), disabled.firmware))
    assert disabled.motor_state(time.monotonic() + 100.0) == MotorState.DRIVEN


def _replies(vesc: EmulatedVesc, capture: _Capture) -> tuple[list[Values], FrameDecoder]:
    decoder = FrameDecoder()
    values = [parse_reply(p, vesc.firmware) for p in decoder.feed(bytes(capture.data))]
    capture.data.clear()
    return [v for v in values if isinstance(v, Values)], decoder


def test_emulator_reports_the_timeout_in_the_status_byte() -> None:
    vesc, capture = _emulator(timeout_ms=1)
    vesc.data_received(encode(SetDuty(0.2), vesc.firmware))
    time.sleep(0.005)
    vesc.data_received(encode(GetValuesRequest(), vesc.firmware))
    (values,), _ = _replies(vesc, capture)
    assert values.status is not None and values.status & 1


def test_emulator_faults_on_the_wire() -> None:
    vesc, capture = _emulator()
    request = encode(GetValuesRequest(), vesc.firmware)
    good = encode(vesc.values, vesc.firmware)
    vesc.inject(Fault.SILENT, replies=1)
    vesc.data_received(request)
    assert capture.data == b""
    cases = ((Fault.BAD_CRC, None), (Fault.TRUNCATED, good[: len(good) // 2]), (Fault.GARBAGE, GARBAGE + good))
    for fault, expected in cases:
        vesc.inject(fault, replies=1)
        vesc.data_received(request)
        if expected is None:
            assert capture.data[:-3] == good[:-3] and capture.data[-3:-1] != good[-3:-1]
        else:
            assert capture.data == expected
        capture.data.clear()
    vesc.inject(Fault.NOISE, replies=1)
    vesc.data_received(request)
    assert len(capture.data) == len(good) and capture.data != good
    capture.data.clear()
    vesc.data_received(request)  # every fault was for one reply only
    assert capture.data == good


def test_emulator_keeps_what_the_host_sent_when_asked() -> None:
    vesc, _ = _emulator()
    first = encode(SetDuty(0.1), vesc.firmware)
    vesc.data_received(first)
    assert vesc.received is None
    vesc.received = bytearray()
    second = encode(SetServoPos(0.5), vesc.firmware)
    vesc.data_received(second[:3])
    vesc.data_received(second[3:])
    assert vesc.received == second


def test_emulator_counts_malformed_frames() -> None:
    vesc, _ = _emulator()
    bad_crc = bytearray(encode(SetDuty(0.1), vesc.firmware))
    bad_crc[-2] ^= 1
    bad_length = b"\x02\x00" + bytes(10)
    bad_argument = frame(b"\x0c\x03\xe9")  # servo 1.001: a valid frame, an argument out of range
    for bad in (bytes(bad_crc), bad_length, bad_argument):
        fresh, _ = _emulator()
        fresh.data_received(bad)
        assert fresh.malformed_frames > 0, bad.hex(" ")
    before = vesc.malformed_frames, vesc.skipped_bytes
    vesc.data_received(b"\xaa\xbb" + encode(SetDuty(0.2), vesc.firmware))
    assert (vesc.malformed_frames, vesc.skipped_bytes) == (before[0], before[1] + 2)
    assert vesc.last_servo is None
    assert vesc.last_duty is not None and vesc.last_duty.value == 0.2
