"""The Hokuyo driver through real pyserial against the emulated Hokuyo, on a pseudo-terminal
(PtyPort) and on loopback TCP (TcpPort, socket://). Timeouts are shrunk through constructor
arguments; time bounds are functional ("told within the stall timeout + 0.5 s")."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import AsyncIterator, Callable, Coroutine
from typing import Any

import numpy as np
import pytest
import serial

from drivers.emulated.hokuyo import HEALTHY_STAT, EmulatedHokuyo, static_room
from drivers.emulated.ports import PtyPort, TcpPort
from drivers.errors import DeviceInitError, DeviceTimeoutError, StatusError
from drivers.hokuyo import (
    Hokuyo,
    HokuyoSession,
    LinkState,
    SensorFaultError,
    StreamSettings,
    status_is_healthy,
)
from drivers.hokuyo_models import MODELS, detection_range
from drivers.scip import (
    BadReply,
    Event,
    InfoReply,
    NeedData,
    Reply,
    ScanBlock,
    ScipParser,
    decode_number,
)
from drivers.types import Beam, Scan

TRANSPORTS = ["pty", "tcp"]
SLACK_S = 0.5  # generous scheduling slack for "at once"


def run(coro: Coroutine[Any, Any, None], timeout_s: float = 10.0) -> None:
    async def bounded() -> None:
        async with asyncio.timeout(timeout_s):
            await coro
    asyncio.run(bounded())


class Served:
    """An emulated device on a pty or on TCP, with the cable-pull of each."""

    def __init__(self, device: EmulatedHokuyo, kind: str) -> None:
        self.kind = kind
        self.pty = PtyPort(device) if kind == "pty" else None
        self.tcp = TcpPort(device) if kind == "tcp" else None
        self.url = ""

    def unplug(self) -> None:
        if self.pty is not None:
            self.pty.unplug()
        else:
            assert self.tcp is not None
            self.tcp.drop_client()

    def replug(self) -> None:
        if self.pty is not None:  # a TCP sensor keeps listening: nothing to do
            self.pty.plug()


@contextlib.asynccontextmanager
async def served(device: EmulatedHokuyo, kind: str) -> AsyncIterator[Served]:
    port = Served(device, kind)
    if port.pty is not None:
        port.url = port.pty.plug()
        try:
            yield port
        finally:
            port.pty.close()
    else:
        assert port.tcp is not None
        port.url = await port.tcp.start()
        try:
            yield port
        finally:
            await port.tcp.close()


class Recorder:
    """Collects what the supervised driver reports, and lets a test wait for it."""

    def __init__(self) -> None:
        self.scans: list[Scan] = []
        self.states: list[tuple[float, LinkState, str]] = []
        self._changed = asyncio.Event()

    def on_scan(self, scan: Scan) -> None:
        self.scans.append(scan)
        self._changed.set()

    def on_state(self, state: LinkState, reason: str) -> None:
        self.states.append((time.monotonic(), state, reason))
        self._changed.set()

    async def until(self, condition: Callable[[], bool], timeout_s: float = 3.0) -> None:
        async with asyncio.timeout(timeout_s):
            while not condition():
                self._changed.clear()
                await self._changed.wait()

    def last_state(self) -> LinkState | None:
        return self.states[-1][1] if self.states else None

    async def scans_after(self, count: int) -> None:
        target = len(self.scans) + count
        await self.until(lambda: len(self.scans) >= target)


async def eventually(condition: Callable[[], bool], timeout_s: float = 2.0) -> None:
    """Poll `condition` (for what the device has seen, which signals nothing)."""
    async with asyncio.timeout(timeout_s):
        while not condition():
            await asyncio.sleep(0.01)


@contextlib.asynccontextmanager
async def supervised(url: str, rec: Recorder, stall_timeout_s: float | None = 1.0,
                     **kwargs: Any) -> AsyncIterator[Hokuyo]:
    """Run a Hokuyo until the block ends. The stall timeout is 1 s unless a test asks for
    another (None: the driver's default of 3 scan periods), so that a busy test machine
    cannot fake a stall while several frames in a row are spoilt on purpose."""
    options: dict[str, Any] = dict(answer_timeout_s=0.5, backoff_initial_s=0.05, backoff_max_s=0.2)
    options.update(kwargs)
    lidar = Hokuyo(url, on_scan=rec.on_scan, on_state=rec.on_state,
                   stall_timeout_s=stall_timeout_s, **options)
    task = asyncio.create_task(lidar.run())
    try:
        await rec.until(lambda: rec.last_state() is LinkState.STREAMING)
        yield lidar
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


def expected_mm(model: str) -> np.ndarray:
    return np.rint(static_room(model)(0.0) * 1000.0)


# --- start-up and streaming ------------------------------------------------------------------


@pytest.mark.parametrize("kind", TRANSPORTS)
@pytest.mark.parametrize("model", ["UST-10LX", "UTM-30LX"])
def test_session_start_up_values_and_scans(kind: str, model: str) -> None:
    async def main() -> None:
        device = EmulatedHokuyo(model)
        async with served(device, kind) as port:
            async with await HokuyoSession.open(port.url, answer_timeout_s=0.5) as session:
                assert session.params == MODELS[model]
                assert session.version["PROD"] == model
                assert session.version["PROT"] == "SCIP 2.0"
                first = await session.next_scan()
                start = time.monotonic()
                stamps = [first.sensor_time_s]
                for _ in range(20):
                    scan = await session.next_scan()
                    stamps.append(scan.sensor_time_s)
                elapsed = time.monotonic() - start
                assert (await session.sensor_info())["LASR"] == "ON"
            await eventually(lambda: len(device.requests) == 7)  # the closing QT is in flight
            assert device.requests == ["QT", "VV", "PP", "II", "MD0000108001000", "II", "QT"]
        period = MODELS[model].scan_period_s
        assert 20 * period - SLACK_S < elapsed < 20 * period + SLACK_S
        assert scan.seq == first.seq + 20
        # Sensor times step by whole periods: one, or more if a busy loop made the emulator
        # skip a rotation (as a real sensor keeps turning).
        steps = np.diff(stamps) / period
        np.testing.assert_allclose(steps, np.round(steps), atol=0.1)
        assert np.median(steps) == pytest.approx(1.0, abs=0.1) and steps.min() > 0.9
        assert scan.ranges_m.dtype == np.float32 and scan.ranges_m.size == 1081
        np.testing.assert_allclose(scan.ranges_m * 1000.0, expected_mm(model), atol=0.01)
        assert scan.valid.all()
        assert np.degrees(scan.angles_rad[[0, 540, 1080]]).tolist() == pytest.approx(
            [-135.0, 0.0, 135.0])
        assert scan.angles_rad is first.angles_rad
    run(main())


def test_a_late_loop_makes_the_emulator_skip_rotations_and_count_them() -> None:
    """Scenario: streaming; the event loop is blocked for 0.2 s (a loaded host). Outcome: the
    emulator sends one scan when the loop comes back, not the eight it missed in a bunch; its
    sensor time jumps by the rotations skipped, and `counters.skipped_rotations` says how many."""

    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        period = MODELS["UST-10LX"].scan_period_s
        async with served(device, "pty") as port:
            async with await HokuyoSession.open(port.url, answer_timeout_s=0.5) as session:
                before = await session.next_scan()
                skipped_before = device.counters.skipped_rotations
                time.sleep(0.2)  # blocks the emulator's loop as well as the driver's
                after = await session.next_scan()
                skipped_after = device.counters.skipped_rotations
                following = await session.next_scan()
                skipped_then = device.counters.skipped_rotations - skipped_after

        def rotations(a: Scan, b: Scan) -> int:
            return round((b.sensor_time_s - a.sensor_time_s) / period)

        skipped = skipped_after - skipped_before
        assert skipped >= 0.2 / period - 1  # at least the blocked time's
        # The sensor time moves on by the rotations skipped and the one sent (this machine's
        # own stalls may add skips: they are counted too).
        assert rotations(before, after) == skipped + 1
        assert rotations(after, following) == skipped_then + 1

    run(main())


def test_emulators_on_a_phase_grid_send_half_a_period_apart() -> None:
    """Scenario: two emulated UST-10LX, their scans on the loop's grid at phases 0 and half a
    period (as `benchmarks/e2e_latency.py --together` runs them), each streaming to its own
    session. Outcome: every rotation of each is due on its own phase, so the two never send
    at once, however the sessions' start-ups fell."""
    async def main() -> None:
        period = MODELS["UST-10LX"].scan_period_s
        devices = [EmulatedHokuyo("UST-10LX", phase_s=0.0),
                   EmulatedHokuyo("UST-10LX", phase_s=0.5 * period)]
        async with served(devices[0], "pty") as a, served(devices[1], "pty") as b:
            async with await HokuyoSession.open(a.url, answer_timeout_s=0.5) as first:
                await asyncio.sleep(0.013)  # a start-up off the grid
                async with await HokuyoSession.open(b.url, answer_timeout_s=0.5) as second:
                    for _ in range(3):
                        await first.next_scan()
                        await second.next_scan()
                    for device, phase in zip(devices, (0.0, 0.5 * period)):
                        due = device.next_scan_due_s
                        assert due is not None
                        rotations = (due - phase) / period
                        assert abs(rotations - round(rotations)) < 1e-6, (due, phase)

    run(main())


@pytest.mark.parametrize("kind", TRANSPORTS)
def test_urg04lx_is_switched_from_scip11(kind: str) -> None:
    async def main() -> None:
        device = EmulatedHokuyo("URG-04LX")
        async with served(device, kind) as port:
            settings = StreamSettings(cluster=2, start_step=300, end_step=468)
            async with await HokuyoSession.open(port.url, settings=settings) as session:
                assert session.params == MODELS["URG-04LX"]
                scan = await session.next_scan()
            assert device.requests[:7] == ["QT", "SCIP2.0", "QT", "VV", "PP", "II",
                                           "MD0300046802000"]
        assert scan.ranges_m.size == 85  # ceil(169 / 2)
        mm = np.rint(static_room("URG-04LX")(0.0) * 1000.0)[300 - 44:469 - 44]
        np.testing.assert_allclose(scan.ranges_m * 1000.0,
                                   np.minimum.reduceat(mm, np.arange(0, 169, 2)), atol=0.01)
    run(main())


def test_stream_left_running_is_stopped_cleanly() -> None:
    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        async with served(device, "pty") as port:
            # A previous program started a stream and died without QT.
            raw = serial.serial_for_url(port.url, timeout=0)
            raw.write(b"MD0000108001000\n")
            raw.close()
            await asyncio.sleep(0.3)  # scans pile up unread in the pty
            async with await HokuyoSession.open(port.url, answer_timeout_s=0.5) as session:
                scan = await session.next_scan()
                assert session.counters.scans == 1
            await eventually(lambda: len(device.requests) == 7)
            assert device.requests == ["MD0000108001000", "QT", "VV", "PP", "II",
                                       "MD0000108001000", "QT"]
        assert scan.valid.all()
    run(main())


def test_time_adjust_mode_left_on_is_left() -> None:
    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        async with served(device, "pty") as port:
            raw = serial.serial_for_url(port.url, timeout=0)
            raw.write(b"TM0\n")  # and exit without TM2
            raw.close()
            await asyncio.sleep(0.05)
            async with await HokuyoSession.open(port.url) as session:
                await session.next_scan()
            assert device.requests[1:5] == ["QT", "TM2", "QT", "VV"]
    run(main())


def test_start_up_errors_name_what_went_wrong() -> None:
    async def main() -> None:
        with pytest.raises(DeviceInitError, match="/nonexistent/lidar"):
            await HokuyoSession.open("/nonexistent/lidar")
        async with served(asyncio.Protocol(), "pty") as port:  # type: ignore[arg-type]
            with pytest.raises(DeviceTimeoutError, match="'QT'"):
                await HokuyoSession.open(port.url, answer_timeout_s=0.2)
    run(main())


# --- faults ----------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", TRANSPORTS)
def test_garbage_mid_stream_costs_no_intact_scan(kind: str) -> None:
    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX", seed=3)
        rec = Recorder()
        async with served(device, kind) as port, supervised(port.url, rec) as lidar:
            await rec.scans_after(3)
            for size in (1, 17, 200, 1000, 5000):
                device.send_garbage(size)
                await rec.scans_after(2)
            device.stall()
            await asyncio.sleep(0.15)  # let the last frames in flight arrive
            sent_while_up = device.counters.scans
            assert rec.last_state() is LinkState.STREAMING
            assert len(rec.scans) == sent_while_up
            assert lidar.counters.scans == sent_while_up
            assert [s.seq for s in rec.scans] == list(range(sent_while_up))
            assert lidar.counters.framing_errors + lidar.counters.checksum_errors > 0
    run(main())


@pytest.mark.parametrize("kind", TRANSPORTS)
def test_stall_is_reported_within_the_stall_timeout(kind: str) -> None:
    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        rec = Recorder()
        async with served(device, kind) as port, \
                supervised(port.url, rec, stall_timeout_s=0.2) as lidar:
            await rec.scans_after(3)
            device.stall()
            stalled_at = time.monotonic()
            await rec.until(lambda: rec.last_state() is LinkState.LOST)
            told_at, _, reason = rec.states[-1]
            assert told_at - stalled_at < 0.2 + SLACK_S
            assert "no scan" in reason
            device.resume()
            await rec.until(lambda: rec.last_state() is LinkState.STREAMING)
            await rec.scans_after(3)
            assert lidar.counters.timeouts == 1 and lidar.counters.reopens == 1
    run(main())


def test_default_stall_timeout_is_three_periods_and_names_the_status() -> None:
    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        rec = Recorder()
        async with served(device, "pty") as port, \
                supervised(port.url, rec, stall_timeout_s=None):
            await rec.scans_after(2)
            device.inject_status("01", count=1000)  # laser malfunction, scan after scan
            failed_at = time.monotonic()
            await rec.until(lambda: rec.last_state() is LinkState.LOST)
            told_at, _, reason = rec.states[-1]
        assert told_at - failed_at < 3 * MODELS["UST-10LX"].scan_period_s + SLACK_S
        assert "'01'" in reason
    run(main())


@pytest.mark.parametrize("kind", TRANSPORTS)
def test_unplug_is_reported_at_once_and_replug_resumes(kind: str) -> None:
    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        rec = Recorder()
        async with served(device, kind) as port, supervised(port.url, rec) as lidar:
            await rec.scans_after(3)
            pulled_at = time.monotonic()
            port.unplug()
            await rec.until(lambda: rec.last_state() is LinkState.LOST)
            assert rec.states[-1][0] - pulled_at < SLACK_S
            assert "port closed" in rec.states[-1][2]
            await asyncio.sleep(0.3)  # a few failed reopens while unplugged (pty)
            port.replug()
            await rec.until(lambda: rec.last_state() is LinkState.STREAMING)
            before = len(rec.scans)
            await rec.scans_after(3)
            assert rec.scans[before].seq == before  # numbering carries on across reconnects
            assert lidar.counters.reopens >= 1
    run(main())


def test_cancel_sends_qt_and_closes() -> None:
    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        rec = Recorder()
        async with served(device, "pty") as port:
            async with supervised(port.url, rec):
                await rec.scans_after(2)
            # The QT was written before the port closed; the device reads it a moment later.
            await eventually(lambda: device.requests[-1] == "QT")
            scans = device.counters.scans
            await asyncio.sleep(0.1)
            assert device.counters.scans == scans  # the stream has stopped
    run(main())


@pytest.mark.parametrize("kind", TRANSPORTS)
def test_bad_frames_are_counted_and_the_stream_goes_on(kind: str) -> None:
    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        rec = Recorder()
        async with served(device, kind) as port, supervised(port.url, rec) as lidar:
            await rec.scans_after(2)
            device.bad_checksums(3)
            await rec.scans_after(5)
            assert lidar.counters.checksum_errors == 3
            device.corrupt_frames(2)
            await rec.scans_after(4)
            assert lidar.counters.checksum_errors == 5
            device.truncate_frames(1)
            await rec.scans_after(4)
            device.inject_status("0M", count=2)  # unstable: skipped, not fatal
            await rec.scans_after(4)
            device.stall()
            await asyncio.sleep(0.15)  # let the frames in flight arrive
            counters = lidar.counters
            assert counters.status_errors == 2 and counters.resyncs == 1
            assert device.counters.bad_checksums == 3 and device.counters.corrupted == 2
            assert device.counters.truncated == 1 and device.counters.status_frames == 2
            assert rec.last_state() is LinkState.STREAMING
            assert len(rec.scans) == device.counters.scans - 6
    run(main())


def test_checksums_bad_for_a_while_then_good_again() -> None:
    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        rec = Recorder()
        async with served(device, "pty") as port, \
                supervised(port.url, rec, stall_timeout_s=1.0) as lidar:
            await rec.scans_after(2)
            device.bad_checksums(duration_s=0.2)
            await asyncio.sleep(0.2)
            await rec.scans_after(3)
            assert lidar.counters.checksum_errors == device.counters.bad_checksums >= 4
    run(main())


async def settle(session: HokuyoSession) -> None:
    """Skip the scans encoded before a fault was armed: one kept as the newest, one in flight."""
    for _ in range(2):
        await session.next_scan()


def test_timer_wrap_frozen_timestamp_dropped_points_and_health() -> None:
    async def main() -> None:
        # The timer starts 1.5 s before its wrap at the first connection: the session's start-up
        # (a fraction of that, even on a stalled host) leaves scans from both sides of it.
        wrap_s = (1 << 24) / 1000.0
        device = EmulatedHokuyo("UST-10LX", timer_start_ms=(1 << 24) - 1500, seed=1)
        async with served(device, "pty") as port, await HokuyoSession.open(port.url) as session:
            times = [(await session.next_scan()).sensor_time_s]
            while times[-1] <= wrap_s + 0.1:  # read on until the wrap is well behind
                times.append((await session.next_scan()).sensor_time_s)
            assert times[0] < wrap_s and np.all(np.diff(times) > 0)
            device.freeze_timestamp()
            await settle(session)
            frozen = {(await session.next_scan()).sensor_time_s for _ in range(3)}
            device.freeze_timestamp(False)
            assert len(frozen) == 1
            await settle(session)  # a scan already on its way still carries the frozen time
            assert (await session.next_scan()).sensor_time_s > max(frozen)
            device.drop_points(0.3)
            await settle(session)
            assert (await session.next_scan()).valid_fraction == pytest.approx(0.7, abs=0.06)
            device.set_health("Laser malfunction.")
            assert (await session.sensor_info())["STAT"] == "Laser malfunction."
    run(main())


# --- what each beam says, on the wire ---------------------------------------------------------

# A source's values and the class each must arrive as: a range, REP 117's +inf, -inf and NaN,
# a distance beyond DMAX (no echo) and one inside DMIN (too near).
PATTERN = [(1.5, Beam.RANGE), (np.inf, Beam.NO_ECHO), (-np.inf, Beam.TOO_NEAR),
           (np.nan, Beam.ERROR), (1e3, Beam.NO_ECHO), (0.005, Beam.TOO_NEAR)]


@pytest.mark.parametrize("model", sorted(MODELS))
def test_no_echo_too_near_and_errors_cross_the_wire_in_the_models_codes(model: str) -> None:
    """Scenario: an emulated sensor of each model sees, step after step, the six cases of
    PATTERN; then its window is covered; then it is blinded (every step an error code).
    Outcome, decoded by the driver through a pty: each step in its class (a URG-04LX has no
    too-near code, so its too-near steps arrive as errors), ranges where RANGE only, and the
    scans stamped with the configured detection range, or the model's dark figure."""
    params = MODELS[model]
    values = np.resize([v for v, _ in PATTERN], params.step_count)
    sent = np.resize([b for _, b in PATTERN], params.step_count)
    arrives = np.where(sent == Beam.TOO_NEAR, Beam.ERROR, sent) if model == "URG-04LX" else sent
    dark = detection_range(params.model)
    assert dark is not None

    async def main() -> None:
        device = EmulatedHokuyo(model, source=lambda _t: values)
        async with served(device, "pty") as port:
            async with await HokuyoSession.open(port.url) as session:
                scan = await session.next_scan()
                assert scan.beams.tolist() == arrives.tolist()
                ranges = scan.beams == Beam.RANGE
                np.testing.assert_allclose(scan.ranges_m[ranges], 1.5)
                assert np.isnan(scan.ranges_m[~ranges]).all()
                assert scan.detection_range_m == dark.dark_m
                device.cover_window()
                await settle(session)
                covered = (await session.next_scan()).beams
                assert (covered == (Beam.ERROR if model == "URG-04LX" else Beam.TOO_NEAR)).all()
                device.clear_faults()
                device.drop_points(1.0)
                await settle(session)
                assert ((await session.next_scan()).beams == Beam.ERROR).all()
            settings = StreamSettings(detection_range_m=2.5)
            async with await HokuyoSession.open(port.url, settings=settings) as session:
                assert (await session.next_scan()).detection_range_m == 2.5
    run(main())


# --- the sensor's own diagnosis (II's STAT line) -----------------------------------------------


def test_healthy_status_texts_are_hokuyos_list_and_nothing_else() -> None:
    for stat in ("Stable 000 no error.", "Sensor works well.", "sensor is working normally",
                 "SENSOR WORKS WELL.", " Stable 000 no error", "failed to synchronize",
                 "detected multiple master sensor", *HEALTHY_STAT.values()):
        assert status_is_healthy(stat), stat
    for stat in ("Laser malfunction.", "", "Stable 051 laser error", "Abnormal 000 no error",
                 "Motor malfunction", "works well"):
        assert not status_is_healthy(stat), stat


@pytest.mark.parametrize("kind", TRANSPORTS)
def test_session_refuses_a_sensor_that_reports_a_fault(kind: str) -> None:
    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        device.inject_sensor_fault("Laser malfunction.")
        async with served(device, kind) as port:
            with pytest.raises(SensorFaultError, match="Laser malfunction") as fault:
                await HokuyoSession.open(port.url, answer_timeout_s=0.5)
            assert fault.value.stat == "Laser malfunction."
            await eventually(lambda: device.requests[-1:] == ["QT"])
            assert device.requests == ["QT", "VV", "PP", "II", "QT"]  # never an MD
            assert device.counters.scans == 0
    run(main())


def warnings_about(caplog: pytest.LogCaptureFixture, text: str) -> list[logging.LogRecord]:
    return [r for r in caplog.records if r.name == "drivers.hokuyo"
            and r.levelno >= logging.WARNING and text in r.getMessage()]


def test_a_sensor_faulted_at_start_is_rechecked_and_streams_once_healthy(
        caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG, logger="drivers.hokuyo")

    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        device.inject_sensor_fault()
        rec = Recorder()
        async with served(device, "pty") as port:
            lidar = Hokuyo(port.url, on_scan=rec.on_scan, on_state=rec.on_state,
                           answer_timeout_s=0.5, backoff_initial_s=0.05, backoff_max_s=0.05)
            task = asyncio.create_task(lidar.run())
            try:
                await rec.until(lambda: rec.last_state() is LinkState.FAULT)
                assert "Laser malfunction." in rec.states[-1][2]
                # It keeps asking, with back-off, and never starts a stream meanwhile.
                await eventually(lambda: device.requests.count("II") >= 4)
                assert not any(r.startswith("MD") for r in device.requests)
                assert lidar.state is LinkState.FAULT and rec.scans == []
                # FAULT is reported once, not once per re-check, and so is its WARNING.
                assert [s for _, s, _ in rec.states] == [LinkState.CONNECTING, LinkState.FAULT]
                assert len(warnings_about(caplog, "reports a fault")) == 1
                await eventually(lambda: lidar.counters.status_faults >= 4)  # replies in flight
                device.clear_faults()
                await rec.until(lambda: rec.last_state() is LinkState.STREAMING)
                await rec.scans_after(3)
                assert lidar.counters.reopens >= 3
            finally:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        assert any("no fault any more" in r.getMessage() for r in caplog.records)
    run(main())


@pytest.mark.parametrize("kind", TRANSPORTS)
def test_a_fault_reported_while_streaming_stops_the_stream_until_healthy(kind: str) -> None:
    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        rec = Recorder()
        async with served(device, kind) as port, \
                supervised(port.url, rec, status_poll_s=0.1) as lidar:
            await rec.scans_after(3)
            checks = lidar.counters.status_checks
            await eventually(lambda: lidar.counters.status_checks >= checks + 2)  # polled
            assert rec.last_state() is LinkState.STREAMING
            device.inject_sensor_fault("Motor malfunction.")
            faulted_at = time.monotonic()
            await rec.until(lambda: rec.last_state() is LinkState.FAULT)
            told_at, _, reason = rec.states[-1]
            assert told_at - faulted_at < 0.1 + 0.5 + SLACK_S  # a poll and its answer
            assert "Motor malfunction." in reason
            delivered = len(rec.scans)
            assert all(s.host_time_s <= told_at for s in rec.scans)  # none after the verdict
            await asyncio.sleep(0.3)
            sent = device.counters.scans
            await asyncio.sleep(0.2)
            assert device.counters.scans == sent  # the stream was stopped (QT), not ignored
            assert len(rec.scans) == delivered and lidar.state is LinkState.FAULT
            device.clear_faults()
            await rec.until(lambda: rec.last_state() is LinkState.STREAMING)
            await rec.scans_after(3)
            assert lidar.counters.status_faults >= 1
    run(main())


def test_an_unanswered_status_check_does_not_stop_a_healthy_stream(
        caplog: pytest.LogCaptureFixture) -> None:
    async def main() -> None:
        device = EmulatedHokuyo("UST-10LX")
        rec = Recorder()
        async with served(device, "pty") as port, \
                supervised(port.url, rec, status_poll_s=0.05, answer_timeout_s=0.25) as lidar:
            await rec.scans_after(2)
            streaming = len(rec.states)
            device.ignore_status_requests()
            await eventually(lambda: lidar.counters.status_unknown >= 3, timeout_s=3.0)
            await rec.scans_after(3)
            assert rec.last_state() is LinkState.STREAMING
            assert rec.states[streaming:] == []  # never left STREAMING
            assert len(warnings_about(caplog, "sensor status unknown")) == 1  # rate-limited
    run(main())


# --- the emulated device alone, through an in-memory wire -------------------------------------


class Wire(asyncio.Transport):
    """Collects what the emulator sends."""

    def __init__(self) -> None:
        super().__init__()
        self.sent = bytearray()

    def write(self, data: bytes | bytearray | memoryview) -> None:
        self.sent += data


def device_on_wire(model: str = "UST-10LX", **kwargs: Any) -> tuple[EmulatedHokuyo, Wire]:
    device, wire = EmulatedHokuyo(model, **kwargs), Wire()
    device.connection_made(wire)
    return device, wire


def answers(device: EmulatedHokuyo, wire: Wire, *commands: bytes) -> list[Event]:
    for command in commands:
        device.data_received(command)
    parser = ScipParser()
    parser.feed(bytes(wire.sent))
    wire.sent.clear()
    found = []
    while not isinstance(event := parser.next_event(), NeedData):
        found.append(event)
    return found


def statuses(device: EmulatedHokuyo, wire: Wire, *commands: bytes) -> list[str]:
    """The raw status of each answer (refused data commands come as StatusErrors)."""
    out = []
    for event in answers(device, wire, *commands):
        if isinstance(event, BadReply):
            assert isinstance(event.error, StatusError), event
            out.append(event.error.status)
        else:
            out.append(event.status)
    return out


def test_emulator_finite_stream_honours_cluster_interval_and_count() -> None:
    async def main() -> None:
        device, wire = device_on_wire()
        period = device.params.scan_period_s
        assert answers(device, wire, b"MD0000000502203;t\n") == [  # cluster 2, skip 2, 3 scans
            Reply(echo="MD0000000502203;t", status="00")]
        await eventually(lambda: device.counters.scans == 3)  # one rotation in 3: 0, 3, 6
        scans = answers(device, wire)
        assert [s.echo for s in scans] == [f"MD00000005022{n:02d};t" for n in (2, 1, 0)]
        assert all(isinstance(s, ScanBlock) and s.distances_mm.size == 3 for s in scans)
        stamps = [s.timestamp_ms for s in scans if isinstance(s, ScanBlock)]
        rotations = np.diff(stamps) / (3 * period * 1000)  # more than 1 if the loop ran late
        np.testing.assert_allclose(rotations, np.maximum(np.round(rotations), 1), atol=0.1)
        (info,) = answers(device, wire, b"II\n")
        assert isinstance(info, InfoReply) and info.info["LASR"] == "OFF"  # off after the last
    run(main())


def test_emulator_command_statuses() -> None:
    async def main() -> None:
        device, wire = device_on_wire()
        assert statuses(device, wire, b"GD0000000400\n", b"BM\n", b"BM\n") == ["10", "00", "02"]
        (scan,) = answers(device, wire, b"GD0000000400\r\n")
        assert isinstance(scan, ScanBlock) and scan.status == "00" and scan.remaining is None
        assert statuses(device, wire, b"QT\n", b"TM1\n", b"TM0\n", b"TM0\n", b"QT\n",
                        b"TM2\n", b"TM2\n") == ["00", "04", "00", "02", "0E", "00", "03"]
        assert statuses(device, wire, b"PP;" + b"x" * 17 + b"\n", b"PP;bad!\n", b"XX\n",
                        b"MD0000200000000\n", b"MD0005000400000\n", b"MD\n",
                        b"MD00000010\n") == ["0G", "0H", "0E", "04", "05", "0C", "0E"]
        await asyncio.sleep(0.2)
        assert statuses(device, wire, b"RS\n", b"TM0\n") == ["00", "00"]
        (tm1,) = answers(device, wire, b"TM1\n")
        assert isinstance(tm1, Reply) and decode_number(tm1.lines[0].encode()) < 50  # RS: 0
    run(main())


def test_emulator_two_char_and_intensity_streams() -> None:
    async def main() -> None:
        device, wire = device_on_wire("URG-04LX")
        assert statuses(device, wire, b"MD0044072501000\n") == ["E"]  # SCIP 1.1 until told
        assert statuses(device, wire, b"SCIP2.0\n", b"MS0384038700001\n",
                        b"ME0384038700001\n") == ["0", "00", "00"]
        await eventually(lambda: device.counters.scans == 1)
        (scan,) = answers(device, wire)  # ME replaced MS
        assert isinstance(scan, ScanBlock) and scan.command == "ME"
        assert scan.intensities is not None and scan.intensities.tolist() == [1000] * 4
        device.data_received(b"MS0384038700001\n")
        await eventually(lambda: device.counters.scans == 2)
        _ack, short = answers(device, wire)
        assert isinstance(short, ScanBlock) and short.command == "MS"
        expected = np.rint(static_room("URG-04LX")(0.0)[384 - 44:388 - 44] * 1000)
        assert short.distances_mm.tolist() == expected.tolist()
    run(main())
