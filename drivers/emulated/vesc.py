"""An emulated VESC: the device side of `drivers.vesc`, served by `ports.PtyPort` or `ports.TcpPort`.

It decodes every command the host writes with the same codec the driver uses, records what the
motor and servo were told and when (`time.monotonic()`), answers FW_VERSION and GET_VALUES for a
configurable firmware (which also picks the COMM id numbering and the GET_VALUES layout), and
models the firmware's command timeout (docs/design/protocols.md#vesc-timeout) so a test can ask
whether the motor is still driven by a fresh command or has timed out.

Fault injection, for the driver's tests (`inject`, `clear_faults`, and the values):

- `Fault.SILENT`: GET_VALUES requests are decoded and recorded but not answered.
- `Fault.BAD_CRC`: the reply's CRC is inverted.
- `Fault.TRUNCATED`: only the first half of the reply frame is sent.
- `Fault.GARBAGE`: `GARBAGE` (false starts and stray bytes) is sent before the reply.
- `Fault.NOISE`: random bytes (seeded), as many as the reply has, are sent instead of it.
- a fault code in the values: `set_values(fault_code=...)` (bldc's `mc_fault_code` numbers).

`malformed_frames` counts every frame the host sent that the firmware would have rejected
(bad CRC, bad length or end byte, an id or argument we cannot decode), and `skipped_bytes` the
stray bytes around them; a healthy driver leaves both at 0. Set `received` to a bytearray to
keep every byte the host sends, for a test to decode on its own.

This module models a VESC's serial behaviour only; it moves no motor and knows no physics
(the simulator sets the values it reports).
"""

from __future__ import annotations

import asyncio
import dataclasses
import random
import time
from collections import deque
from dataclasses import dataclass
from enum import Enum

from drivers.errors import FramingError
from drivers.vesc import (
    TIMEOUT_RESETTING,
    Command,
    Firmware,
    FrameDecoder,
    FwVersion,
    FwVersionRequest,
    GetValuesRequest,
    SetCurrent,
    SetCurrentBrake,
    SetDuty,
    SetRpm,
    SetServoPos,
    Values,
    encode,
    parse_command,
)

# Firmware defaults (bldc `appconf_default.h`): APPCONF_TIMEOUT_MSEC, APPCONF_TIMEOUT_BRAKE_CURRENT.
DEFAULT_TIMEOUT_MS = 1000
DEFAULT_TIMEOUT_BRAKE_CURRENT_A = 0.0

# Stray bytes that look like frames: a short start whose CRC fails, three long starts with
# impossible lengths, and 0x04 (24-bit) starts that stock firmware does not accept.
GARBAGE = bytes([0x02, 0x03, 0xAA, 0x03, 0x04, 0x00, 0x55, 0x03, 0x04, 0x00])

# The GET_VALUES fields a motor controller at rest reports; everything else the caller sets.
_IDLE_VALUES = Values(
    motor_current_a=0.0, input_current_a=0.0, duty=0.0, erpm=0.0, input_voltage_v=12.0,
    amp_hours=0.0, amp_hours_charged=0.0, watt_hours=0.0, watt_hours_charged=0.0,
    tachometer=0, tachometer_abs=0, fault_code=0, temp_fet_c=25.0, temp_motor_c=25.0,
    avg_id_a=0.0, avg_iq_a=0.0, pid_pos_deg=0.0, controller_id=0,
    temp_mos1_c=25.0, temp_mos2_c=25.0, temp_mos3_c=25.0, temp_mos4_c=25.0,
    temp_mos5_c=25.0, temp_mos6_c=25.0, temp_pcb_c=25.0, avg_vd_v=0.0, avg_vq_v=0.0, status=0,
)


class Fault(Enum):
    """A way to spoil GET_VALUES replies (see the module docstring)."""

    SILENT = "silent"
    BAD_CRC = "bad_crc"
    TRUNCATED = "truncated"
    GARBAGE = "garbage"
    NOISE = "noise"


