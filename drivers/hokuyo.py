"""The Hokuyo lidar driver: one asyncio.Protocol feeding the SCIP codec, plus its supervisor.

One open connection is `drivers.hokuyo_link.Link`: the port (opened by pyserial URL through
`serial_asyncio_fast`, so a USB `/dev/ttyACM0`, a pty path and `socket://192.168.0.10:10940`
share one code path), the start-up sequence, the matching of replies to requests and the stall
watchdog. This module builds on it: a one-shot session for `racecar check`, and the supervised
driver with its periodic status check and its reconnect policy. Wire bytes are
`drivers.scip`'s business and are never parsed here; what the car does with a scan is the
consumer's, which is why scans go to a callback and the consumer keeps only the newest.

Two ways in:

* `HokuyoSession.open(url)`: one start-up, then `next_scan()`; for `racecar check`.
* `Hokuyo(url, on_scan=..., on_state=...).run()`: supervised streaming for the daemon. It
  reports `LinkState.LOST` the moment scans stop (port closed, TCP reset, stall), then
  reopens with exponential back-off until cancelled. On cancel it sends `QT` and closes.

Start-up: `QT` (stops a stream left running; scans before its echo are discarded), `SCIP2.0`
if the sensor answered in SCIP 1.1, `TM2` if it was left in time-adjust mode, `VV`, `PP`, `II`,
`MD`.

The sensor's own diagnosis. `II`'s `STAT` line is the sensor's self-test: Hokuyo lists the
texts a working sensor gives ("Stable 000 no error", "Sensor works well", "sensor is working
normally", and two multi-sensor synchronisation notes that do not affect measurement;
UrgNetwork/urg_library#26, urg_c `urg_is_stable`), and anything else is "the sensor error
information". It is judged twice:

* at every start-up, before `MD`: a faulted sensor never starts streaming;
* every `status_poll_s` while `MD` streams (`Hokuyo` only). SCIP 2.0 lets the host send
  commands while another is being answered and answers each in turn, as a complete reply
  with its own echo (C-42-03320B p10; hokuyolx documents `II` as "valid during any sensor
  state"), so the `II` reply arrives whole between two scan blocks and the parser, which
  matches replies by their echo, takes it out of the stream. (urg_node once polled status
  during a stream and lost scans, urg_node#60: urg_c's blocking reader expected the next scan
  and choked on the `II` reply; this parser has no such order.)

A STAT outside Hokuyo's list ends streaming: the link goes to `LinkState.FAULT` with the text
in its reason, scans after the verdict are dropped, the stream is stopped (`QT`) and the port
closed; the driver then retries with back-off, each attempt re-running the start-up and so the
`II` check, and reports `STREAMING` only once the sensor says it is healthy. Faulted checks are
counted (`HokuyoCounters.status_faults`) and logged once when the fault starts, then at most
every `_FAULT_LOG_INTERVAL_S` while it lasts. An `II` that gets no answer, an error status or no
STAT line proves nothing either way: it is counted (`status_unknown`), logged rate-limited,
and streaming goes on, because the scan stream carries its own health (status codes 50-97 for
hardware trouble, the stall watchdog) and the daemon's supervisor judges every scan.
"""

from __future__ import annotations

import asyncio
import dataclasses
import enum
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

from drivers.errors import DeviceLostError, DeviceTimeoutError, DriverError
from drivers.hokuyo_link import (
    HEALTHY_STATUS_PREFIXES,
    STALL_PERIODS,
    Link,
    SensorFaultError,
    StreamSettings,
    status_is_healthy,
)
from drivers.scip import ParserStats
from drivers.types import LidarParams, Scan

_LOGGER = logging.getLogger(__name__)

DEFAULT_BAUDRATE = 115200  # RS-232 default of URG/UTM; ignored by USB CDC and TCP links
# How often a streaming `Hokuyo` asks `II` for the sensor's own diagnosis. A fault then stops
# the car within about this time plus one reply, inside the 75 ms stale-scan time; each check
# costs one short reply (~150 bytes, 3 KB/s) beside 3.4 KB of scan every 25 ms on a UST-10LX.
DEFAULT_STATUS_POLL_S = 0.05
_FAULT_LOG_INTERVAL_S = 10.0  # while a fault or an unknown status lasts, one WARNING this often


