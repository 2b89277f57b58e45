"""The VESC serial protocol, sans I/O: framing, CRC, and the typed messages of `vesc_messages`.

A frame on the wire (bldc `comm/packet.c`; docs/design/protocols.md#vesc-framing):

    short, payload 1..255 bytes:
    +------+--------+---------------------+-----------+------+
    | 0x02 | len u8 | payload (len bytes) | CRC16 u16 | 0x03 |
    +------+--------+---------------------+-----------+------+

    long, payload 256..max_payload bytes:
    +------+----------+---------------------+-----------+------+
    | 0x03 | len u16  | payload (len bytes) | CRC16 u16 | 0x03 |
    +------+----------+---------------------+-----------+------+

    payload = COMM id u8 + arguments (big-endian); CRC16 = CRC-16/XMODEM of the payload only,
    `binascii.crc_hqx(payload, 0)`, high byte first.

0x04 (24-bit length) frames exist in the firmware source but stock builds, whose payload cap is
512, do not compile them in; like them, `FrameDecoder` treats 0x04 as an ordinary garbage byte.

What this module owns: turning payloads into frames (`frame`, `encode`), frames back into
payloads (`FrameDecoder`), payloads into typed messages for either side of the link
(`parse_reply` on the host, `parse_command` on the device), and GET_VALUES into `Telemetry`
(`to_telemetry`). It must not touch ports, clocks or asyncio: `drivers.vesc_link` and
`drivers.emulated.vesc` do the I/O around it.

Error policy: `FrameDecoder.feed` never raises. Corrupt input is skipped the way the firmware's
`try_decode_packet` does it, one byte at a time until a valid frame starts, and counted
(`crc_errors`, `framing_errors`, `skipped_bytes`, `resyncs`). `parse_reply` / `parse_command`
raise `drivers.errors.FramingError` for a payload they cannot decode; building a message with an
out-of-range argument raises `ValueError`.
"""

from __future__ import annotations

import binascii
import math
import struct
from enum import IntEnum

from drivers.errors import FramingError
from drivers.types import Telemetry
from drivers.vesc_messages import (
    COMMANDS,
    FIRST_MODERN_FIRMWARE,
    LEGACY_VALUES_LENGTH,
    MODERN_VALUES_LENGTHS,
    TIMEOUT_RESETTING,
    Alive,
    Command,
    CommId,
    Firmware,
    FwVersion,
    FwVersionRequest,
    GetValuesRequest,
    Reply,
    SetCurrent,
    SetCurrentBrake,
    SetDuty,
    SetRpm,
    SetServoPos,
    Values,
    comm_id_from_wire,
    is_legacy,
    values_length,
    wire_id,
)

__all__ = [
    "COMMANDS",
    "END",
    "FIRST_MODERN_FIRMWARE",
    "LEGACY_VALUES_LENGTH",
    "MODERN_VALUES_LENGTHS",
    "TIMEOUT_RESETTING",
    "Alive",
    "CommId",
    "Command",
    "Firmware",
    "FrameDecoder",
    "FwVersion",
    "FwVersionRequest",
    "GetValuesRequest",
    "Reply",
    "SetCurrent",
    "SetCurrentBrake",
    "SetDuty",
    "SetRpm",
    "SetServoPos",
    "Start",
    "Values",
    "comm_id_from_wire",
    "crc16",
    "encode",
    "frame",
    "is_legacy",
    "parse_command",
    "parse_reply",
    "to_telemetry",
    "values_length",
    "wire_id",
]


class Start(IntEnum):
    """Frame start bytes."""

    SHORT = 0x02  # 1-byte length, payload 1..255
    LONG = 0x03  # 2-byte length, payload 255..65535


END = 0x03  # the last byte of every frame


# PACKET_MAX_PL_LEN in bldc `comm/packet.h`: the firmware refuses longer payloads.
DEFAULT_MAX_PAYLOAD = 512
_SHORT_MAX = 255
# Start, length and CRC + end around the payload.
_SHORT_OVERHEAD = 1 + 1 + 3
_LONG_OVERHEAD = 1 + 2 + 3
# Plain ints and a compiled layout: every command of every scan is framed here.
_SHORT, _LONG = int(Start.SHORT), int(Start.LONG)
_TAIL = struct.Struct(">HB")  # CRC, end byte


def crc16(payload: bytes) -> int:
    """CRC-16/XMODEM (poly 0x1021, init 0, no reflection), as bldc `util/crc.c` computes it."""
    return binascii.crc_hqx(payload, 0)


def frame(payload: bytes, max_payload: int = DEFAULT_MAX_PAYLOAD) -> bytes:
    """Wrap one payload in a frame: short form up to 255 bytes, long form above.

    Raises:
        ValueError: the payload is empty or longer than `max_payload`.
    """
    n = len(payload)
    if not 1 <= n <= max_payload:
        raise ValueError(f"payload of {n} bytes, the VESC takes 1..{max_payload}")
    head = bytes((_SHORT, n)) if n <= _SHORT_MAX else struct.pack(">BH", _LONG, n)
    return head + payload + _TAIL.pack(crc16(payload), END)


def encode(message: Command | Reply, firmware: Firmware) -> bytes:
    """The frame carrying `message`, with the COMM ids and layout `firmware` expects.

    Raises:
        ValueError: the message does not exist on that firmware or a value does not fit.
    """
    return frame(message.to_bytes(firmware))


