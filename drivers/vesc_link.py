"""The VESC driver: an asyncio shell around `drivers.vesc`, on any pyserial URL.

    pyserial URL ──▶ serial_asyncio_fast transport ──▶ _VescProtocol ──▶ FrameDecoder
                                                         │  parse_reply
            caller ──▶ send(command) ──▶ encode          ├─▶ FwVersion: the start-up future
                                                         └─▶ Values: Telemetry + receive time

Two ways to use it:

- `VescSession`, one shot (`racecar check`): open, ask FW_VERSION, then `get_values()` on
  demand; every failure is a typed `drivers.errors` exception naming the port and what failed.
- `VescLink`, supervised (the daemon): `run()` connects, learns the firmware, polls GET_VALUES
  on a loop timer, reports state changes (`LinkState`) and telemetry through callbacks, and
  reconnects with exponential back-off until cancelled. `poll_at(t)` lets the caller move the
  next poll (the daemon times it just before each expected scan); the rate's own beat resumes
  from that poll, so the polls never stop when the caller's calls do.

What it owns: the port, the request/reply matching and the polling. What it must not do:
decide or repeat a motor command. `send` writes exactly the command it is given, once; there is
no keep-alive here, because whether the car keeps moving is the daemon's decision. A command
for a link that is down raises `DeviceLostError` instead of vanishing.

Callbacks (`on_telemetry`, `on_state`) run inside the event loop's read callback and must not
raise or block.

A fault code. `GET_VALUES` carries the firmware's `mc_fault_code` (bldc `datatypes.h`; names in
`FaultCode`). When it is not `FAULT_CODE_NONE` the firmware has already stopped the motor's PWM
and ignores every motor command for `m_fault_stop_time_ms` (500 ms by default), then clears the
code unless the condition is still there (bldc `mc_interface.c`, the fault-stop thread and the
timer that counts `m_ignore_iterations` down). So the car is coasting, uncommanded, and the
reply's ERPM is not the speed of a car under control. `VescLink` therefore reports such a reply
as `LinkState.FAULT`, with the fault's name in the reason, and does not pass it (or any reply
after it) to `on_telemetry` until `fault_clear_replies` fault-free replies in a row show the
fault has cleared; then it returns to READY ("fault cleared"). `latest` still holds every reply
for diagnosis. Fault replies are counted (`LinkStats.fault_replies`); the WARNING is logged when
a fault starts, and while a flapping VESC keeps faulting, at most every `_FAULT_LOG_INTERVAL_S`.
What the car does about it is the daemon's: FAULT is neither READY nor STALE, so its supervisor
holds (brakes) the car, and the brake is written the moment the firmware listens again.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import Self

from serial_asyncio_fast import create_serial_connection

from drivers import serial_transport
from drivers.errors import (
    DeviceError,
    DeviceInitError,
    DeviceLostError,
    DeviceTimeoutError,
    FramingError,
)
from drivers.types import Telemetry
from drivers.vesc import (
    FIRST_MODERN_FIRMWARE,
    Command,
    FrameDecoder,
    FwVersion,
    FwVersionRequest,
    GetValuesRequest,
    Reply,
    Values,
    encode,
    parse_reply,
    to_telemetry,
)

_LOGGER = logging.getLogger(__name__)

# The UART app's default rate (bldc `appconf_default.h`); USB CDC ignores it.
DEFAULT_BAUDRATE = 115200
DEFAULT_ANSWER_TIMEOUT_S = 0.5
# The F1TENTH and MIT drivers poll at 50 Hz (docs/design/protocols.md#vesc-timeout).
DEFAULT_POLL_RATE_HZ = 50.0
DEFAULT_TELEMETRY_TIMEOUT_S = 0.25
DEFAULT_BACKOFF_INITIAL_S = 0.1
DEFAULT_BACKOFF_MAX_S = 5.0
# Fault-free GET_VALUES replies in a row that end a FAULT: 100 ms at 50 Hz, so one clean reply
# between two faults of a flapping VESC does not count as recovered.
DEFAULT_FAULT_CLEAR_REPLIES = 5
_FAULT_LOG_INTERVAL_S = 10.0  # a VESC that keeps faulting gets a WARNING at most this often


class FaultCode(IntEnum):
    """`mc_fault_code` as the firmware numbers it (bldc `datatypes.h`, master)."""

    FAULT_CODE_NONE = 0
    FAULT_CODE_OVER_VOLTAGE = 1
    FAULT_CODE_UNDER_VOLTAGE = 2
    FAULT_CODE_DRV = 3
    FAULT_CODE_ABS_OVER_CURRENT = 4
    FAULT_CODE_OVER_TEMP_FET = 5
    FAULT_CODE_OVER_TEMP_MOTOR = 6
    FAULT_CODE_GATE_DRIVER_OVER_VOLTAGE = 7
    FAULT_CODE_GATE_DRIVER_UNDER_VOLTAGE = 8
    FAULT_CODE_MCU_UNDER_VOLTAGE = 9
    FAULT_CODE_BOOTING_FROM_WATCHDOG_RESET = 10
    FAULT_CODE_ENCODER_SPI = 11
    FAULT_CODE_ENCODER_SINCOS_BELOW_MIN_AMPLITUDE = 12
    FAULT_CODE_ENCODER_SINCOS_ABOVE_MAX_AMPLITUDE = 13
    FAULT_CODE_FLASH_CORRUPTION = 14
    FAULT_CODE_HIGH_OFFSET_CURRENT_SENSOR_1 = 15
    FAULT_CODE_HIGH_OFFSET_CURRENT_SENSOR_2 = 16
    FAULT_CODE_HIGH_OFFSET_CURRENT_SENSOR_3 = 17
    FAULT_CODE_UNBALANCED_CURRENTS = 18
    FAULT_CODE_BRK = 19
    FAULT_CODE_RESOLVER_LOT = 20
    FAULT_CODE_RESOLVER_DOS = 21
    FAULT_CODE_RESOLVER_LOS = 22
    FAULT_CODE_FLASH_CORRUPTION_APP_CFG = 23
    FAULT_CODE_FLASH_CORRUPTION_MC_CFG = 24
    FAULT_CODE_ENCODER_NO_MAGNET = 25
    FAULT_CODE_ENCODER_MAGNET_TOO_STRONG = 26
    FAULT_CODE_PHASE_FILTER = 27
    FAULT_CODE_ENCODER_FAULT = 28
    FAULT_CODE_LV_OUTPUT_FAULT = 29


def describe_fault(code: int) -> str:
    """`FAULT_CODE_ABS_OVER_CURRENT (4)`; a code this table does not know keeps its number."""
    try:
        return f"{FaultCode(code).name} ({code})"
    except ValueError:
        return f"unknown fault code {code}"


class LinkState(Enum):
    """Where a `VescLink` is; every change goes to `on_state` with a reason."""

    CONNECTING = "connecting"  # opening the port or waiting for FW_VERSION
    READY = "ready"  # connected, GET_VALUES replies arriving
    STALE = "stale"  # connected, but no GET_VALUES reply within telemetry_timeout_s
    FAULT = "fault"  # connected, but the VESC reports a fault code: its telemetry is not passed on
    LOST = "lost"  # the connection ended; a new attempt follows


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counters since the driver was created (across reconnects)."""

    connects: int  # successful start-ups (FW_VERSION answered)
    replies: int  # GET_VALUES replies decoded
    poll_timeouts: int  # poll periods that ended without a reply
    decode_errors: int  # valid frames whose payload could not be decoded
    crc_errors: int
    framing_errors: int
    skipped_bytes: int
    resyncs: int
    fault_replies: int = 0  # GET_VALUES replies with a fault code other than 0


