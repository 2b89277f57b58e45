"""Tests of the sans-I/O VESC codec (`drivers.vesc`, `drivers.vesc_messages`).

Golden frames: docs/design/protocols.md#vesc-commands; layouts: #get-values and #fw-version.
Error policy under test: the frame decoder never raises (it counts), payload parsers raise only
`drivers.errors.ProtocolError`.
"""

from __future__ import annotations

import binascii
import contextlib
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.errors import FramingError, ProtocolError
from drivers.vesc import (
    Alive,
    Command,
    CommId,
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
    comm_id_from_wire,
    crc16,
    encode,
    frame,
    parse_command,
    parse_reply,
    to_telemetry,
    values_length,
    wire_id,
)

MODERN = (5, 3)
LEGACY = (3, 0)
FAST = settings(max_examples=60, deadline=None)

GOLDEN_COMMANDS: list[tuple[Command, str]] = [
    (SetDuty(0.10), "02 05 05 00 00 27 10 ae 17 03"),
    (SetCurrent(5.0), "02 05 06 00 00 13 88 8b 25 03"),
    (SetCurrentBrake(20.0), "02 05 07 00 00 4e 20 6d 75 03"),
    (SetRpm(4614), "02 05 08 00 00 12 06 07 fa 03"),
    (SetRpm(-4614), "02 05 08 ff ff ed fa ae 56 03"),
    (SetServoPos(0.5304), "02 03 0c 02 12 21 70 03"),
    (Alive(), "02 01 1e f3 ff 03"),
    (FwVersionRequest(), "02 01 00 00 00 03"),
    (GetValuesRequest(), "02 01 04 40 84 03"),
]

# Golden frames of messages this codec has no class for: the framing and the ids still must match.
GOLDEN_PAYLOADS = [
    (bytes([CommId.SET_HANDBRAKE]) + struct.pack(">i", 3000), "02 05 0a 00 00 0b b8 bc 87 03"),
    (bytes([CommId.FORWARD_CAN, 1, CommId.ALIVE]), "02 03 22 01 1e 28 68 03"),
    (bytes([CommId.GET_VALUES_SELECTIVE]) + struct.pack(">I", (1 << 7) | (1 << 8)), "02 05 32 00 00 01 80 ea d4 03"),
    (bytes([CommId.REBOOT]), "02 01 1d c3 9c 03"),
]


def full_values(**changes: float | int) -> Values:
    """A Values with every field set, so any layout can encode it."""
    base = dict(
        motor_current_a=12.34, input_current_a=-5.67, duty=0.25, erpm=-4614.0, input_voltage_v=16.8,
        amp_hours=1.2345, amp_hours_charged=0.5, watt_hours=20.5, watt_hours_charged=3.25,
        tachometer=-123456, tachometer_abs=654321, fault_code=0, temp_fet_c=41.5, temp_motor_c=55.2,
        avg_id_a=-0.25, avg_iq_a=3.5, pid_pos_deg=123.456789, controller_id=7,
        temp_mos1_c=40.1, temp_mos2_c=40.2, temp_mos3_c=40.3, temp_mos4_c=40.4, temp_mos5_c=40.5,
        temp_mos6_c=47.0, temp_pcb_c=35.5, avg_vd_v=-1.25, avg_vq_v=8.125, status=2,
    )
    base.update(changes)
    return Values(**base)  # type: ignore[arg-type]


# --- CRC and framing -----------------------------------------------------------------------------


def test_crc_check_value() -> None:
    assert crc16(b"123456789") == 0x31C3 == binascii.crc_hqx(b"123456789", 0)


def test_pyvesc_crc_vectors() -> None:
    assert frame(b"Te!").hex(" ") == "02 03 54 65 21 42 92 03"
    assert frame(bytes.fromhex("21e12420")).hex(" ") == "02 04 21 e1 24 20 38 bb 03"


@pytest.mark.parametrize(("message", "golden"), GOLDEN_COMMANDS, ids=lambda v: str(v))
def test_golden_command_frames(message: Command, golden: str) -> None:
    data = encode(message, MODERN)
    assert data.hex(" ") == golden
    decoder = FrameDecoder()
    (payload,) = decoder.feed(data)
    decoded = parse_command(payload, MODERN)
    assert type(decoded) is type(message)
    assert encode(decoded, MODERN) == data