class LinkState(enum.Enum):
    """The supervised link, as `Hokuyo` reports it through `on_state`."""

    CONNECTING = "connecting"  # opening the port and running the start-up sequence
    STREAMING = "streaming"  # MD accepted; scans are being delivered
    LOST = "lost"  # scans stopped (port closed, peer reset, stall, failed start-up)
    FAULT = "fault"  # the sensor's II STAT reports a fault: not streaming, re-checked with back-off


@dataclass(frozen=True, slots=True)
class HokuyoCounters:
    """What a driver has seen since it was created, over all its connections."""

    good_frames: int = 0  # replies and scans that parsed cleanly
    scans: int = 0  # scans delivered to the consumer
    checksum_errors: int = 0
    framing_errors: int = 0
    resyncs: int = 0  # garbage skipped to reach a recognisable echo
    overflows: int = 0
    status_errors: int = 0
    timeouts: int = 0  # unanswered commands and stalled streams
    reopens: int = 0
    status_checks: int = 0  # II STAT lines judged (at start-up and while streaming)
    status_faults: int = 0  # ... of which reported a fault
    status_unknown: int = 0  # II checks that got no answer, an error status or no STAT line

    def plus(self, stats: ParserStats) -> HokuyoCounters:
        return dataclasses.replace(
            self, good_frames=self.good_frames + stats.good,
            checksum_errors=self.checksum_errors + stats.checksum_errors,
            framing_errors=self.framing_errors + stats.framing_errors,
            resyncs=self.resyncs + stats.resyncs, overflows=self.overflows + stats.overflows,
            status_errors=self.status_errors + stats.status_errors)


def _counters(base: HokuyoCounters, link: Link | None) -> HokuyoCounters:
    if link is None:
        return base
    return dataclasses.replace(base.plus(link.parser.stats), scans=base.scans + link.scans,
                               timeouts=base.timeouts + link.timeouts,
                               status_checks=base.status_checks + link.status_checks,
                               status_faults=base.status_faults + link.status_faults,
                               status_unknown=base.status_unknown + link.status_unknown)


class _NextScan:
    """The session's consumer: a one-scan slot, newest wins, and whoever awaits it."""

    def __init__(self) -> None:
        self._future: asyncio.Future[Scan] | None = None
        self._newest: Scan | None = None
        self._lost = ""

    def put(self, scan: Scan) -> None:
        if self._future is not None and not self._future.done():
            self._future.set_result(scan)
        else:
            self._newest = scan

    def fail(self, reason: str) -> None:
        self._lost = reason
        if self._future is not None and not self._future.done():
            self._future.set_exception(DeviceLostError(reason))

    async def get(self, timeout_s: float) -> Scan:
        if self._newest is not None:
            scan, self._newest = self._newest, None
            return scan
        if self._lost:
            raise DeviceLostError(self._lost)
        self._future = asyncio.get_running_loop().create_future()
        try:
            async with asyncio.timeout(timeout_s):
                return await self._future
        except TimeoutError as err:
            raise DeviceTimeoutError(f"no scan within {timeout_s:.3g} s") from err
        finally:
            self._future = None


class HokuyoSession:
    """One start-up and a running stream, for one-shot use: `async with await open(url) as s`.

    `version` is the VV reply, `params` the PP reply; `next_scan()` waits for the next scan.
    """

    def __init__(self, link: Link, scans: _NextScan, version: dict[str, str],
                 params: LidarParams, answer_timeout_s: float) -> None:
        self._link = link
        self._scans = scans
        self.version = version
        self.params = params
        self._answer_timeout_s = answer_timeout_s

    @classmethod
    async def open(cls, url: str, *, answer_timeout_s: float = 1.0,
                   baudrate: int = DEFAULT_BAUDRATE,
                   settings: StreamSettings = StreamSettings()) -> HokuyoSession:
        """Open `url`, run the start-up sequence and start streaming.

        Raises:
            DeviceInitError: the port would not open, or the sensor answered wrongly.
            DeviceTimeoutError: a start-up command got no answer in `answer_timeout_s`.
            DeviceLostError: the port closed during start-up.
            SensorFaultError: the sensor's II STAT line reports a fault (nothing was streamed).
        """
        scans = _NextScan()
        link = await Link.open(url, baudrate, scans.put, scans.fail)
        try:
            version, params = await link.start(settings, answer_timeout_s)
        except BaseException:
            await link.close()
            raise
        return cls(link, scans, version, params, answer_timeout_s)

    @property
    def counters(self) -> HokuyoCounters:
        return _counters(HokuyoCounters(), self._link)

    async def next_scan(self, timeout_s: float | None = None) -> Scan:
        """The newest scan not yet returned, else the next to arrive (older ones are dropped).

        Raises DeviceTimeoutError after `timeout_s` (default: 3 scan periods plus the answer
        timeout), DeviceLostError if the link goes down.
        """
        if timeout_s is None:
            timeout_s = STALL_PERIODS * self.params.scan_period_s + self._answer_timeout_s
        return await self._scans.get(timeout_s)

    async def sensor_info(self) -> dict[str, str]:
        """The II reply (laser state, motor speed, sensor time, health) as key -> value."""
        return await self._link.info("II", self._answer_timeout_s)

    async def close(self) -> None:
        await self._link.close()

    async def __aenter__(self) -> HokuyoSession:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()


