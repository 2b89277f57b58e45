"""VESC message payloads: COMM ids, the commands we send and the replies we decode.

A payload is what travels inside a frame (see `drivers.vesc` for the framing): one COMM id byte,
then the arguments, big-endian. Each message is a frozen dataclass in SI units with
`to_bytes(firmware)` (payload out) and `from_bytes(payload, firmware)` (payload in); both sides,
the host driver and the emulated VESC, use the same classes. Protocol facts: the VESC sections
of docs/design/protocols.md.

The firmware matters twice:

- COMM ids: firmware 3.07 inserted COMM_SET_HANDBRAKE at 10, so on firmware before 3.07 every id
  from 10 upward is one lower (SET_SERVO_POS is 11 there, ALIVE 29). `CommId` holds the modern
  numbering; `wire_id` / `comm_id_from_wire` translate for a given firmware.
- The GET_VALUES layout: a different 56-byte layout before 3.07, then one that grew with the
  firmware (54 .. 74 bytes); `values_length(firmware)` gives the length a firmware sends.

Tags 3.01-3.06 are not stored anywhere we could read; they are treated as the old numbering and
layout (UNCONFIRMED), which is what the 3.7 commit that shifted the ids implies.

This module owns payload layouts and their validation only: no framing, no CRC, no I/O.
Out-of-range arguments raise `ValueError` when a message is built (never clamped: the limits
belong to the actuation layer), so a malformed command cannot even be constructed; payloads that
cannot be decoded raise `drivers.errors.FramingError`.
"""

from __future__ import annotations

import functools
import math
import struct
from dataclasses import dataclass, fields
from enum import IntEnum
from typing import ClassVar, Self

from drivers.errors import FramingError

Firmware = tuple[int, int]
"""A firmware version as (major, minor): 5.03 is (5, 3), 3.40 is (3, 40)."""

# The first firmware with COMM_SET_HANDBRAKE at 10 and the modern GET_VALUES layout.
FIRST_MODERN_FIRMWARE: Firmware = (3, 7)


class CommId(IntEnum):
    """COMM_PACKET_ID values as firmware 3.07 and later number them (bldc `datatypes.h`)."""

    FW_VERSION = 0
    GET_VALUES = 4
    SET_DUTY = 5
    SET_CURRENT = 6
    SET_CURRENT_BRAKE = 7
    SET_RPM = 8
    SET_POS = 9
    SET_HANDBRAKE = 10
    SET_DETECT = 11
    SET_SERVO_POS = 12
    REBOOT = 29
    ALIVE = 30
    FORWARD_CAN = 34
    GET_VALUES_SELECTIVE = 50


def is_legacy(firmware: Firmware) -> bool:
    """True for firmware before 3.07: shifted ids from 10 upward and the old GET_VALUES layout."""
    return firmware < FIRST_MODERN_FIRMWARE


def wire_id(comm: CommId, firmware: Firmware) -> int:
    """The id byte `firmware` expects for `comm`.

    Raises:
        ValueError: `comm` does not exist on that firmware (SET_HANDBRAKE before 3.07).
    """
    if not is_legacy(firmware) or comm < CommId.SET_HANDBRAKE:
        return int(comm)
    if comm == CommId.SET_HANDBRAKE:
        raise ValueError(f"{comm.name} does not exist on firmware {firmware[0]}.{firmware[1]:02d}")
    return int(comm) - 1


def comm_id_from_wire(byte: int, firmware: Firmware) -> CommId:
    """The `CommId` of an id byte sent by or to `firmware`.

    Raises:
        FramingError: the byte is no id we know.
    """
    modern = byte + 1 if is_legacy(firmware) and byte >= CommId.SET_HANDBRAKE else byte
    try:
        return CommId(modern)
    except ValueError as err:
        raise FramingError(f"unknown COMM id {byte}") from err


def _pack(fmt: str, raw: int, name: str) -> bytes:
    try:
        return struct.pack(">" + fmt, raw)
    except struct.error as err:
        raise ValueError(f"{name}={raw} does not fit the wire type {fmt!r}") from err


def _scaled(value: float, scale: float, name: str) -> int:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return round(value * scale)


def _check_range(name: str, value: float, low: float, high: float) -> None:
    # `not (low <= v <= high)` also rejects NaN.
    if not low <= value <= high:
        raise ValueError(f"{name} must be within {low}..{high}, got {value}")


def _check_id(payload: bytes, comm: CommId, firmware: Firmware, size: int) -> None:
    if not payload or payload[0] != wire_id(comm, firmware):
        raise FramingError(f"not a {comm.name} payload: {payload[:1].hex()}")
    if len(payload) != size:
        raise FramingError(f"{comm.name} payload of {len(payload)} bytes, expected {size}")