class MotorState(Enum):
    """What drives the motor at a given moment."""

    IDLE = "idle"  # no motor command has arrived yet
    DRIVEN = "driven"  # the last motor command is fresh
    TIMED_OUT_COAST = "timed_out_coast"  # timed out, brake current 0: the motor freewheels
    TIMED_OUT_BRAKE = "timed_out_brake"  # timed out, the timeout brake current is applied


@dataclass(frozen=True, slots=True)
class Stamped:
    """A commanded value with the `time.monotonic()` of the frame that carried it."""

    value: float
    time_s: float


def fw_version_for(firmware: Firmware, hw_name: str = "60", uuid: bytes = bytes(range(12))) -> FwVersion:
    """The FW_VERSION reply `firmware` sends (docs/design/protocols.md#fw-version)."""
    fields: dict[str, object] = {"hw_name": hw_name, "uuid": uuid}
    if firmware >= (3, 62):
        fields["pairing_done"] = 0
    if firmware >= (5, 0):
        fields["test_version"] = 0
    if firmware >= (5, 3):
        fields.update(hw_type=0, custom_config_count=0, phase_filters=0, qml_hw=0, qml_app=0)
    if firmware >= (6, 0):
        fields.update(nrf_flags=0, fw_name="", hw_crc=0)
    return FwVersion(firmware[0], firmware[1], **fields)  # type: ignore[arg-type]