@dataclass(slots=True)
class _Counters:
    connects: int = 0
    replies: int = 0
    poll_timeouts: int = 0
    decode_errors: int = 0
    fault_replies: int = 0

    def snapshot(self, decoder: FrameDecoder) -> LinkStats:
        return LinkStats(self.connects, self.replies, self.poll_timeouts, self.decode_errors,
                         decoder.crc_errors, decoder.framing_errors, decoder.skipped_bytes,
                         decoder.resyncs, self.fault_replies)


_Received = tuple[Reply, float]  # a reply and its time.monotonic() receive time


class _VescProtocol(asyncio.Protocol):
    """One connection: feeds the codec, matches replies to requests, writes commands."""

    def __init__(self, url: str, decoder: FrameDecoder, counters: _Counters,
                 on_values: Callable[[Values, float], None] | None) -> None:
        self.url = url
        self.firmware: FwVersion | None = None
        self._decoder = decoder
        self._counters = counters
        self._on_values = on_values
        self._transport: asyncio.Transport | None = None
        # Replies carry no sequence number: the oldest waiter of the reply's type gets it.
        self._pending: dict[type, deque[asyncio.Future[_Received]]] = {FwVersion: deque(), Values: deque()}
        loop = asyncio.get_running_loop()
        # serial_asyncio_fast calls connection_made in a later loop iteration than it returns.
        self.connected: asyncio.Future[None] = loop.create_future()
        self.lost: asyncio.Future[DeviceLostError] = loop.create_future()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self._transport = transport
        serial_transport.read_directly(transport)
        self._decoder.reset()
        self.connected.set_result(None)

    def data_received(self, data: bytes) -> None:
        now = time.monotonic()
        firmware = self.firmware.version if self.firmware is not None else None
        for payload in self._decoder.feed(data):
            try:
                reply = parse_reply(payload, firmware)
            except FramingError as err:
                self._counters.decode_errors += 1
                if _LOGGER.isEnabledFor(logging.DEBUG):
                    _LOGGER.debug("%s: undecodable payload %s: %s", self.url, payload.hex(" "), err)
                continue
            waiters = self._pending[type(reply)]
            while waiters:
                waiter = waiters.popleft()
                if not waiter.done():
                    waiter.set_result((reply, now))
                    break
            if isinstance(reply, Values):
                self._counters.replies += 1
                if self._on_values is not None:
                    self._on_values(reply, now)

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None
        error = DeviceLostError(f"VESC port {self.url} closed" + (f": {exc}" if exc else ""))
        error.__cause__ = exc
        for waiters in self._pending.values():
            for waiter in waiters:
                if not waiter.done():
                    waiter.set_exception(error)
            waiters.clear()
        if not self.lost.done():
            self.lost.set_result(error)

    def send(self, *messages: Command) -> None:
        transport = self._transport
        if transport is None or transport.is_closing():
            raise DeviceLostError(f"VESC port {self.url} is not connected; "
                                  f"{', '.join(map(str, messages))} not sent")
        # Before FW_VERSION only FwVersionRequest goes out; ids below 10 are the same everywhere.
        firmware = self.firmware.version if self.firmware is not None else FIRST_MODERN_FIRMWARE
        frames = [encode(message, firmware) for message in messages]
        if _LOGGER.isEnabledFor(logging.DEBUG):
            for message, data in zip(messages, frames):
                _LOGGER.debug("%s: write %s %s", self.url, message, data.hex(" "))
        # One write for all of them: one system call, and the frames arrive back to back.
        serial_transport.write(transport, frames[0] if len(frames) == 1 else b"".join(frames))

    async def request(self, message: Command, reply: type, timeout_s: float) -> _Received:
        """Send `message` and wait for the next reply of type `reply`."""
        waiter: asyncio.Future[_Received] = asyncio.get_running_loop().create_future()
        self._pending[reply].append(waiter)
        try:
            self.send(message)
            async with asyncio.timeout(timeout_s):
                return await waiter
        except TimeoutError as err:
            raise DeviceTimeoutError(
                f"VESC on {self.url}: no {reply.__name__} reply within {timeout_s:g} s") from err
        finally:
            if waiter in self._pending[reply]:
                self._pending[reply].remove(waiter)

    async def close(self) -> None:
        """Close the port and wait until the transport has let go of it."""
        if self._transport is None:
            return  # never connected, or already lost
        self._transport.close()
        await asyncio.shield(self.lost)