# --- commands (host to VESC) -----------------------------------------------------------------


# A command's layout, worked out once per class: every motor command of every scan is built and
# encoded on the daemon's hot path, where `dataclasses.fields` and a format string per call were
# most of the cost.
@functools.cache
def _argument(cls: type[_Command]) -> tuple[str, float, float] | None:
    """(field name, lowest, highest accepted value), or None for a command without one."""
    if not cls.FORMAT:
        return None
    bits = 8 * struct.calcsize(">" + cls.FORMAT) - 1
    low, high = cls.RANGE or (-(2.0**bits) / cls.SCALE, (2.0**bits - 1) / cls.SCALE)
    return fields(cls)[0].name, low, high  # type: ignore[arg-type]


@functools.cache
def _id_byte(comm: CommId, firmware: Firmware) -> bytes:
    return bytes([wire_id(comm, firmware)])


class _Command:
    """A command: one COMM id byte, then at most one scaled integer argument.

    Subclasses are dataclasses with a single field (or none) and set `COMM`, and for an argument
    `FORMAT` (struct code), `SCALE` (wire integer = round(value x SCALE)) and `RANGE` (the
    accepted values; by default what the wire integer can hold).
    """

    __slots__ = ()
    COMM: ClassVar[CommId]
    FORMAT: ClassVar[str] = ""
    SCALE: ClassVar[float] = 1.0
    RANGE: ClassVar[tuple[float, float] | None] = None

    def __post_init__(self) -> None:
        argument = _argument(type(self))
        if argument is not None:
            name, low, high = argument
            _check_range(name, getattr(self, name), low, high)

    def to_bytes(self, firmware: Firmware) -> bytes:
        head = _id_byte(self.COMM, firmware)
        argument = _argument(type(self))
        if argument is None:
            return head
        name = argument[0]
        raw = _scaled(getattr(self, name), self.SCALE, name)
        return head + _pack(self.FORMAT, raw, name)

    @classmethod
    def from_bytes(cls, payload: bytes, firmware: Firmware) -> Self:
        _check_id(payload, cls.COMM, firmware, 1 + struct.calcsize(">" + cls.FORMAT))
        if not cls.FORMAT:
            return cls()
        (raw,) = struct.unpack_from(">" + cls.FORMAT, payload, 1)
        try:
            return cls(raw / cls.SCALE)  # type: ignore[call-arg]
        except ValueError as err:
            raise FramingError(f"{cls.COMM.name} argument out of range: {err}") from err


@dataclass(frozen=True, slots=True)
class SetDuty(_Command):
    """Duty cycle, -1..1 (rejected outside). Resets the firmware's command timeout.

        +------+---------------------------+
        | 0x05 | int32  round(duty x 1e5)  |
        +------+---------------------------+
    """

    duty: float
    COMM = CommId.SET_DUTY
    FORMAT = "i"
    SCALE = 100_000.0
    RANGE = (-1.0, 1.0)


@dataclass(frozen=True, slots=True)
class SetCurrent(_Command):
    """Motor current in amperes. Resets the command timeout.

        +------+-------------------------------+
        | 0x06 | int32  round(current_a x 1e3) |
        +------+-------------------------------+
    """

    current_a: float
    COMM = CommId.SET_CURRENT
    FORMAT = "i"
    SCALE = 1000.0


@dataclass(frozen=True, slots=True)
class SetCurrentBrake(_Command):
    """Brake current in amperes (its sign has no effect in FOC). Resets the command timeout.

        +------+-------------------------------+
        | 0x07 | int32  round(current_a x 1e3) |
        +------+-------------------------------+
    """

    current_a: float
    COMM = CommId.SET_CURRENT_BRAKE
    FORMAT = "i"
    SCALE = 1000.0


@dataclass(frozen=True, slots=True)
class SetRpm(_Command):
    """Electrical RPM (mechanical RPM x pole pairs), rounded to an integer. Resets the timeout.

        +------+---------------------+
        | 0x08 | int32  round(erpm)  |
        +------+---------------------+
    """

    erpm: float
    COMM = CommId.SET_RPM
    FORMAT = "i"


@dataclass(frozen=True, slots=True)
class SetServoPos(_Command):
    """Servo position 0..1 (rejected outside). Does NOT reset the command timeout.

        +-----------+---------------------------+
        | 0x0c (*)  | int16  round(pos x 1000)  |
        +-----------+---------------------------+
        (*) 0x0b on firmware before 3.07
    """

    pos: float
    COMM = CommId.SET_SERVO_POS
    FORMAT = "h"
    SCALE = 1000.0
    RANGE = (0.0, 1.0)