def test_servo_position_is_quantised_to_the_wire() -> None:
    # 0.5304 travels as int16 530, so the device sees 0.53.
    assert parse_command(encode(SetServoPos(0.5304), MODERN)[2:-3], MODERN) == SetServoPos(0.53)


@pytest.mark.parametrize(("payload", "golden"), GOLDEN_PAYLOADS, ids=lambda v: v if isinstance(v, str) else "")
def test_golden_raw_frames(payload: bytes, golden: str) -> None:
    assert frame(payload).hex(" ") == golden
    assert FrameDecoder().feed(bytes.fromhex(golden)) == [payload]


def test_long_frame_header_and_round_trip() -> None:
    payload = bytes(range(256)) + bytes(44)
    data = frame(payload)
    assert data[:3].hex(" ") == "03 01 2c"
    assert len(data) == 300 + 6
    assert FrameDecoder().feed(data) == [payload]


def test_255_byte_payload_uses_the_short_form() -> None:
    assert frame(bytes(255))[:2] == b"\x02\xff"


@pytest.mark.parametrize("size", [0, 513])
def test_frame_rejects_payload_sizes(size: int) -> None:
    with pytest.raises(ValueError):
        frame(bytes(size))


def test_pre_3_07_ids_are_shifted() -> None:
    assert encode(SetServoPos(0.5304), LEGACY)[2] == 11
    # ALIVE on old firmware has the id REBOOT has on new firmware: sending the wrong table reboots.
    assert encode(Alive(), LEGACY) == frame(bytes([CommId.REBOOT]))
    assert encode(SetDuty(0.1), LEGACY) == encode(SetDuty(0.1), MODERN)
    assert comm_id_from_wire(11, LEGACY) is CommId.SET_SERVO_POS
    assert comm_id_from_wire(11, MODERN) is CommId.SET_DETECT
    assert parse_command(encode(SetServoPos(0.25), LEGACY)[2:-3], LEGACY) == SetServoPos(0.25)
    with pytest.raises(ValueError, match="SET_HANDBRAKE"):
        wire_id(CommId.SET_HANDBRAKE, LEGACY)


@pytest.mark.parametrize("bad", [
    lambda: SetDuty(1.0001), lambda: SetDuty(-1.5), lambda: SetDuty(math.nan),
    lambda: SetServoPos(-0.001), lambda: SetServoPos(1.01), lambda: SetCurrent(math.inf),
    lambda: SetRpm(2.0**31),
])
def test_out_of_range_commands_cannot_be_built(bad: object) -> None:
    with pytest.raises(ValueError):
        bad()  # type: ignore[operator]


def test_undecodable_commands_raise_framing_error() -> None:
    with pytest.raises(FramingError):
        parse_command(b"\x0c\x03\xe9", MODERN)  # servo 1.001: the firmware would clamp, we refuse
    with pytest.raises(FramingError):
        parse_command(b"\x05\x00\x00", MODERN)  # SET_DUTY with a short argument
    with pytest.raises(FramingError):
        parse_command(b"\xc8", MODERN)  # no such id
    with pytest.raises(FramingError):
        parse_command(b"\x09\x00\x00\x00\x00", MODERN)  # SET_POS: a real id we do not emulate
    with pytest.raises(FramingError):
        parse_reply(b"\x15hello", MODERN)


# --- GET_VALUES ----------------------------------------------------------------------------------

FIRMWARE_LENGTHS = [
    ((2, 18), 56), ((3, 0), 56), ((3, 7), 54), ((3, 33), 54), ((3, 34), 58), ((3, 39), 58),
    ((3, 40), 59), ((3, 47), 59), ((3, 48), 65), ((3, 59), 65), ((3, 60), 73), ((5, 2), 73),
    ((5, 3), 74), ((6, 0), 74), ((6, 5), 74),
]