async def _open(url: str, *, baudrate: float, answer_timeout_s: float, decoder: FrameDecoder,
                counters: _Counters, on_values: Callable[[Values, float], None] | None) -> _VescProtocol:
    """Open the port and learn the firmware. Raises DeviceLostError or DeviceInitError."""
    loop = asyncio.get_running_loop()
    try:
        _, protocol = await create_serial_connection(
            loop, lambda: _VescProtocol(url, decoder, counters, on_values), url, baudrate=baudrate,
            exclusive=True)  # one writer to the motor: drivers.port_lock
    except OSError as err:  # serial.SerialException is an OSError
        raise DeviceLostError(f"cannot open VESC port {url}: {err}") from err
    assert isinstance(protocol, _VescProtocol)
    try:
        async with asyncio.timeout(answer_timeout_s):
            await protocol.connected
        reply, _ = await protocol.request(FwVersionRequest(), FwVersion, answer_timeout_s)
    except DeviceError as err:
        await protocol.close()
        raise DeviceInitError(f"VESC on {url} did not answer FW_VERSION: {err}") from err
    assert isinstance(reply, FwVersion)
    protocol.firmware = reply
    counters.connects += 1
    return protocol


class VescSession:
    """A one-shot connection: `async with await VescSession.open(url) as vesc: ...`."""

    def __init__(self, protocol: _VescProtocol, decoder: FrameDecoder, counters: _Counters,
                 answer_timeout_s: float) -> None:
        self._protocol = protocol
        self._decoder = decoder
        self._counters = counters
        self._answer_timeout_s = answer_timeout_s

    @classmethod
    async def open(cls, url: str, *, baudrate: float = DEFAULT_BAUDRATE,
                   answer_timeout_s: float = DEFAULT_ANSWER_TIMEOUT_S) -> VescSession:
        """Open `url` (a path or any pyserial URL) and ask the firmware version.

        Raises:
            DeviceLostError: the port cannot be opened.
            DeviceInitError: no FW_VERSION reply within `answer_timeout_s`.
            ValueError: `url` is not a URL pyserial understands.
        """
        decoder, counters = FrameDecoder(), _Counters()
        protocol = await _open(url, baudrate=baudrate, answer_timeout_s=answer_timeout_s,
                               decoder=decoder, counters=counters, on_values=None)
        return cls(protocol, decoder, counters, answer_timeout_s)

    @property
    def firmware(self) -> FwVersion:
        assert self._protocol.firmware is not None
        return self._protocol.firmware

    @property
    def stats(self) -> LinkStats:
        return self._counters.snapshot(self._decoder)

    async def get_values(self) -> Telemetry:
        """Ask GET_VALUES once.

        Raises:
            DeviceTimeoutError: no reply within the answer timeout.
            DeviceLostError: the port closed.
        """
        reply, host_time_s = await self._protocol.request(
            GetValuesRequest(), Values, self._answer_timeout_s)
        assert isinstance(reply, Values)
        return to_telemetry(reply, host_time_s)

    def send(self, message: Command) -> None:
        """Write one command. Raises DeviceLostError if the port is closed."""
        self._protocol.send(message)

    async def close(self) -> None:
        await self._protocol.close()

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()