@dataclass(frozen=True, slots=True)
class Alive(_Command):
    """Keep the last command alive: resets the command timeout without changing it.

        +-----------+
        | 0x1e (*)  |      (*) 0x1d on firmware before 3.07
        +-----------+
    """

    COMM = CommId.ALIVE


@dataclass(frozen=True, slots=True)
class FwVersionRequest(_Command):
    """Ask for the firmware version; the VESC answers with `FwVersion`.

        +------+
        | 0x00 |
        +------+
    """

    COMM = CommId.FW_VERSION


@dataclass(frozen=True, slots=True)
class GetValuesRequest(_Command):
    """Ask for the motor controller's values; the VESC answers with `Values`.

        +------+
        | 0x04 |
        +------+
    """

    COMM = CommId.GET_VALUES


Command = (SetDuty | SetCurrent | SetCurrentBrake | SetRpm | SetServoPos | Alive
           | FwVersionRequest | GetValuesRequest)
COMMANDS: dict[CommId, type[Command]] = {
    cls.COMM: cls for cls in (SetDuty, SetCurrent, SetCurrentBrake, SetRpm, SetServoPos, Alive,
                              FwVersionRequest, GetValuesRequest)
}

# Commands that reset the firmware's command timeout (bldc `commands.c`;
# docs/design/protocols.md#vesc-timeout).
TIMEOUT_RESETTING: frozenset[type[Command]] = frozenset(
    {SetDuty, SetCurrent, SetCurrentBrake, SetRpm, Alive})


# --- replies (VESC to host) ------------------------------------------------------------------

# FW_VERSION reply fields after major and minor, in wire order; each is present when the firmware
# sends it (docs/design/protocols.md#fw-version): "z" a NUL-terminated ASCII string, "12s" the
# STM32 UUID.
_FW_OPTIONAL: tuple[tuple[str, str], ...] = (
    ("hw_name", "z"),  # 3.33+
    ("uuid", "12s"),  # 3.33+
    ("pairing_done", "B"),  # 3.62+
    ("test_version", "B"),  # 5.00+
    ("hw_type", "B"),  # 5.03+
    ("custom_config_count", "B"),
    ("phase_filters", "B"),
    ("qml_hw", "B"),
    ("qml_app", "B"),
    ("nrf_flags", "B"),  # 6.00+
    ("fw_name", "z"),
    ("hw_crc", "I"),
)


@dataclass(frozen=True, slots=True)
class FwVersion:
    """The COMM_FW_VERSION reply. Fields after `minor` are None when the firmware omits them.

        +------+-------+-------+-------------+------+---------------------------------------+
        | 0x00 | major | minor | HW_NAME NUL | UUID | 3.62+: pairing_done; 5.00+: test ver;  |
        |      | u8    | u8    | 3.33+       | 12 B | 5.03+: hw_type, 4 flags; 6.00+: nrf,   |
        |      |       |       |             |      | FW_NAME NUL, hw crc u32                |
        +------+-------+-------+-------------+------+---------------------------------------+

    Bytes after the last known field are ignored (newer firmware appends fields).
    """

    major: int
    minor: int
    hw_name: str | None = None
    uuid: bytes | None = None
    pairing_done: int | None = None
    test_version: int | None = None
    hw_type: int | None = None
    custom_config_count: int | None = None
    phase_filters: int | None = None
    qml_hw: int | None = None
    qml_app: int | None = None
    nrf_flags: int | None = None
    fw_name: str | None = None
    hw_crc: int | None = None

    @property
    def version(self) -> Firmware:
        return (self.major, self.minor)

    def __str__(self) -> str:
        return f"{self.major}.{self.minor:02d}" + (f" ({self.hw_name})" if self.hw_name else "")

    def to_bytes(self, firmware: Firmware | None = None) -> bytes:
        """The reply payload. `firmware` is unused: this layout only grows at its end."""
        out = bytearray([CommId.FW_VERSION])
        out += _pack("B", self.major, "major") + _pack("B", self.minor, "minor")
        present = [(name, kind, getattr(self, name)) for name, kind in _FW_OPTIONAL]
        while present and present[-1][2] is None:
            present.pop()
        for name, kind, value in present:
            if value is None:
                raise ValueError(f"FwVersion.{name} is None but a later field is set")
            if kind == "z":
                if "\0" in value:
                    raise ValueError(f"FwVersion.{name} must not contain NUL")
                out += value.encode("ascii") + b"\0"
            elif kind == "12s":
                if len(value) != 12:
                    raise ValueError(f"uuid must be 12 bytes, got {len(value)}")
                out += value
            else:
                out += _pack(kind, value, name)
        return bytes(out)

    @classmethod
    def from_bytes(cls, payload: bytes, firmware: Firmware | None = None) -> FwVersion:
        if len(payload) < 3 or payload[0] != CommId.FW_VERSION:
            raise FramingError(f"not a FW_VERSION reply: {payload[:3].hex()}")
        found: dict[str, object] = {}
        pos = 3
        for name, kind in _FW_OPTIONAL:
            if pos >= len(payload):
                break
            if kind == "z":
                end = payload.find(b"\0", pos)
                if end < 0:
                    raise FramingError(f"FW_VERSION {name} has no NUL terminator")
                found[name] = payload[pos:end].decode("ascii", errors="replace")
                pos = end + 1
                continue
            size = struct.calcsize(">" + kind)
            if pos + size > len(payload):
                raise FramingError(f"FW_VERSION reply ends inside {name}")
            (found[name],) = struct.unpack_from(">" + kind, payload, pos)
            pos += size
        return cls(payload[1], payload[2], **found)  # type: ignore[arg-type]


