"""One open Hokuyo port: an asyncio.Protocol feeding the SCIP codec (`Link`), and the sensor
status rule it applies. `drivers.hokuyo` builds its session and its supervised driver on it.

What it owns: reading the port (a tty hands over at most 4 KiB a read, so a backlog is drained
in one wake-up), the start-up sequence (see `drivers.hokuyo`'s docstring), matching each reply
to the command awaiting its echo, handing scans on as they complete (and saying when a read's
scans have all been handed on, so the consumer can act on the newest), the stall watchdog, and
`II`'s STAT verdict. What it must not do: decide when to reconnect, or what the car does with
a scan.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial
import serial_asyncio_fast

from drivers import serial_transport
from drivers.errors import (
    DeviceError,
    DeviceInitError,
    DeviceLostError,
    DeviceTimeoutError,
    ProtocolError,
    StatusError,
)
from drivers.scip import (
    LEGACY_OK,
    LEGACY_REFUSED,
    STATUS_OK,
    STATUS_SCAN,
    BadReply,
    Event,
    InfoReply,
    NeedData,
    Reply,
    ScanBlock,
    ScipParser,
)
from drivers.scip_convert import ScanConverter, params_from_pp
from drivers.scip_encode import request, request_scip2, request_stream, request_tm
from drivers.types import LidarParams, Scan

_LOGGER = logging.getLogger("drivers.hokuyo")  # one logger name for the whole driver

STALL_PERIODS = 3.0  # scans missed in a row before the link counts as stalled
_CLOSE_TIMEOUT_S = 1.0  # how long close() waits for the transport to report it is closed
_STREAM_COMMAND = "MD"  # 3-character distances, no intensity: what the car needs
_STATUS_COMMAND = "II"  # the sensor's own diagnosis: its STAT line
_TM_MODE_STATUS = "0E"  # QT's answer while the sensor is in TM (time-adjust) mode
_READ_SIZE = 65536  # bytes taken per read: more than any reply (MAX_REPLY_BYTES bounds those)
_TTY_READ_BYTES = 4095  # the most one read(2) returns from a tty (n_tty's buffer, less one)
_DRAIN_READS = 64  # reads taken in one wake-up at most (~250 KB): the loop stays responsive
# What II's STAT line starts with on a working sensor, as Hokuyo lists it (see the docstring).
HEALTHY_STATUS_PREFIXES = (
    "stable 000 no error", "sensor works well", "sensor is working normally",
    "failed to synchronize", "detected multiple master sensor",
)


def status_is_healthy(stat: str) -> bool:
    """Whether II's STAT text is one of Hokuyo's "sensor working" texts (case ignored)."""
    return stat.strip().casefold().startswith(HEALTHY_STATUS_PREFIXES)


class SensorFaultError(DeviceError):
    """The sensor's own diagnosis (II's STAT line) reports a fault; `stat` is its text."""

    def __init__(self, stat: str) -> None:
        super().__init__(f"sensor reports a fault: STAT {stat!r}")
        self.stat = stat


@dataclass(frozen=True, slots=True, kw_only=True)
class StreamSettings:
    """What to stream, and how far its no-echo beams prove free space.

    Steps default to the whole field of view from PP (AMIN..AMAX). `detection_range_m` is
    `lidar.detection_range_m`: 0 leaves it to the model's datasheet (`drivers.scip_convert`).
    """

    cluster: int = 1  # adjacent steps merged per value (the sensor reports their minimum)
    interval: int = 0  # scans skipped between transmitted scans
    start_step: int | None = None
    end_step: int | None = None
    detection_range_m: float = 0.0


class Link(asyncio.Protocol):
    """One open port: the parser, the command awaiting its echo, the stream and its watchdog."""

    def __init__(self, on_scan: Callable[[Scan], None], on_lost: Callable[[str], None],
                 first_seq: int, on_scans_read: Callable[[], None] | None = None) -> None:
        self._loop = asyncio.get_running_loop()
        self._on_scan = on_scan
        self._on_scans_read = on_scans_read
        self._on_lost = on_lost
        self.parser = ScipParser()
        self.next_seq = first_seq
        self.scans = 0
        self.timeouts = 0  # unanswered commands and stalls on this connection
        self.status_checks = 0
        self.status_faults = 0
        self.status_unknown = 0
        self.status_problem = ""  # why the last II check proved nothing
        self.fault: str | None = None  # the faulted STAT text that ended this connection
        self._transport: asyncio.Transport | None = None
        self._pending: tuple[str, asyncio.Future[Event]] | None = None
        self._converter: ScanConverter | None = None
        self._made: asyncio.Future[None] = self._loop.create_future()
        self._closed: asyncio.Future[None] = self._loop.create_future()
        self._lost: asyncio.Future[str] = self._loop.create_future()
        self._closing = False
        self._stall_s = 0.0
        self._deadline = 0.0
        self._timer: asyncio.TimerHandle | None = None
        self._last_status = ""
        # The II poll while streaming (`poll_status`): driven by a timer and the read callback.
        self._on_checked: Callable[[str | None], None] | None = None
        self._status_period_s = 0.0
        self._status_timeout_s = 0.0
        self._status_asked = False  # an II is out and its answer not yet in
        self._status_timer: asyncio.TimerHandle | None = None

    @classmethod
    async def open(cls, url: str, baudrate: int, on_scan: Callable[[Scan], None],
                   on_lost: Callable[[str], None], first_seq: int = 0,
                   on_scans_read: Callable[[], None] | None = None) -> Link:
        link = cls(on_scan, on_lost, first_seq, on_scans_read)
        try:
            await serial_asyncio_fast.create_serial_connection(
                link._loop, lambda: link, url, baudrate=baudrate,
                exclusive=True)  # one reader of the stream: drivers.port_lock
        except (serial.SerialException, OSError) as err:
            raise DeviceInitError(f"cannot open {url}: {err}") from err
        await link._made  # the transport calls connection_made in a later loop iteration
        return link

    # asyncio.Protocol

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self._transport = transport
        # serial_asyncio_fast reads at most 1 KiB per wake-up, so a 3.4 KB UST-10LX scan took
        # four reads (four selects, four data_received); take whatever has arrived at once.
        if isinstance(getattr(transport, "_max_read_size", None), int):
            transport._max_read_size = _READ_SIZE  # type: ignore[attr-defined]
        serial_transport.read_directly(transport)
        self._made.set_result(None)

    def data_received(self, data: bytes) -> None:
        scans = self.scans
        for _ in range(_DRAIN_READS):
            host_time_s = time.monotonic()
            self.parser.feed(data)
            while not isinstance(event := self.parser.next_event(), NeedData):
                self._dispatch(event, host_time_s, data)
            # A tty hands over at most 4 KiB per read, however much waits behind it: after a
            # slow control step, one read per turn of the loop would fall behind a 132 KB/s
            # stream for good. Take the backlog now, so the newest scan is the one kept.
            if len(data) < _TTY_READ_BYTES:
                break
            data = self._read_waiting()
            if not data:
                break
        # The backlog is read: the consumer acts on the newest scan now, in this callback,
        # not a turn of the loop later. Not guarded: a consumer's bug reaches the loop's
        # exception handler (the daemon's brakes and exits), as it did from a later turn.
        if self.scans != scans and self._on_scans_read is not None:
            self._on_scans_read()

    def _read_waiting(self) -> bytes:
        """What else has arrived, without waiting; b"" if nothing (or the port failed: the
        transport's own next read reports that)."""
        transport = self._transport
        port = getattr(transport, "serial", None)
        if transport is None or transport.is_closing() or port is None:
            return b""
        try:
            return bytes(port.read(_READ_SIZE))
        except (serial.SerialException, OSError):
            return b""

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None
        self._lose(f"port closed ({exc})" if exc else "port closed")
        if not self._closed.done():
            self._closed.set_result(None)

    # events

    def _dispatch(self, event: Event, host_time_s: float, chunk: bytes) -> None:
        converter = self._converter
        if (isinstance(event, ScanBlock) and event.status == STATUS_SCAN
                and event.command == _STREAM_COMMAND
                and converter is not None and converter.matches(event)):
            if self._lost.done():
                return  # the link was given up (a fault, a stall): its scans are not to be used
            self._deadline = self._loop.time() + self._stall_s
            self._last_status = ""
            scan = converter.to_scan(event, host_time_s, self.next_seq)
            self.next_seq += 1
            self.scans += 1
            try:
                self._on_scan(scan)
            except Exception:  # a consumer bug must not take the link down
                _LOGGER.exception("on_scan callback failed")
            return
        if isinstance(event, BadReply):
            if isinstance(event.error, StatusError):
                self._last_status = event.error.status
            if _LOGGER.isEnabledFor(logging.DEBUG):
                _LOGGER.debug("bad reply: %s; last chunk %s", event.error, chunk.hex())
        if self._status_asked and event.echo == _STATUS_COMMAND:
            self._status_answered(event)
            return
        pending = self._pending
        answers = pending is not None and event.echo == pending[0] and not pending[1].done()
        if isinstance(event, BadReply):
            if answers:
                assert pending is not None
                pending[1].set_exception(event.error)
        elif answers:
            assert pending is not None
            pending[1].set_result(event)
        # Anything else is stale: scans before QT's echo, or replies nobody waits for.

    def _lose(self, reason: str) -> None:
        if self._lost.done():
            return
        self._lost.set_result(reason)
        for timer in (self._timer, self._status_timer):
            if timer is not None:
                timer.cancel()
        self._timer = self._status_timer = None
        self._status_asked = False
        if self._pending is not None and not self._pending[1].done():
            self._pending[1].set_exception(DeviceLostError(reason))
        if not self._closing:
            self._on_lost(reason)

    def _check_stall(self) -> None:
        if self._loop.time() < self._deadline:  # a scan came meanwhile: sleep to the new deadline
            self._timer = self._loop.call_at(self._deadline, self._check_stall)
            return
        self._timer = None
        self.timeouts += 1
        status = f" (last status {self._last_status!r})" if self._last_status else ""
        self._lose(f"no scan for {self._stall_s:.3g} s{status}")

    # commands

    async def command(self, line: bytes, timeout_s: float) -> Event:
        """Send one command and return the reply whose echo matches it."""
        echo = line.rstrip(b"\n").decode("ascii")
        if self._transport is None or self._lost.done():
            raise DeviceLostError(f"link down, cannot send {echo!r}")
        serial_transport.write(self._transport, line)
        future: asyncio.Future[Event] = self._loop.create_future()
        self._pending = (echo, future)
        try:
            async with asyncio.timeout(timeout_s):
                return await future
        except TimeoutError as err:
            self.timeouts += 1
            raise DeviceTimeoutError(f"no answer to {echo!r} within {timeout_s:.3g} s") from err
        finally:
            self._pending = None

    async def start(self, settings: StreamSettings,
                    timeout_s: float) -> tuple[dict[str, str], LidarParams]:
        """Stop any stream, leave SCIP 1.1 or TM mode, read VV and PP, start MD streaming."""
        try:
            await self._stop_stream(timeout_s)
            version = await self.info("VV", timeout_s)
            params = params_from_pp(await self.info("PP", timeout_s))
        except ProtocolError as err:
            raise DeviceInitError(f"start-up failed: {err}") from err
        await self.sensor_status(timeout_s)  # a faulted sensor never starts streaming
        try:
            await self._start_stream(params, settings, timeout_s)
        except ProtocolError as err:
            raise DeviceInitError(f"start-up failed: {err}") from err
        return version, params

    async def sensor_status(self, timeout_s: float) -> str | None:
        """Ask II and return its STAT text when healthy, counted; None when the answer proves
        nothing (no answer in time, an error status, no STAT line: `status_problem` says which).

        Raises SensorFaultError if the STAT reports a fault, DeviceLostError if the link is down.
        """
        try:
            info = await self.info(_STATUS_COMMAND, timeout_s)
        except (DeviceTimeoutError, DeviceInitError, ProtocolError) as err:
            return self._judge_status(None, str(err))
        return self._judge_status(info, "")

    def _judge_status(self, info: dict[str, str] | None, problem: str) -> str | None:
        """`sensor_status`'s verdict on an II answer (None: `problem` says why there is none)."""
        stat = None if info is None else info.get("STAT")
        if stat is None:
            self.status_unknown += 1
            self.status_problem = problem or "II answered without a STAT line"
            return None
        self.status_checks += 1
        if not status_is_healthy(stat):
            self.status_faults += 1
            raise SensorFaultError(stat)
        return stat

    def poll_status(self, period_s: float, timeout_s: float,
                    on_checked: Callable[[str | None], None]) -> None:
        """While streaming, ask II `period_s` after each answer (or after `timeout_s` without
        one) and judge it as `sensor_status` does: `on_checked(stat)` after each check (None:
        it proved nothing, `status_problem` says why); a faulted STAT gives the link up
        (`fail`) and ends the polling. Driven by a timer and the read callback, not a task:
        two turns of the loop per check instead of four (a task's every await costs one)."""
        self._on_checked = on_checked
        self._status_period_s = period_s
        self._status_timeout_s = timeout_s
        self._status_timer = self._loop.call_at(self._loop.time() + period_s, self._ask_status)

    def _ask_status(self) -> None:
        self._status_timer = None
        transport = self._transport
        if transport is None or self._lost.done():
            return
        try:
            serial_transport.write(transport, request(_STATUS_COMMAND))
        except DeviceLostError:
            return  # aborted: connection_lost follows and gives the link up
        self._status_asked = True
        self._status_timer = self._loop.call_at(self._loop.time() + self._status_timeout_s,
                                                self._status_timed_out)

    def _status_timed_out(self) -> None:
        self.timeouts += 1
        self._status_done(None, f"no answer to {_STATUS_COMMAND!r} within "
                                f"{self._status_timeout_s:.3g} s")

    def _status_answered(self, event: Event) -> None:
        if self._status_timer is not None:
            self._status_timer.cancel()
        if isinstance(event, InfoReply):
            self._status_done(dict(event.info), "")
        elif isinstance(event, BadReply):
            self._status_done(None, str(event.error))
        else:
            self._status_done(None, f"II answered {event!r} instead of its key:value lines")

    def _status_done(self, info: dict[str, str] | None, problem: str) -> None:
        self._status_asked = False
        self._status_timer = None
        try:
            stat = self._judge_status(info, problem)
        except SensorFaultError as err:
            self.fail(err.stat)
            return
        if self._on_checked is not None:
            try:
                self._on_checked(stat)
            except Exception:  # a consumer bug must not stop the checks
                _LOGGER.exception("on_checked callback failed")
        self._status_timer = self._loop.call_at(self._loop.time() + self._status_period_s,
                                                self._ask_status)

    def fail(self, stat: str) -> None:
        """Give the link up because the sensor reports a fault (`stat`, II's STAT text)."""
        self.fault = stat
        self._lose(str(SensorFaultError(stat)))

    async def info(self, command: str, timeout_s: float) -> dict[str, str]:
        reply = await self.command(request(command), timeout_s)
        if not isinstance(reply, InfoReply):
            raise DeviceInitError(f"{command} answered {reply!r} instead of its key:value lines")
        return dict(reply.info)

    async def _stop_stream(self, timeout_s: float) -> None:
        reply = await self._reply(request("QT"), timeout_s)
        if reply.legacy and reply.status == LEGACY_REFUSED:
            _LOGGER.info("sensor speaks SCIP 1.1; switching it to SCIP 2.0")
            (await self._reply(request_scip2(), timeout_s)).expect(LEGACY_OK)
            reply = await self._reply(request("QT"), timeout_s)
        elif reply.status == _TM_MODE_STATUS:
            _LOGGER.info("sensor was left in time-adjust mode; leaving it")
            await self._reply(request_tm(2), timeout_s)
            reply = await self._reply(request("QT"), timeout_s)
        reply.expect(STATUS_OK)

    async def _reply(self, line: bytes, timeout_s: float) -> Reply:
        reply = await self.command(line, timeout_s)
        if not isinstance(reply, Reply):
            raise DeviceInitError(f"{line!r} got an unexpected reply {reply!r}")
        return reply

    async def _start_stream(self, params: LidarParams, settings: StreamSettings,
                            timeout_s: float) -> None:
        start = params.first_step if settings.start_step is None else settings.start_step
        end = params.last_step if settings.end_step is None else settings.end_step
        if not params.first_step <= start <= end <= params.last_step:
            raise ValueError(f"steps {start}..{end} outside the sensor's "
                             f"{params.first_step}..{params.last_step}")
        # Ready before MD goes out: the first scan may arrive in the same read as the ack.
        self._converter = ScanConverter(params, start, end, settings.cluster,
                                        detection_range_m=settings.detection_range_m)
        self._stall_s = STALL_PERIODS * params.scan_period_s * (settings.interval + 1)
        try:
            await self._reply(request_stream(_STREAM_COMMAND, start, end, settings.cluster,
                                             interval=settings.interval), timeout_s)
        except BaseException:
            self._converter = None
            raise

    def watch(self, stall_s: float | None) -> None:
        """Arm the stall watchdog: lost if no scan within `stall_s` (default 3 scan periods)."""
        if stall_s is not None:
            self._stall_s = stall_s
        self._deadline = self._loop.time() + self._stall_s
        self._timer = self._loop.call_at(self._deadline, self._check_stall)

    async def wait_lost(self) -> str:
        return await asyncio.shield(self._lost)

    async def close(self) -> None:
        """Send QT if the port is still up, close it and wait until it is closed."""
        self._closing = True
        self._lose("closed by the host")
        transport = self._transport
        if transport is None:
            return
        try:
            serial_transport.write(transport, request("QT"))
        except DeviceLostError:
            pass  # aborted: closed all the same
        transport.close()
        try:
            async with asyncio.timeout(_CLOSE_TIMEOUT_S):
                await asyncio.shield(self._closed)
        except TimeoutError:
            transport.abort()