@pytest.mark.parametrize(("firmware", "length"), FIRMWARE_LENGTHS, ids=str)
def test_values_round_trip_per_firmware(firmware: tuple[int, int], length: int) -> None:
    values = full_values()
    payload = values.to_bytes(firmware)
    assert values_length(firmware) == length == len(payload)
    decoded = parse_reply(FrameDecoder().feed(encode(values, firmware))[0], firmware)
    assert isinstance(decoded, Values)
    assert decoded.to_bytes(firmware) == payload
    assert decoded.erpm == -4614.0 and decoded.input_voltage_v == 16.8 and decoded.tachometer == -123456
    legacy = firmware < (3, 7)
    # Absent fields are None; present ones carry the value.
    assert (decoded.temp_fet_c is None) == legacy
    assert (decoded.temp_pcb_c is None) != legacy
    assert (decoded.pid_pos_deg is None) == (legacy or length < 58)
    assert (decoded.controller_id is None) == (legacy or length < 59)
    assert (decoded.temp_mos1_c is None) == (not legacy and length < 65)
    assert (decoded.avg_vd_v is None) == (legacy or length < 73)
    assert (decoded.status is None) == (legacy or length < 74)
    if decoded.pid_pos_deg is not None:
        assert decoded.pid_pos_deg == pytest.approx(123.456789)


def test_values_offsets_modern() -> None:
    payload = full_values(erpm=0x01020304, input_voltage_v=25.7, fault_code=9, status=3).to_bytes(MODERN)
    assert payload[0] == CommId.GET_VALUES
    assert struct.unpack_from(">i", payload, 23)[0] == 0x01020304
    assert struct.unpack_from(">h", payload, 27)[0] == 257
    assert payload[53] == 9 and payload[58] == 7 and payload[73] == 3
    assert struct.unpack_from(">hhh", payload, 59) == (401, 402, 403)


def test_values_offsets_legacy() -> None:
    payload = full_values(erpm=-42, input_voltage_v=11.1, fault_code=4).to_bytes(LEGACY)
    assert struct.unpack_from(">7h", payload, 1) == (401, 402, 403, 404, 405, 470, 355)
    assert struct.unpack_from(">i", payload, 25)[0] == -42
    assert struct.unpack_from(">h", payload, 29)[0] == 111
    assert payload[55] == 4


@pytest.mark.parametrize(("firmware", "length"), [(MODERN, 53), (MODERN, 60), (MODERN, 72), (LEGACY, 54), (LEGACY, 57)])
def test_values_bad_lengths(firmware: tuple[int, int], length: int) -> None:
    payload = (full_values().to_bytes((6, 0)) + bytes(10))[:length]
    with pytest.raises(FramingError):
        Values.from_bytes(payload, firmware)


def test_values_longer_than_known_decode_the_known_part() -> None:
    payload = full_values().to_bytes(MODERN)
    assert Values.from_bytes(payload + b"\x01\x02", MODERN) == Values.from_bytes(payload, MODERN)


def test_values_need_the_firmware() -> None:
    with pytest.raises(FramingError, match="firmware"):
        parse_reply(full_values().to_bytes(MODERN), None)


def test_values_missing_field_for_layout_is_value_error() -> None:
    values = Values(1.0, 2.0, 0.1, 100.0, 12.0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0)
    with pytest.raises(ValueError, match="temp_fet_c"):
        values.to_bytes(MODERN)


@pytest.mark.parametrize("firmware", [f for f, _ in FIRMWARE_LENGTHS], ids=str)
@FAST
@given(data=st.data())
def test_values_bytes_round_trip(firmware: tuple[int, int], data: st.DataObject) -> None:
    body = data.draw(st.binary(min_size=values_length(firmware) - 1, max_size=values_length(firmware) - 1))
    payload = bytes([CommId.GET_VALUES]) + body
    assert Values.from_bytes(payload, firmware).to_bytes(firmware) == payload


def test_values_to_telemetry() -> None:
    modern = to_telemetry(Values.from_bytes(full_values().to_bytes(MODERN), MODERN), 12.5)
    assert (modern.erpm, modern.fet_temp_c, modern.motor_temp_c, modern.host_time_s) == (-4614.0, 41.5, 55.2, 12.5)
    assert (modern.tachometer, modern.tachometer_abs, modern.duty) == (-123456, 654321, 0.25)
    legacy = to_telemetry(Values.from_bytes(full_values().to_bytes(LEGACY), LEGACY), 1.0)
    assert legacy.fet_temp_c == 47.0  # the hottest of the six MOSFETs
    assert math.isnan(legacy.motor_temp_c)


# --- FW_VERSION ----------------------------------------------------------------------------------