# GET_VALUES fields: (name, struct code, scale or None for raw integers) in wire order.
_ValuesField = tuple[str, str, float | None]
_MODERN_BASE: tuple[_ValuesField, ...] = (
    ("temp_fet_c", "h", 10), ("temp_motor_c", "h", 10),
    ("motor_current_a", "i", 100), ("input_current_a", "i", 100),
    ("avg_id_a", "i", 100), ("avg_iq_a", "i", 100),
    ("duty", "h", 1000), ("erpm", "i", 1), ("input_voltage_v", "h", 10),
    ("amp_hours", "i", 1e4), ("amp_hours_charged", "i", 1e4),
    ("watt_hours", "i", 1e4), ("watt_hours_charged", "i", 1e4),
    ("tachometer", "i", None), ("tachometer_abs", "i", None), ("fault_code", "B", None),
)  # 54 bytes with the id: firmware 3.07-3.33
# Groups appended by later firmware, each with the payload length once it is present.
_MODERN_GROUPS: tuple[tuple[int, Firmware, tuple[_ValuesField, ...]], ...] = (
    (58, (3, 34), (("pid_pos_deg", "i", 1e6),)),
    (59, (3, 40), (("controller_id", "B", None),)),
    (65, (3, 48), (("temp_mos1_c", "h", 10), ("temp_mos2_c", "h", 10), ("temp_mos3_c", "h", 10))),
    (73, (3, 60), (("avg_vd_v", "i", 1e3), ("avg_vq_v", "i", 1e3))),
    (74, (5, 3), (("status", "B", None),)),
)
_LEGACY: tuple[_ValuesField, ...] = (
    *((f"temp_mos{i}_c", "h", 10) for i in range(1, 7)), ("temp_pcb_c", "h", 10),
    ("motor_current_a", "i", 100), ("input_current_a", "i", 100),
    ("duty", "h", 1000), ("erpm", "i", 1), ("input_voltage_v", "h", 10),
    ("amp_hours", "i", 1e4), ("amp_hours_charged", "i", 1e4),
    ("watt_hours", "i", 1e4), ("watt_hours_charged", "i", 1e4),
    ("tachometer", "i", None), ("tachometer_abs", "i", None), ("fault_code", "B", None),
)  # 56 bytes with the id: firmware before 3.07
LEGACY_VALUES_LENGTH = 56
MODERN_VALUES_LENGTHS = (54, *(length for length, _, _ in _MODERN_GROUPS))


def values_length(firmware: Firmware) -> int:
    """The GET_VALUES payload length `firmware` sends (docs/design/protocols.md#get-values)."""
    if is_legacy(firmware):
        return LEGACY_VALUES_LENGTH
    return max([54] + [length for length, since, _ in _MODERN_GROUPS if firmware >= since])


def _values_layout(firmware: Firmware, length: int) -> tuple[_ValuesField, ...]:
    if is_legacy(firmware):
        return _LEGACY
    groups = (group for size, _, group in _MODERN_GROUPS if size <= length)
    return _MODERN_BASE + tuple(f for group in groups for f in group)