class VescLink:
    """A supervised VESC connection that polls telemetry and reconnects until cancelled.

    Args:
        url: serial device path or pyserial URL (`socket://127.0.0.1:port` for an emulator).
        on_telemetry: called with every GET_VALUES reply as `Telemetry`, except while the VESC
            reports a fault (see the module docstring): only telemetry that can be trusted.
        on_state: called with (state, reason) on every state change, at once.
        poll_rate_hz: GET_VALUES requests per second.
        telemetry_timeout_s: no reply for this long turns READY into STALE.
        answer_timeout_s: how long start-up waits for FW_VERSION.
        backoff_initial_s, backoff_max_s: the wait after a failed attempt doubles from the
            first to the second, and is reset by a successful start-up.
        fault_clear_replies: fault-free replies in a row that end a FAULT.
    """

    def __init__(self, url: str, *, on_telemetry: Callable[[Telemetry], None] | None = None,
                 on_state: Callable[[LinkState, str], None] | None = None,
                 poll_rate_hz: float = DEFAULT_POLL_RATE_HZ,
                 telemetry_timeout_s: float = DEFAULT_TELEMETRY_TIMEOUT_S,
                 answer_timeout_s: float = DEFAULT_ANSWER_TIMEOUT_S,
                 backoff_initial_s: float = DEFAULT_BACKOFF_INITIAL_S,
                 backoff_max_s: float = DEFAULT_BACKOFF_MAX_S,
                 baudrate: float = DEFAULT_BAUDRATE,
                 fault_clear_replies: int = DEFAULT_FAULT_CLEAR_REPLIES) -> None:
        for name, value in (("poll_rate_hz", poll_rate_hz), ("telemetry_timeout_s", telemetry_timeout_s),
                            ("answer_timeout_s", answer_timeout_s),
                            ("backoff_initial_s", backoff_initial_s)):
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value}")
        if backoff_max_s < backoff_initial_s:
            raise ValueError(f"backoff_max_s ({backoff_max_s}) is below backoff_initial_s")
        if fault_clear_replies < 1:
            raise ValueError(f"fault_clear_replies must be at least 1, got {fault_clear_replies}")
        self.url = url
        self._on_telemetry = on_telemetry
        self._on_state = on_state
        self._poll_period_s = 1.0 / poll_rate_hz
        self._telemetry_timeout_s = telemetry_timeout_s
        self._answer_timeout_s = answer_timeout_s
        self._backoff_initial_s = backoff_initial_s
        self._backoff_max_s = backoff_max_s
        self._baudrate = baudrate
        self._decoder = FrameDecoder()
        self._counters = _Counters()
        self._protocol: _VescProtocol | None = None
        self._state = LinkState.CONNECTING
        self._reason = "not started"
        self._latest: Telemetry | None = None
        self._answered = True
        self._next_poll = 0.0
        self._last_poll = float("-inf")
        # poll_at may delay a poll past the beat, but never so far that one lost reply turns
        # the telemetry stale: two chances of a reply within the timeout.
        self._max_poll_gap_s = max(self._poll_period_s, 0.5 * telemetry_timeout_s)
        self._stale_at = 0.0  # loop time at which READY turns STALE unless a reply comes first
        self._timer: asyncio.TimerHandle | None = None  # the one timer: polls and staleness
        self._fault_clear_replies = fault_clear_replies
        self._fault_code = 0  # the fault code of the current FAULT, 0 outside one
        self._clean_replies = 0  # fault-free replies since the last faulted one
        self._faults_logged_s = float("-inf")  # when a fault's WARNING was last written
        self._faults_unlogged = 0  # faults started since then, logged at DEBUG only
        self._fault_logged = False  # whether the current fault's start was a WARNING

    @property
    def state(self) -> LinkState:
        return self._state

    @property
    def reason(self) -> str:
        return self._reason

    @property
    def firmware(self) -> FwVersion | None:
        """The firmware of the current connection, None while not connected."""
        return self._protocol.firmware if self._protocol is not None else None

    @property
    def latest(self) -> Telemetry | None:
        """The last telemetry received (on any connection), with its host receive time; unlike
        `on_telemetry`, also a reply that reported a fault."""
        return self._latest

    @property
    def fault_code(self) -> int:
        """The fault code that holds the link in FAULT, 0 when it is not in FAULT."""
        return self._fault_code

    @property
    def stats(self) -> LinkStats:
        return self._counters.snapshot(self._decoder)

    def send(self, *messages: Command) -> None:
        """Write commands, each once, in order and in one write, with the connected firmware's ids.

        Raises:
            DeviceLostError: not connected (CONNECTING or LOST); nothing was written.
        """
        if self._protocol is None:
            raise DeviceLostError(f"VESC link {self.url} is {self._state.value}; "
                                  f"{', '.join(map(str, messages))} not sent")
        self._protocol.send(*messages)

    async def run(self) -> None:
        """Connect, poll and reconnect forever; returns only by cancellation."""
        while True:
            self._set_state(LinkState.CONNECTING, f"opening {self.url}")
            protocol = await self._connect()
            reason = await self._serve(protocol)
            self._set_state(LinkState.LOST, reason)

    async def _connect(self) -> _VescProtocol:
        backoff = self._backoff_initial_s
        failures = 0
        while True:
            try:
                return await _open(self.url, baudrate=self._baudrate,
                                   answer_timeout_s=self._answer_timeout_s, decoder=self._decoder,
                                   counters=self._counters, on_values=self._values)
            except DeviceError as err:
                failures += 1
                # One WARNING per outage, not one per attempt, so an unplugged VESC stays quiet.
                _LOGGER.log(logging.WARNING if failures == 1 else logging.DEBUG,
                            "VESC %s: %s (attempt %s, retrying in %.2f s)",
                            self.url, err, failures, backoff)
            await asyncio.sleep(backoff)
            backoff = min(2.0 * backoff, self._backoff_max_s)

    async def _serve(self, protocol: _VescProtocol) -> str:
        loop = asyncio.get_running_loop()
        self._protocol = protocol
        self._answered = True
        self._fault_code = self._clean_replies = 0  # a new connection judges its own replies
        self._set_state(LinkState.READY, f"firmware {protocol.firmware}")
        self._next_poll = loop.time()
        self._stale_at = loop.time() + self._telemetry_timeout_s
        self._wake()
        try:
            error = await asyncio.shield(protocol.lost)
            return str(error)
        finally:
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
            self._protocol = None
            if not protocol.lost.done():
                # Cancelled: close the port; the executor finishes the close on its own.
                await asyncio.shield(protocol.close())

    def _wake(self) -> None:
        """The link's one timer: a poll when one is due, STALE when no reply came in time,
        then sleep until the earlier of the two. A reply only moves `_stale_at` on (no timer
        cancelled and re-armed per reply); a wake-up before it finds the deadline moved."""
        loop = asyncio.get_running_loop()
        now = loop.time()
        if self._state == LinkState.READY and now >= self._stale_at:
            self._set_state(LinkState.STALE, f"no GET_VALUES reply for {self._telemetry_timeout_s:g} s")
        if now >= self._next_poll and not self._poll(now):
            self._timer = None  # the port is gone: connection_lost is on its way and ends _serve
            return
        self._arm(loop)

    def _arm(self, loop: asyncio.AbstractEventLoop) -> None:
        due = self._next_poll
        if self._state == LinkState.READY:
            due = min(due, self._stale_at)
        self._timer = loop.call_at(due, self._wake)

    def poll_at(self, when_s: float) -> None:
        """Send the next GET_VALUES at `when_s` (loop time, which is time.monotonic()) instead
        of on the rate's beat, earlier or later; the beat resumes from that poll. Ignored while
        not connected, and when it would leave more than `_max_poll_gap_s` since the last poll.

        The daemon asks for the poll a lead before each expected scan: the reply is then in,
        and handled, before the scan, so the gate judges telemetry about the lead old instead
        of anywhere within a poll period, and no reply's handling delays a scan's command."""
        timer = self._timer
        if timer is None or when_s > self._last_poll + self._max_poll_gap_s:
            return
        timer.cancel()
        self._next_poll = when_s
        self._arm(asyncio.get_running_loop())

    def _poll(self, now: float) -> bool:
        """Ask GET_VALUES; False if the port is gone."""
        assert self._protocol is not None
        if not self._answered:
            self._counters.poll_timeouts += 1
        try:
            self._protocol.send(GetValuesRequest())
        except DeviceLostError:
            return False
        self._answered = False
        self._last_poll = now
        # Fixed-rate schedule on loop.time(); after a stall, skip the missed slots.
        self._next_poll = max(self._next_poll + self._poll_period_s, now)
        return True

    def _values(self, values: Values, host_time_s: float) -> None:
        self._answered = True
        telemetry = to_telemetry(values, host_time_s)
        self._latest = telemetry
        self._stale_at = host_time_s + self._telemetry_timeout_s  # loop.time() is monotonic
        if telemetry.fault_code != 0:
            self._counters.fault_replies += 1
            self._clean_replies = 0
            if self._state != LinkState.FAULT:
                self._fault_started(telemetry.fault_code)
            elif telemetry.fault_code != self._fault_code:
                _LOGGER.debug("VESC %s: fault now %s", self.url,
                              describe_fault(telemetry.fault_code))
            return  # not a speed to trust: the firmware has let go of the motor
        if self._state == LinkState.FAULT:
            self._clean_replies += 1
            if self._clean_replies < self._fault_clear_replies:
                return
            cleared, self._fault_code = self._fault_code, 0
            self._set_state(LinkState.READY, f"fault cleared: no {describe_fault(cleared)} in "
                            f"{self._clean_replies} replies",
                            level=logging.INFO if self._fault_logged else logging.DEBUG)
        elif self._state == LinkState.STALE:
            self._set_state(LinkState.READY, "telemetry resumed")
        if self._on_telemetry is not None:
            self._on_telemetry(telemetry)

    def _fault_started(self, code: int) -> None:
        """Enter FAULT. Its WARNING is written unless one was written less than
        `_FAULT_LOG_INTERVAL_S` ago (a flapping VESC): then DEBUG, counted into the next one."""
        self._fault_code = code
        reason = f"{describe_fault(code)} reported by the VESC; telemetry not trusted"
        now = time.monotonic()
        self._fault_logged = now - self._faults_logged_s >= _FAULT_LOG_INTERVAL_S
        if self._fault_logged:
            self._faults_logged_s = now
            if self._faults_unlogged:
                reason += f"; {self._faults_unlogged} more faults since the last such line"
                self._faults_unlogged = 0
        else:
            self._faults_unlogged += 1
        self._set_state(LinkState.FAULT, reason,
                        level=logging.WARNING if self._fault_logged else logging.DEBUG)

    def _set_state(self, state: LinkState, reason: str, *, level: int | None = None) -> None:
        if state == self._state and reason == self._reason:
            return
        self._state, self._reason = state, reason
        if level is None:
            level = logging.WARNING if state in (LinkState.LOST, LinkState.STALE) else logging.INFO
        _LOGGER.log(level, "VESC %s: %s (%s)", self.url, state.value, reason)
        if self._on_state is not None:
            self._on_state(state, reason)