UUID = bytes(range(0xA0, 0xAC))
FW_REPLIES = [
    ("2.18", b"\x00\x02\x12", FwVersion(2, 18)),
    ("3.40", b"\x00\x03\x28" + b"60\0" + UUID, FwVersion(3, 40, "60", UUID)),
    ("3.62", b"\x00\x03\x3e" + b"60\0" + UUID + b"\x01", FwVersion(3, 62, "60", UUID, 1)),
    ("5.00", b"\x00\x05\x00" + b"60\0" + UUID + b"\x00\x02", FwVersion(5, 0, "60", UUID, 0, 2)),
    ("5.03", b"\x00\x05\x03" + b"410\0" + UUID + bytes([0, 0, 1, 0, 1, 0, 1]),
     FwVersion(5, 3, "410", UUID, 0, 0, 1, 0, 1, 0, 1)),
    ("6.00", b"\x00\x06\x00" + b"60\0" + UUID + bytes([1, 0, 0, 0, 0, 0, 0, 3]) + b"fw\0" + b"\xde\xad\xbe\xef",
     FwVersion(6, 0, "60", UUID, 1, 0, 0, 0, 0, 0, 0, 3, "fw", 0xDEADBEEF)),
]


@pytest.mark.parametrize(("name", "payload", "expected"), FW_REPLIES, ids=[r[0] for r in FW_REPLIES])
def test_fw_version_per_firmware(name: str, payload: bytes, expected: FwVersion) -> None:
    assert parse_reply(payload, None) == expected
    assert expected.to_bytes() == payload
    assert f"{expected.major}.{expected.minor:02d}" == name


@pytest.mark.parametrize("payload", [b"\x00\x05", b"\x00\x05\x03" + b"60", b"\x00\x05\x03" + b"60\0" + UUID[:5],
                                     b"\x00\x06\x00" + b"60\0" + UUID + bytes(8) + b"fw\0\x01"])
def test_fw_version_truncated(payload: bytes) -> None:
    with pytest.raises(FramingError):
        FwVersion.from_bytes(payload)


def test_fw_version_gap_is_value_error() -> None:
    with pytest.raises(ValueError, match="uuid"):
        FwVersion(5, 3, "60", None, 0).to_bytes()


# --- the incremental decoder ---------------------------------------------------------------------

STREAM = b"".join(encode(m, MODERN) for m, _ in GOLDEN_COMMANDS) + frame(bytes(300)) + encode(full_values(), MODERN)


def test_byte_at_a_time_equals_whole() -> None:
    whole = FrameDecoder().feed(STREAM)
    decoder = FrameDecoder()
    one_by_one = [p for i in range(len(STREAM)) for p in decoder.feed(STREAM[i : i + 1])]
    assert one_by_one == whole and len(whole) == len(GOLDEN_COMMANDS) + 2
    assert decoder.buffered == 0 and decoder.skipped_bytes == 0 and decoder.resyncs == 0


def test_garbage_between_frames_is_skipped() -> None:
    first, second = encode(SetDuty(0.1), MODERN), encode(SetRpm(-4614), MODERN)
    garbage = b"\xff\x00\x02\x00\x03\x00\x05\x04\x01\x00\x00\x00\x03\x02\x07"
    decoder = FrameDecoder()
    payloads = decoder.feed(b"junk" + first + garbage + second)
    assert [parse_command(p, MODERN) for p in payloads] == [SetDuty(0.1), SetRpm(-4614)]
    assert decoder.skipped_bytes == 4 + len(garbage)
    assert decoder.resyncs == 2
    assert decoder.framing_errors >= 2  # 02 00 (zero length) and 03 00 05 (long under 255)


def test_bad_crc_is_counted_and_the_next_frame_recovered() -> None:
    bad = bytearray(encode(SetDuty(0.1), MODERN))
    bad[-2] ^= 0x01
    decoder = FrameDecoder()
    assert decoder.feed(bytes(bad) + encode(Alive(), MODERN)) == [bytes([CommId.ALIVE])]
    assert decoder.crc_errors == 1


def test_0x04_frames_are_rejected_like_stock_firmware() -> None:
    payload = bytes([CommId.ALIVE])
    fake24 = b"\x04\x00\x00\x01" + payload + struct.pack(">H", crc16(payload)) + b"\x03"
    decoder = FrameDecoder()
    assert decoder.feed(fake24) == []
    # The trailing 0x03 could start a long frame, so it waits for more bytes.
    assert decoder.skipped_bytes == len(fake24) - 1 and decoder.buffered == 1