class Hokuyo:
    """The supervised lidar for the daemon: streams forever, reconnecting, until cancelled.

    Args:
        url: pyserial URL of the sensor.
        on_scan: called with every scan as it arrives, in the event loop; keep it short.
        on_scans_read: called once the scans of one read (a wake-up's backlog, drained) have
            all gone to `on_scan`: where the consumer acts on the newest, in the same callback.
        on_state: called with (state, reason) on every change, at the moment it happens.
        stall_timeout_s: no scan for this long means LOST; default `stall_periods` scan
            periods from PP (the daemon brakes sooner on its own; this decides when to reopen).
        backoff_initial_s, backoff_max_s: reopen delays, doubled after each failed attempt
            (a faulted sensor is re-checked on the same schedule).
        status_poll_s: how often II's STAT is checked while streaming; None: only at start-up.
    """

    def __init__(self, url: str, *, on_scan: Callable[[Scan], None],
                 on_scans_read: Callable[[], None] | None = None,
                 on_state: Callable[[LinkState, str], None] | None = None,
                 settings: StreamSettings = StreamSettings(), baudrate: int = DEFAULT_BAUDRATE,
                 answer_timeout_s: float = 1.0, stall_timeout_s: float | None = None,
                 stall_periods: float = STALL_PERIODS,
                 backoff_initial_s: float = 0.5, backoff_max_s: float = 30.0,
                 status_poll_s: float | None = DEFAULT_STATUS_POLL_S) -> None:
        if status_poll_s is not None and not status_poll_s > 0:
            raise ValueError(f"status_poll_s must be positive or None, got {status_poll_s}")
        self._url = url
        self._on_scan = on_scan
        self._on_scans_read = on_scans_read
        self._on_state = on_state
        self._settings = settings
        self._baudrate = baudrate
        self._answer_timeout_s = answer_timeout_s
        self._stall_timeout_s = stall_timeout_s
        self._stall_periods = stall_periods
        self._backoff_initial_s = backoff_initial_s
        self._backoff_max_s = backoff_max_s
        self._status_poll_s = status_poll_s
        self._base = HokuyoCounters()
        self._link: Link | None = None
        self._fault = _RateLimitedLog("lidar at %s reports a fault: %s", url)
        self._unknown = _RateLimitedLog("lidar at %s: sensor status unknown: %s", url)
        self.state = LinkState.LOST  # until run() starts
        self.reason = ""
        self.version: dict[str, str] = {}
        self.params: LidarParams | None = None

    @property
    def counters(self) -> HokuyoCounters:
        return _counters(self._base, self._link)

    def _set_state(self, state: LinkState, reason: str) -> None:
        if state is self.state:
            return
        self.state = state
        self.reason = reason
        if self._on_state is not None:
            try:
                self._on_state(state, reason)
            except Exception:  # a consumer bug must not stop the supervisor
                _LOGGER.exception("on_state callback failed")

    def _link_lost(self, reason: str) -> None:
        _LOGGER.debug("link lost: %s", reason)
        link = self._link
        faulted = link is not None and link.fault is not None
        self._set_state(LinkState.FAULT if faulted else LinkState.LOST, reason)

    async def run(self) -> None:
        """Stream until cancelled; on cancel, send QT if the link is up and close the port."""
        backoff_s = self._backoff_initial_s
        failures = 0  # failed attempts since scans last flowed: the first one is a WARNING
        reason = "starting"
        while True:
            # A faulted sensor stays FAULT through its re-checks: no CONNECTING in between.
            if self.state is not LinkState.FAULT:
                self._set_state(LinkState.CONNECTING, reason)
            try:
                link = await self._stream_once()
                self._fault.ended("lidar at %s reports no fault any more after %d checks "
                                  "in %.1f s")
                reason = await link.wait_lost()
                if link.fault is not None:
                    self._fault.seen(repr(link.fault), f"STAT {link.fault!r}")
                else:
                    _LOGGER.warning("lidar link lost: %s", reason)
                # The loss opens a new reconnect cycle and was its WARNING: retries are DEBUG.
                failures, backoff_s = 1, self._backoff_initial_s
            except SensorFaultError as err:
                reason = str(err)
                self._fault.seen(repr(err.stat), f"STAT {err.stat!r}")
                self._set_state(LinkState.FAULT, reason)
            except DriverError as err:
                reason = str(err)
                _LOGGER.log(logging.WARNING if failures == 0 else logging.DEBUG,
                            "lidar at %s unavailable: %s", self._url, reason)
                failures += 1
                self._set_state(LinkState.LOST, reason)
            finally:
                await self._drop_link()
            await asyncio.sleep(backoff_s)
            backoff_s = min(backoff_s * 2.0, self._backoff_max_s)
            self._base = dataclasses.replace(self._base, reopens=self._base.reopens + 1)

    async def _stream_once(self) -> Link:
        link = self._link = await Link.open(self._url, self._baudrate, self._on_scan,
                                             self._link_lost, self._base.scans,
                                             self._on_scans_read)
        self.version, self.params = await link.start(self._settings, self._answer_timeout_s)
        if link.status_unknown:  # II at start-up proved nothing; the stream is judged anyway
            self._unknown.seen(link.status_problem, link.status_problem)
        stall_s = self._stall_timeout_s
        if stall_s is None:
            stall_s = self._stall_periods * self.params.scan_period_s * (self._settings.interval + 1)
        link.watch(stall_s)
        if self._status_poll_s is not None:
            link.poll_status(self._status_poll_s, self._answer_timeout_s,
                             lambda stat: self._status_checked(link, stat))
        _LOGGER.info("lidar %s streaming from %s", self.params.model, self._url)
        self._set_state(LinkState.STREAMING, f"{self.params.model} at {self._url}")
        return link

    def _status_checked(self, link: Link, stat: str | None) -> None:
        """After each II while streaming (`Link.poll_status`; a faulted STAT has given the
        link up already): an unknown status is logged rate-limited, a known one ends that."""
        if stat is None:
            self._unknown.seen(link.status_problem, link.status_problem)
        else:
            self._unknown.ended("lidar at %s: sensor status known again after %d "
                                "unanswered checks in %.1f s")

    async def _drop_link(self) -> None:
        link, self._link = self._link, None
        if link is not None:
            self._base = _counters(self._base, link)
            await link.close()