class EmulatedVesc(asyncio.Protocol):
    """The device side of a VESC serial link.

    Args:
        firmware: the version it reports and speaks (ids, GET_VALUES layout); 5.03 by default.
        hw_name: HW_NAME in the FW_VERSION reply.
        timeout_ms: the app configuration's command timeout; 0 disables it.
        timeout_brake_current_a: the brake current applied once the command timed out.
        history_len: how many (time, command) entries `history` keeps.
        seed: seeds `Fault.NOISE`.
    """

    def __init__(self, *, firmware: Firmware = (5, 3), hw_name: str = "60",
                 timeout_ms: int = DEFAULT_TIMEOUT_MS,
                 timeout_brake_current_a: float = DEFAULT_TIMEOUT_BRAKE_CURRENT_A,
                 history_len: int = 1000, seed: int = 0) -> None:
        self.firmware = firmware
        self.hw_name = hw_name
        self.timeout_ms = timeout_ms
        self.timeout_brake_current_a = timeout_brake_current_a
        self.values = _IDLE_VALUES
        self.history: deque[tuple[float, Command]] = deque(maxlen=history_len)
        self.last_duty: Stamped | None = None
        self.last_current: Stamped | None = None
        self.last_brake_current: Stamped | None = None
        self.last_rpm: Stamped | None = None
        self.last_servo: Stamped | None = None
        self.last_motor_command: tuple[float, Command] | None = None
        self.last_timeout_reset_s: float | None = None
        self.malformed_frames = 0
        self.connections = 0
        self.received: bytearray | None = None  # every byte from the host, when set
        self._rng = random.Random(seed)
        self._decoder = FrameDecoder()
        self._faults: dict[Fault, int | None] = {}
        self._transport: asyncio.Transport | None = None

    # --- what the caller sets -----------------------------------------------------------------

    def set_values(self, **changes: float | int | None) -> None:
        """Change fields of the GET_VALUES reply (erpm, input_voltage_v, fault_code, ...)."""
        self.values = dataclasses.replace(self.values, **changes)  # type: ignore[arg-type]

    def inject(self, fault: Fault, replies: int | None = None) -> None:
        """Spoil the next `replies` GET_VALUES replies with `fault` (all of them if None)."""
        self._faults[fault] = replies

    def clear_faults(self) -> None:
        self._faults.clear()

    # --- what the caller reads ----------------------------------------------------------------

    @property
    def skipped_bytes(self) -> int:
        """Stray bytes received outside any valid frame."""
        return self._decoder.skipped_bytes

    def commands(self, kind: type[Command]) -> list[tuple[float, Command]]:
        """The recorded (time, command) entries of one command class, oldest first."""
        return [entry for entry in self.history if isinstance(entry[1], kind)]

    def is_timed_out(self, now_s: float | None = None) -> bool:
        """Whether the firmware's command timeout has expired at `now_s` (time.monotonic())."""
        if self.timeout_ms == 0 or self.last_timeout_reset_s is None:
            return False
        now = time.monotonic() if now_s is None else now_s
        return now - self.last_timeout_reset_s > self.timeout_ms / 1000.0

    def motor_state(self, now_s: float | None = None) -> MotorState:
        """Whether the motor is driven by a fresh command, or timed out (coasting or braking)."""
        if self.last_motor_command is None:
            return MotorState.IDLE
        if not self.is_timed_out(now_s):
            return MotorState.DRIVEN
        # Below cc_min_current (0.05 A) the firmware does not modulate: the motor coasts.
        if abs(self.timeout_brake_current_a) < 0.05:
            return MotorState.TIMED_OUT_COAST
        return MotorState.TIMED_OUT_BRAKE

    # --- asyncio.Protocol ---------------------------------------------------------------------

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self._transport = transport
        self.connections += 1
        self._decoder.reset()

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None

    def data_received(self, data: bytes) -> None:
        if self.received is not None:
            self.received += data
        decoder = self._decoder
        errors_before = decoder.crc_errors + decoder.framing_errors
        payloads = decoder.feed(data)
        self.malformed_frames += decoder.crc_errors + decoder.framing_errors - errors_before
        now = time.monotonic()
        for payload in payloads:
            try:
                command = parse_command(payload, self.firmware)
            except FramingError:
                self.malformed_frames += 1
                continue
            self._handle(command, now)

    def _handle(self, command: Command, now: float) -> None:
        self.history.append((now, command))
        if type(command) in TIMEOUT_RESETTING:
            self.last_timeout_reset_s = now
        match command:
            case SetDuty(duty=value):
                self.last_duty = Stamped(value, now)
            case SetCurrent(current_a=value):
                self.last_current = Stamped(value, now)
            case SetCurrentBrake(current_a=value):
                self.last_brake_current = Stamped(value, now)
            case SetRpm(erpm=value):
                self.last_rpm = Stamped(value, now)
            case SetServoPos(pos=value):
                self.last_servo = Stamped(value, now)
            case FwVersionRequest():
                self._write(encode(fw_version_for(self.firmware, self.hw_name), self.firmware))
            case GetValuesRequest():
                self._answer_values(now)
        if isinstance(command, (SetDuty, SetCurrent, SetCurrentBrake, SetRpm)):
            self.last_motor_command = (now, command)

    def _answer_values(self, now: float) -> None:
        if self._take(Fault.SILENT):
            return
        values = self.values
        if self.firmware >= (5, 3):
            # Status bit 0 reports an active command timeout on 5.03+
            # (docs/design/protocols.md#get-values).
            status = (values.status or 0) & ~1 | int(self.is_timed_out(now))
            values = dataclasses.replace(values, status=status)
        data = encode(values, self.firmware)
        if self._take(Fault.BAD_CRC):
            data = data[:-3] + bytes([data[-3] ^ 0xFF, data[-2] ^ 0xFF]) + data[-1:]
        if self._take(Fault.TRUNCATED):
            data = data[: len(data) // 2]
        if self._take(Fault.GARBAGE):
            data = GARBAGE + data
        if self._take(Fault.NOISE):
            data = self._rng.randbytes(len(data))
        self._write(data)

    def _take(self, fault: Fault) -> bool:
        if fault not in self._faults:
            return False
        left = self._faults[fault]
        if left is not None:
            if left <= 1:
                del self._faults[fault]
            else:
                self._faults[fault] = left - 1
        return True

    def _write(self, data: bytes) -> None:
        if self._transport is not None and not self._transport.is_closing():
            self._transport.write(data)