def test_oversized_long_frame_is_rejected() -> None:
    payload = bytes(513)
    raw = b"\x03" + struct.pack(">H", 513) + payload + struct.pack(">H", crc16(payload)) + b"\x03"
    decoder = FrameDecoder()
    assert decoder.feed(raw) == []
    assert decoder.framing_errors >= 1
    assert FrameDecoder(max_payload=1024).feed(raw) == [payload]


def test_reset_drops_a_partial_frame() -> None:
    decoder = FrameDecoder()
    data = encode(SetDuty(0.1), MODERN)
    decoder.feed(data[:4])
    decoder.reset()
    assert decoder.buffered == 0 and decoder.skipped_bytes == 4
    assert decoder.feed(data) == [data[2:-3]]


def _max_buffered(decoder: FrameDecoder) -> int:
    return decoder.max_payload + 6


@FAST
@given(st.binary(max_size=2000), st.integers(1, 64))
def test_fuzz_random_bytes_never_raise_and_stay_bounded(data: bytes, chunk: int) -> None:
    decoder = FrameDecoder()
    for i in range(0, len(data), chunk):
        for payload in decoder.feed(data[i : i + chunk]):
            for parse in (parse_command, parse_reply):
                with contextlib.suppress(ProtocolError):
                    parse(payload, MODERN)
        assert decoder.buffered < _max_buffered(decoder)


@FAST
@given(st.binary(max_size=300))
def test_fuzz_payload_parsers_raise_only_protocol_errors(payload: bytes) -> None:
    for firmware in (MODERN, LEGACY, (3, 40)):
        for parse in (parse_command, parse_reply):
            with contextlib.suppress(ProtocolError):
                parse(payload, firmware)


payloads = st.binary(min_size=1, max_size=400)
# Garbage without start bytes cannot open a false frame, so every real frame must come out.
clean_garbage = st.binary(max_size=40).map(lambda b: bytes(x for x in b if x not in (2, 3)))


@FAST
@given(st.lists(st.tuples(clean_garbage, payloads), min_size=1, max_size=6), st.integers(1, 50))
def test_fuzz_frames_in_garbage_are_all_recovered(items: list[tuple[bytes, bytes]], chunk: int) -> None:
    stream = b"".join(g + frame(p) for g, p in items)
    decoder = FrameDecoder()
    out = [p for i in range(0, len(stream), chunk) for p in decoder.feed(stream[i : i + chunk])]
    assert out == [p for _, p in items]
    assert decoder.skipped_bytes == sum(len(g) for g, _ in items)


@FAST
@given(payloads, payloads, st.data())
def test_fuzz_corruptions_lose_only_the_corrupted_frame(victim: bytes, survivor: bytes, data: st.DataObject) -> None:
    bad = bytearray(frame(victim))
    how = data.draw(st.sampled_from(["crc", "length", "truncate", "end"]))
    if how == "crc":
        bad[-3 if data.draw(st.booleans()) else -2] ^= data.draw(st.integers(1, 255))
    elif how == "length":
        bad[1] ^= data.draw(st.integers(1, 255))
    elif how == "truncate":
        del bad[data.draw(st.integers(1, len(bad) - 1)) :]
    else:
        bad[-1] ^= data.draw(st.integers(1, 255))
    # The survivor arrives after enough idle filler to reject any false start inside `bad`.
    filler = bytes(520)
    decoder = FrameDecoder()
    out = decoder.feed(bytes(bad) + filler + frame(survivor))
    assert out[-1] == survivor
    assert decoder.crc_errors + decoder.framing_errors > 0
    assert decoder.buffered == 0


@FAST
@given(st.integers(-100_000, 100_000), st.integers(0, 1000), st.integers(-(2**31), 2**31 - 1))
def test_command_round_trips(duty_raw: int, servo_raw: int, raw: int) -> None:
    for message in (SetDuty(duty_raw / 1e5), SetServoPos(servo_raw / 1000), SetRpm(raw),
                    SetCurrent(raw / 1000), SetCurrentBrake(raw / 1000)):
        for firmware in (MODERN, LEGACY):
            (payload,) = FrameDecoder().feed(encode(message, firmware))
            assert parse_command(payload, firmware) == message