# The daemon decodes a GET_VALUES reply every scan: the layout, its struct and its scales are
# worked out once per layout (at most eight: legacy, or the modern lengths).
@functools.cache
def _values_decoder(legacy: bool, length: int) -> tuple[struct.Struct,
                                                        tuple[tuple[str, float | None], ...]]:
    layout = _LEGACY if legacy else _values_layout(FIRST_MODERN_FIRMWARE, length)
    return (struct.Struct(">" + "".join(fmt for _, fmt, _ in layout)),
            tuple((name, scale) for name, _, scale in layout))


@dataclass(frozen=True, slots=True)
class Values:
    """The COMM_GET_VALUES reply, in SI units; a field is None when the layout lacks it.

    Firmware 3.07+ (payload offsets; the length tells which tail groups are present):

        0 id 0x04 | 1 temp_fet h/10 | 3 temp_motor h/10 | 5 motor_current i/100
        9 input_current i/100 | 13 avg_id i/100 | 17 avg_iq i/100 | 21 duty h/1000
        23 erpm i | 27 v_in h/10 | 29 Ah i/1e4 | 33 Ah charged | 37 Wh | 41 Wh charged
        45 tachometer i | 49 tachometer_abs i | 53 fault u8            -> 54 bytes (3.07+)
        54 pid_pos i/1e6                                               -> 58 bytes (3.34+)
        58 controller_id u8                                            -> 59 bytes (3.40+)
        59 temp_mos1 h/10 | 61 temp_mos2 | 63 temp_mos3                -> 65 bytes (3.48+)
        65 avg_vd i/1e3 | 69 avg_vq i/1e3                              -> 73 bytes (3.60+)
        73 status u8 (bit0 timeout active, bit1 kill switch)          -> 74 bytes (5.03+)

    Firmware before 3.07 (56 bytes): id | temp_mos1..6, temp_pcb h/10 | motor_current,
    input_current i/100 | duty h/1000 | erpm i | v_in h/10 | Ah, Ah charged, Wh, Wh charged
    i/1e4 | tachometer, tachometer_abs i | fault u8. It has no temp_fet, temp_motor, id or iq.

    A modern payload longer than 74 bytes is decoded up to byte 74 (newer firmware appends).
    """

    motor_current_a: float
    input_current_a: float
    duty: float
    erpm: float
    input_voltage_v: float
    amp_hours: float
    amp_hours_charged: float
    watt_hours: float
    watt_hours_charged: float
    tachometer: int
    tachometer_abs: int
    fault_code: int
    temp_fet_c: float | None = None
    temp_motor_c: float | None = None
    avg_id_a: float | None = None
    avg_iq_a: float | None = None
    pid_pos_deg: float | None = None
    controller_id: int | None = None
    temp_mos1_c: float | None = None
    temp_mos2_c: float | None = None
    temp_mos3_c: float | None = None
    temp_mos4_c: float | None = None
    temp_mos5_c: float | None = None
    temp_mos6_c: float | None = None
    temp_pcb_c: float | None = None
    avg_vd_v: float | None = None
    avg_vq_v: float | None = None
    status: int | None = None

    def to_bytes(self, firmware: Firmware) -> bytes:
        """The reply payload `firmware` would send.

        Raises:
            ValueError: a field of that layout is None or does not fit its wire type.
        """
        layout = _values_layout(firmware, values_length(firmware))
        out = bytearray([CommId.GET_VALUES])
        for name, fmt, scale in layout:
            value = getattr(self, name)
            if value is None:
                raise ValueError(f"Values.{name} is required by the firmware {firmware} layout")
            out += _pack(fmt, value if scale is None else _scaled(value, scale, name), name)
        return bytes(out)

    @classmethod
    def from_bytes(cls, payload: bytes, firmware: Firmware) -> Values:
        if not payload or payload[0] != CommId.GET_VALUES:
            raise FramingError(f"not a GET_VALUES reply: {payload[:1].hex()}")
        n = len(payload)
        if is_legacy(firmware) and n != LEGACY_VALUES_LENGTH:
            raise FramingError(f"GET_VALUES reply of {n} bytes, firmware {firmware} sends 56")
        if not is_legacy(firmware) and n not in MODERN_VALUES_LENGTHS and n < MODERN_VALUES_LENGTHS[-1]:
            raise FramingError(f"GET_VALUES reply of {n} bytes, expected one of {MODERN_VALUES_LENGTHS}")
        wire, fields_ = _values_decoder(is_legacy(firmware), min(n, MODERN_VALUES_LENGTHS[-1]))
        return cls(**{name: r if scale is None else r / scale
                      for (name, scale), r in zip(fields_, wire.unpack_from(payload, 1), strict=True)})


Reply = FwVersion | Values