def parse_reply(payload: bytes, firmware: Firmware | None) -> Reply:
    """Decode a payload the VESC sent. `firmware` may be None only for FW_VERSION.

    Raises:
        FramingError: not a reply we know, a bad length, or GET_VALUES before the firmware
            is known.
    """
    if payload[:1] == bytes([CommId.FW_VERSION]):
        return FwVersion.from_bytes(payload)
    if payload[:1] == bytes([CommId.GET_VALUES]):
        if firmware is None:
            raise FramingError("GET_VALUES reply before the firmware version is known")
        return Values.from_bytes(payload, firmware)
    raise FramingError(f"unexpected reply id {payload[:1].hex() or 'none'} ({len(payload)} bytes)")


def parse_command(payload: bytes, firmware: Firmware) -> Command:
    """Decode a payload the host sent to a VESC running `firmware` (the device side).

    Raises:
        FramingError: an empty payload, an id we do not emulate, a bad length or argument.
    """
    if not payload:
        raise FramingError("empty payload")
    comm = comm_id_from_wire(payload[0], firmware)
    cls = COMMANDS.get(comm)
    if cls is None:
        raise FramingError(f"{comm.name} is not a command this codec decodes")
    return cls.from_bytes(payload, firmware)


def to_telemetry(values: Values, host_time_s: float) -> Telemetry:
    """A GET_VALUES reply as `Telemetry`, received at `host_time_s` (time.monotonic()).

    On the pre-3.07 layout the FET temperature is the hottest of the six MOSFET readings, and
    the motor temperature, which that firmware does not report, is NaN.
    """
    mosfets = [t for t in (values.temp_mos1_c, values.temp_mos2_c, values.temp_mos3_c, values.temp_mos4_c,
                           values.temp_mos5_c, values.temp_mos6_c) if t is not None]
    fet = values.temp_fet_c if values.temp_fet_c is not None else max(mosfets, default=math.nan)
    return Telemetry(
        erpm=values.erpm, duty=values.duty, input_voltage_v=values.input_voltage_v,
        motor_current_a=values.motor_current_a, input_current_a=values.input_current_a,
        fet_temp_c=fet, motor_temp_c=math.nan if values.temp_motor_c is None else values.temp_motor_c,
        fault_code=values.fault_code, tachometer=values.tachometer, tachometer_abs=values.tachometer_abs,
        host_time_s=host_time_s,
    )


class FrameDecoder:
    """Incremental frame splitter: feed bytes in any chunking, get whole payloads out.

    The buffer never holds more than one frame's worth of bytes (`max_payload` + 6) after
    `feed` returns: anything that cannot start a valid frame is dropped, one byte at a time,
    as the firmware does, so the frames hidden behind a false start are still found.

    Counters (cumulative, also across `reset`):
        frames: valid frames returned.
        crc_errors: complete frames whose CRC did not match.
        framing_errors: false starts: zero or oversized length, a long frame under 255 bytes,
            a wrong end byte.
        skipped_bytes: bytes dropped, garbage or the first byte of a bad frame.
        resyncs: runs of dropped bytes (how often the stream lost and regained sync).

    Known limit: a false start with a large length field holds later frames back until enough
    bytes have arrived to reject it (at most `max_payload` + 6 bytes); the firmware has a
    receive timeout for this, which a sans-I/O codec leaves to its caller (`reset`).
    """

    def __init__(self, max_payload: int = DEFAULT_MAX_PAYLOAD) -> None:
        if not 1 <= max_payload <= 0xFFFF:
            raise ValueError(f"max_payload must be within 1..65535, got {max_payload}")
        self.max_payload = max_payload
        self._buf = bytearray()
        self._in_sync = True
        self.frames = 0
        self.crc_errors = 0
        self.framing_errors = 0
        self.skipped_bytes = 0
        self.resyncs = 0

    @property
    def buffered(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def reset(self) -> None:
        """Drop a partial frame (a new connection, or a receive timeout); it counts as skipped."""
        self._skip(len(self._buf), 0)
        del self._buf[:]

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the payloads of every frame they complete, in order."""
        self._buf += data
        buf = self._buf
        payloads: list[bytes] = []
        pos = 0
        while pos < len(buf):
            start = buf[pos]
            if start not in (Start.SHORT, Start.LONG):
                pos = self._skip(1, pos)
                continue
            if start == Start.SHORT:
                header, overhead = 2, _SHORT_OVERHEAD
                if len(buf) - pos < header:
                    break
                n = buf[pos + 1]
                bad_length = n == 0 or n > self.max_payload
            else:
                header, overhead = 3, _LONG_OVERHEAD
                if len(buf) - pos < header:
                    break
                n = (buf[pos + 1] << 8) | buf[pos + 2]
                # The firmware rejects long frames under 255 bytes (bldc `try_decode_packet`).
                bad_length = n < _SHORT_MAX or n > self.max_payload
            if bad_length:
                self.framing_errors += 1
                pos = self._skip(1, pos)
                continue
            end = pos + overhead + n
            if len(buf) < end:
                break
            if buf[end - 1] != END:
                self.framing_errors += 1
                pos = self._skip(1, pos)
                continue
            payload = bytes(buf[pos + header : pos + header + n])
            if (buf[end - 3] << 8 | buf[end - 2]) != crc16(payload):
                self.crc_errors += 1
                pos = self._skip(1, pos)
                continue
            payloads.append(payload)
            self.frames += 1
            self._in_sync = True
            pos = end
        del buf[:pos]
        return payloads

    def _skip(self, count: int, pos: int) -> int:
        if count:
            self.skipped_bytes += count
            if self._in_sync:
                self.resyncs += 1
                self._in_sync = False
        return pos + count
