"""An emulated Hokuyo: the sensor side of SCIP 2.0 as an asyncio.Protocol, with fault injection.

Serve it with `ports.PtyPort` (a pyserial path) or `ports.TcpPort` (a `socket://` URL). It
answers SCIP2.0, VV, PP, II, BM, QT, RS, TM0/1/2, GD/GS/GE and MD/MS/ME with the values of a
model from `drivers.hokuyo_models`, keeps a 24-bit millisecond timer that wraps (its start
value is settable), and streams scans at the model's rate on loop timers (`loop.call_at` on
an absolute schedule, so the cadence does not drift). Ranges come from a caller's
`source(sensor_time_s) -> ndarray` of metres for every step AMIN..AMAX, read as ROS REP 117
reads a range: a finite value is a distance, `+inf` no echo, `-inf` too near, NaN an error. A
distance beyond DMAX is sent as no echo and one inside DMIN as too near. Each class goes on
the wire as the model's own code (`drivers.hokuyo_models.WIRE_CODES`), so the host decodes
exactly what it would from the real sensor.

A URG-04LX starts in SCIP 1.1, as the real one does at power-up: it answers every command but
`SCIP2.0` with the 1.1 refusal `E`. A lost connection (`PtyPort.unplug`, `TcpPort.drop_client`)
stops the stream and counts as a power cycle; a stream survives the host merely closing its
end of a pty, as a real USB sensor's does.

Bytes come from `drivers.scip_encode`, so they are correct; the fault methods below damage
them on purpose, replace steps by error codes (`drop_points`: a blinded, dirty or interfered
sensor) or every step by too-near codes (`cover_window`: tape or a hand over the window), or
(`inject_sensor_fault`) keep them perfect while II's STAT line reports a fault, as a sensor
whose self-test failed would. This module owns no port: moving bytes is
`ports`' job.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from drivers.hokuyo_models import MODELS, STARTS_IN_SCIP1, WIRE_CODES
from drivers.scip import TIMER_MODULUS, LineBuffer
from drivers.scip_encode import (
    Request,
    encode_info_reply,
    encode_legacy_reply,
    encode_number,
    encode_reply,
    encode_scan,
    parse_request,
)
from drivers.types import Beam

RangeSource = Callable[[float], np.ndarray]

# What a source gives for a beam of each class without a range (REP 117's values).
SOURCE_VALUES = {Beam.NO_ECHO: np.inf, Beam.TOO_NEAR: -np.inf, Beam.ERROR: np.nan}

SYNTHETIC_INTENSITY = 1000  # what ME/GE report for every valid step
# Steps ordered for a cluster's minimum (the sensor reports the nearest of its steps): too
# near is nearest of all, then ranges (mm), then errors, then no echo, which says least.
_KEY_TOO_NEAR = -1
_KEY_ERROR = 1 << 40
_KEY_NO_ECHO = 1 << 41
_MAX_2CHAR_MM = 4095  # MS/GS values are 12 bits
_CHAR_WIDTH = {"MD": 3, "MS": 2, "ME": 3, "GD": 3, "GS": 2, "GE": 3}
# II's STAT line on a working sensor. The URG-04LX's is in Hokuyo's wiki
# (docs/design/protocols.md#pp-values);
# which newer model says which of Hokuyo's other "working" texts is UNCONFIRMED (urg_node#6
# saw "sensor is working normally" on a UST-20LX; urg_library's list has "Stable 000 no error").
HEALTHY_STAT = {
    "URG-04LX": "Sensor works well.",
    "UST-10LX": "Stable 000 no error.",
    "UTM-30LX": "sensor is working normally",
}
FAULT_STAT = "Laser malfunction."  # what `inject_sensor_fault` reports unless told otherwise


def source_values(ranges_m: np.ndarray, beams: np.ndarray) -> np.ndarray:
    """A source's array for a `Scan`'s ranges and beam classes: distances where RANGE, and
    `SOURCE_VALUES` elsewhere."""
    out = np.asarray(ranges_m, dtype=np.float64).copy()
    for beam, value in SOURCE_VALUES.items():
        out[beams == beam] = value
    return out


def static_room(model: str = "UST-10LX") -> RangeSource:
    """A 4 m x 3 m box around the sensor (1 m behind it, 3 m ahead, 1.5 m to each side)."""
    params = MODELS[model]
    angles = np.asarray(params.step_angle_rad(np.arange(params.first_step, params.last_step + 1)))
    cos, sin = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        to_x = np.where(cos > 0, 3.0, -1.0) / cos
        to_y = np.where(sin > 0, 1.5, -1.5) / sin
    ranges = np.minimum(np.abs(to_x), np.abs(to_y))
    return lambda _sensor_time_s: ranges


@dataclass(slots=True)
class EmulatorCounters:
    """What the emulator has sent (scan frames include the damaged ones)."""

    replies: int = 0
    scans: int = 0
    corrupted: int = 0
    bad_checksums: int = 0
    truncated: int = 0
    status_frames: int = 0
    garbage_bytes: int = 0
    stalled_scans: int = 0  # scans not sent because of stall()
    # Rotations the event loop was too late for (a loaded host), skipped rather than bunched.
    skipped_rotations: int = 0


@dataclass(slots=True)
class _Stream:
    request: Request
    first_tick_s: float
    remaining: int | None  # None: until QT
    tick: int = 0
    timer: asyncio.TimerHandle | None = None


class EmulatedHokuyo(asyncio.Protocol):
    """The device. `model` is a key of `drivers.hokuyo_models.MODELS`.

    Args:
        source: ranges in metres for steps AMIN..AMAX at a sensor time; a static room by default.
        timer_start_ms: the 24-bit timer's value at the first connection (set it near 2**24
            to test the wrap).
        seed: seeds the random faults (dropped points, garbage bursts).
        phase_s: None, or scans on a fixed grid of the loop's clock, at times phase_s modulo
            the scan period (so two emulators half a period apart never send at once).
    """

    def __init__(self, model: str = "UST-10LX", *, source: RangeSource | None = None,
                 timer_start_ms: int = 0, seed: int = 0, phase_s: float | None = None) -> None:
        self.model = model
        self.params = MODELS[model]
        self.counters = EmulatorCounters()
        self.requests: list[str] = []  # every command line received, in order
        self._source = source or static_room(model)
        self._timer_start_ms = timer_start_ms % TIMER_MODULUS
        self._phase_s = phase_s
        self._epoch_s: float | None = None
        self._rng = np.random.default_rng(seed)
        self._lines = LineBuffer()
        self._transport: asyncio.Transport | None = None
        self._stream: _Stream | None = None
        self._scip1 = model in STARTS_IN_SCIP1
        self._laser_on = False
        self._tm_mode = False
        self.healthy_stat = HEALTHY_STAT.get(model, HEALTHY_STAT["URG-04LX"])
        # faults
        self.clear_faults()

    # --- fault injection (each affects scan frames of MD/MS/ME streams) ---------------------

    def clear_faults(self) -> None:
        """End every injected fault: the sensor streams healthy scans and reports itself
        healthy in II again."""
        self._corrupt_next = 0
        self._bad_sum_next = 0
        self._bad_sum_until_s = 0.0
        self._truncate_next = 0
        self._status_next: tuple[str, int] | None = None
        self._stalled = False
        self._frozen_ms: int | None = None
        self._freeze = False
        self._drop_fraction = 0.0
        self._covered = False
        self.health = self.healthy_stat  # the II STAT line
        self._ignore_ii = False

    def corrupt_frames(self, count: int = 1) -> None:
        """Change one data character in each of the next `count` scans: their sums fail."""
        self._corrupt_next += count

    def bad_checksums(self, count: int = 0, *, duration_s: float = 0.0) -> None:
        """Send a wrong data-line sum in the next `count` scans and/or for `duration_s`."""
        self._bad_sum_next += count
        if duration_s:
            self._bad_sum_until_s = self._now() + duration_s

    def truncate_frames(self, count: int = 1) -> None:
        """Send only the first half of each of the next `count` scans, without its end."""
        self._truncate_next += count

    def stall(self) -> None:
        """Keep the connection but stop sending scans (the stream keeps its schedule)."""
        self._stalled = True

    def resume(self) -> None:
        """Undo `stall()`."""
        self._stalled = False

    def inject_status(self, status: str, count: int = 1) -> None:
        """Replace the next `count` scans by status-only blocks, e.g. `0M` unstable, `01`
        laser malfunction, `50` hardware trouble."""
        self._status_next = (status, count)

    def set_health(self, stat: str | None = None) -> None:
        """The text of II's STAT line (a hardware fault shows there first); None: healthy."""
        self.health = self.healthy_stat if stat is None else stat

    def inject_sensor_fault(self, stat: str = FAULT_STAT) -> None:
        """Make II's STAT report a fault while the scans stay perfect: only a driver that asks
        the sensor how it is (II) can tell. `clear_faults()` or `set_health()` ends it."""
        self.set_health(stat)

    def ignore_status_requests(self, ignore: bool = True) -> None:
        """Leave II unanswered (a sensor that cannot tell how it is); everything else works."""
        self._ignore_ii = ignore

    def freeze_timestamp(self, frozen: bool = True) -> None:
        """Repeat the last scan's timestamp in every scan while frozen."""
        self._freeze = frozen
        if not frozen:
            self._frozen_ms = None

    def drop_points(self, fraction: float) -> None:
        """Replace this fraction of each scan's steps, chosen at random, by error codes."""
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"fraction must be within 0..1, not {fraction}")
        self._drop_fraction = fraction

    def cover_window(self, covered: bool = True) -> None:
        """Send every step as too near (the model's code for it, or an error code where it has
        none), as tape or a hand over the window makes the sensor do."""
        self._covered = covered

    def send_garbage(self, size: int) -> None:
        """Send `size` random bytes now, between two frames."""
        if self._transport is not None:
            self._transport.write(self._rng.integers(0, 256, size, dtype=np.uint8).tobytes())
            self.counters.garbage_bytes += size

    # --- asyncio.Protocol -------------------------------------------------------------------

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self._transport = transport
        if self._epoch_s is None:
            self._epoch_s = asyncio.get_running_loop().time()

    def data_received(self, data: bytes) -> None:
        self._lines.feed(data)
        if self._lines.overflowed:  # a host talking nonsense: forget it, as the sensor would
            self._lines.overflowed = False
        while (line := self._lines.next_line()) is not None:
            if line:
                self._answer(line)

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None
        self._stop_stream()
        self._laser_on = False
        self._tm_mode = False
        self._lines.clear()
        self._scip1 = self.model in STARTS_IN_SCIP1  # unplugging power-cycles the sensor

    # --- time -------------------------------------------------------------------------------

    def _now(self) -> float:
        return asyncio.get_running_loop().time()

    @property
    def next_scan_due_s(self) -> float | None:
        """When the stream's next rotation is due on the loop's clock (None: no stream)."""
        stream = self._stream
        if stream is None:
            return None
        return stream.first_tick_s + stream.tick * self.params.scan_period_s

    def _timer_ms(self, at_s: float) -> int:
        assert self._epoch_s is not None
        return (self._timer_start_ms + int((at_s - self._epoch_s) * 1000.0)) % TIMER_MODULUS

    def _reset_timer(self) -> None:
        self._epoch_s = self._now()
        self._timer_start_ms = 0

    # --- commands ---------------------------------------------------------------------------

    def _send(self, data: bytes) -> None:
        if self._transport is not None:
            self._transport.write(data)

    def _reply(self, echo: str, status: str, lines: tuple[bytes, ...] = ()) -> None:
        self.counters.replies += 1
        self._send(encode_reply(echo, status, lines))

    def _answer(self, raw: bytes) -> None:
        text = raw.decode("latin-1")
        self.requests.append(text)
        req = parse_request(raw)
        if self._scip1:
            if text == "SCIP2.0":
                self._scip1 = False
                self._send(encode_legacy_reply(text, "0"))
            else:
                self._send(encode_legacy_reply(text, "E"))
            return
        if req is None:
            self._reply(text, "0E")  # undefined command
        elif not req.tag_ok:
            self._reply(text, "0G" if len(req.tag or "") > 17 else "0H")
        elif self._tm_mode and not req.command.startswith("TM"):
            self._reply(text, "0E")  # time-adjust mode refuses everything else
        else:
            handler = self._HANDLERS.get(req.command[:2], EmulatedHokuyo._undefined)
            handler(self, req)

    def _undefined(self, req: Request) -> None:
        self._reply(req.line, "0E")

    def _info(self, req: Request) -> None:
        if req.command == "II" and self._ignore_ii:
            return
        params = self.params
        info = {
            "VV": {"VEND": "Hokuyo Automatic Co.,Ltd.", "PROD": self.model,
                   "FIRM": "1.0.0(emulated)", "PROT": "SCIP 2.0", "SERI": "H0000001"},
            "PP": {"MODL": params.model, "DMIN": str(round(params.range_min_m * 1000)),
                   "DMAX": str(round(params.range_max_m * 1000)), "ARES": str(params.steps_per_rev),
                   "AMIN": str(params.first_step), "AMAX": str(params.last_step),
                   "AFRT": str(params.front_step), "SCAN": str(params.scan_rpm)},
            "II": {"MODL": params.model, "LASR": "ON" if self._laser_on else "OFF",
                   "SCSP": f"{params.scan_rpm}[rpm]",
                   "MESM": "Measuring by Normal Mode" if self._stream else "IDLE",
                   "SBPS": "USB only", "TIME": f"{self._timer_ms(self._now()):06X}",
                   "STAT": self.health},
        }[req.command]
        self.counters.replies += 1
        self._send(encode_info_reply(req.line, info))

    def _bm(self, req: Request) -> None:
        status = "02" if self._laser_on else "00"
        self._laser_on = True
        self._reply(req.line, status)

    def _qt(self, req: Request) -> None:
        self._stop_stream()
        self._laser_on = False
        self._reply(req.line, "00")

    def _rs(self, req: Request) -> None:
        self._stop_stream()
        self._laser_on = False
        self._reset_timer()
        self._reply(req.line, "00")

    def _tm(self, req: Request) -> None:
        mode = req.command[2]
        if mode == "0":
            status = "02" if self._tm_mode else "00"
            self._stop_stream()
            self._laser_on, self._tm_mode = False, True
        elif mode == "1":
            if self._tm_mode:
                self._reply(req.line, "00", (encode_number(self._timer_ms(self._now()), 4),))
                return
            status = "04"
        else:
            status = "00" if self._tm_mode else "03"
            self._tm_mode = False
        self._reply(req.line, status)

    def _check_steps(self, req: Request) -> str | None:
        """The error status for a scan request's fields, or None if they are acceptable."""
        if req.start is None or req.end is None or req.cluster is None:
            return "0C"  # insufficient parameters
        if req.end > self.params.last_step:
            return "04"
        if req.end < req.start:
            return "05"
        return None

    def _gd(self, req: Request) -> None:
        error = self._check_steps(req) or (None if self._laser_on else "10")
        if error is not None or req.interval is not None:
            self._reply(req.line, error or "0C")  # 0C: MD-style fields on a GD
            return
        now = self._now()
        self._send(self._encode_scan(req, req.line, now))

    def _md(self, req: Request) -> None:
        error = self._check_steps(req) or (None if req.scans is not None else "0C")
        if error is not None:
            self._reply(req.line, error)
            return
        self._stop_stream()
        self._laser_on = True
        self._reply(req.line, "00")
        period = self.params.scan_period_s
        assert req.scans is not None
        # The first scan goes out one rotation after the request, as the mirror comes round
        # (or the next time on the grid after that).
        first = self._now() + period
        if self._phase_s is not None:
            first = self._phase_s + math.ceil((first - self._phase_s) / period) * period
        self._stream = _Stream(req, first, req.scans or None)
        self._schedule()

    _HANDLERS: ClassVar[Mapping[str, Callable[[EmulatedHokuyo, Request], None]]] = {
        "VV": _info, "PP": _info, "II": _info, "BM": _bm, "QT": _qt, "RS": _rs,
        "TM": _tm, "GD": _gd, "GS": _gd, "GE": _gd, "MD": _md, "MS": _md, "ME": _md,
    }

    # --- streaming --------------------------------------------------------------------------

    def _stop_stream(self) -> None:
        if self._stream is not None and self._stream.timer is not None:
            self._stream.timer.cancel()
        self._stream = None

    def _schedule(self) -> None:
        stream = self._stream
        assert stream is not None
        loop = asyncio.get_running_loop()
        at = stream.first_tick_s + stream.tick * self.params.scan_period_s
        stream.timer = loop.call_at(at, self._tick)

    def _tick(self) -> None:
        stream = self._stream
        assert stream is not None
        period = self.params.scan_period_s
        # A late loop skips the rotations it missed instead of bunching scans together.
        now_tick = int((self._now() - stream.first_tick_s) / period)
        if now_tick > stream.tick:
            self.counters.skipped_rotations += now_tick - stream.tick
            stream.tick = now_tick
        due = stream.first_tick_s + stream.tick * period
        req = stream.request
        assert req.interval is not None
        send = stream.tick % (req.interval + 1) == 0
        stream.tick += 1
        if send:
            if stream.remaining is not None:
                stream.remaining -= 1
            self._send_stream_scan(stream, due)
            if stream.remaining == 0:
                self._stop_stream()
                self._laser_on = False  # MD switches the laser off after its last scan
                return
        self._schedule()

    def _send_stream_scan(self, stream: _Stream, at_s: float) -> None:
        req = stream.request
        echo = req.line[:13] + f"{stream.remaining or 0:02d}" + req.line[15:]
        if self._stalled:
            self.counters.stalled_scans += 1
            return
        if self._status_next is not None:
            status, count = self._status_next
            self._status_next = (status, count - 1) if count > 1 else None
            self.counters.status_frames += 1
            self._reply(echo, status)
            return
        self._send(self._damage(self._encode_scan(req, echo, at_s)))

    def _encode_scan(self, req: Request, echo: str, at_s: float) -> bytes:
        assert req.start is not None and req.end is not None and req.cluster is not None
        params = self.params
        width = _CHAR_WIDTH[req.command]
        ranges = np.asarray(self._source(self._timer_ms(at_s) / 1000.0), dtype=np.float64)
        if ranges.shape != (params.step_count,):
            raise ValueError(f"source gave {ranges.shape} ranges, expected ({params.step_count},)")
        # Steps from 0 up to AMIN exist in requests but never measure: errors.
        keys = np.full(params.last_step + 1, _KEY_ERROR, dtype=np.int64)
        keys[params.first_step:] = self._step_keys(ranges)
        if self._drop_fraction:
            dropped = self._rng.random(ranges.size) < self._drop_fraction
            keys[params.first_step:][dropped] = _KEY_ERROR
        if self._covered:
            keys[:] = _KEY_TOO_NEAR
        wanted = keys[req.start:req.end + 1]
        grouped = np.minimum.reduceat(wanted, np.arange(0, wanted.size, max(req.cluster, 1)))
        values = self._wire_values(grouped, width)
        stamp = self._timer_ms(at_s)
        if self._freeze:
            stamp = self._frozen_ms if self._frozen_ms is not None else stamp
            self._frozen_ms = stamp
        intensities = None
        if req.command in ("ME", "GE"):
            intensities = np.where((grouped >= 0) & (grouped < _KEY_ERROR), SYNTHETIC_INTENSITY, 0)
        self.counters.scans += 1
        status = "00" if req.command[0] == "G" else "99"
        return encode_scan(echo, stamp, values, width=width, status=status,
                           intensities=intensities)

    def _step_keys(self, ranges: np.ndarray) -> np.ndarray:
        """Each step's cluster key (see `_KEY_*`): millimetres for a range."""
        params = self.params
        with np.errstate(invalid="ignore"):
            mm = np.rint(ranges * 1000.0)
            near = mm < params.range_min_m * 1000.0  # -inf too
            far = mm > params.range_max_m * 1000.0  # +inf too
        keys = np.where(near, _KEY_TOO_NEAR, np.where(far, _KEY_NO_ECHO, _KEY_ERROR))
        measured = ~(near | far | np.isnan(mm))
        keys[measured] = mm[measured]
        return keys

    def _wire_values(self, keys: np.ndarray, width: int) -> np.ndarray:
        """The values to send for cluster keys, in the model's codes; anything the width
        cannot carry (a range or code above 4095 in MS) is sent as the model's error code."""
        codes = WIRE_CODES[self.model]
        values = np.where(keys == _KEY_TOO_NEAR, codes[Beam.TOO_NEAR],
                          np.where(keys == _KEY_NO_ECHO, codes[Beam.NO_ECHO],
                                   np.where(keys == _KEY_ERROR, codes[Beam.ERROR], keys)))
        if width == 2:
            values = np.where(values > _MAX_2CHAR_MM, codes[Beam.ERROR], values)
        return values

    def _damage(self, frame: bytes) -> bytes:
        """Apply whichever faults are armed to one scan frame."""
        lines = frame.split(b"\n")  # echo, status, timestamp, data..., "", ""
        if self._corrupt_next:
            self._corrupt_next -= 1
            self.counters.corrupted += 1
            data = bytearray(lines[3])
            data[0] = 0x30 + ((data[0] - 0x30 + 1) & 0x3F)  # a different digit: the sum fails
            lines[3] = bytes(data)
        if self._bad_sum_next or self._now() < self._bad_sum_until_s:
            self._bad_sum_next = max(0, self._bad_sum_next - 1)
            self.counters.bad_checksums += 1
            data = bytearray(lines[3])
            data[-1] = 0x30 + ((data[-1] - 0x30 + 1) & 0x3F)
            lines[3] = bytes(data)
        frame = b"\n".join(lines)
        if self._truncate_next:
            self._truncate_next -= 1
            self.counters.truncated += 1
            frame = frame[: len(frame) // 2]
        return frame