class _RateLimitedLog:
    """One WARNING when a condition starts, then at most one every `_FAULT_LOG_INTERVAL_S`
    (or when its text changes) while it lasts; DEBUG in between; INFO when it ends."""

    def __init__(self, message: str, url: str) -> None:
        self._message = message  # "%s" placeholders: the url, then the detail
        self._url = url
        self._since_s: float | None = None
        self._logged_s = 0.0
        self._key = ""
        self.count = 0  # occurrences in the current episode

    def seen(self, key: str, detail: str) -> None:
        now = time.monotonic()
        self.count += 1
        if self._since_s is None:
            self._since_s = self._logged_s = now
            self.count = 1
            _LOGGER.warning(self._message, self._url, detail)
        elif key != self._key or now - self._logged_s >= _FAULT_LOG_INTERVAL_S:
            self._logged_s = now
            _LOGGER.warning(self._message + " (%d times in %.0f s)", self._url, detail,
                            self.count, now - self._since_s)
        else:
            _LOGGER.debug(self._message, self._url, detail)
        self._key = key

    def ended(self, message: str) -> None:
        """`message` takes the url, the count and the seconds the episode lasted."""
        if self._since_s is None:
            return
        _LOGGER.info(message, self._url, self.count, time.monotonic() - self._since_s)
        self._since_s = None
        self.count = 0


__all__ = [
    "DEFAULT_BAUDRATE", "DEFAULT_STATUS_POLL_S", "HEALTHY_STATUS_PREFIXES", "Hokuyo",
    "HokuyoCounters", "HokuyoSession", "LinkState", "SensorFaultError", "StreamSettings",
    "status_is_healthy",
]
