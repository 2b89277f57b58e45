"""pyvesc 1.0.5 (PyPI) as an independent oracle for the VESC codec.

pyvesc is imported unconditionally: it is in the test extra, and a missing oracle must fail the
run, not skip it. pyvesc 1.0.5 setters take raw wire integers (duty x 1e5, mA, ERPM), and its
GET_VALUES layout is the firmware <= 3.00 one (docs/design/protocols.md#get-values, #pyvesc).
"""

from __future__ import annotations

import struct
from collections.abc import Callable

import pytest
import pyvesc  # type: ignore[import-untyped]
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.vesc import (
    Command,
    FrameDecoder,
    GetValuesRequest,
    SetCurrent,
    SetCurrentBrake,
    SetDuty,
    SetRpm,
    Values,
    encode,
    parse_command,
    values_length,
)

MODERN = (5, 3)
LEGACY = (3, 0)
FAST = settings(max_examples=80, deadline=None)
INT32 = st.integers(-(2**31), 2**31 - 1)

# (our message from the raw wire integer, pyvesc message from it, pyvesc's field name, raw range)
CASES: list[tuple[str, Callable[[int], Command], Callable[[int], object], str, st.SearchStrategy[int]]] = [
    ("duty", lambda r: SetDuty(r / 1e5), pyvesc.SetDutyCycle, "duty_cycle", st.integers(-100_000, 100_000)),
    ("rpm", lambda r: SetRpm(r), pyvesc.SetRPM, "rpm", INT32),
    ("current", lambda r: SetCurrent(r / 1e3), pyvesc.SetCurrent, "current", INT32),
    ("brake", lambda r: SetCurrentBrake(r / 1e3), pyvesc.SetCurrentBrake, "current_brake", INT32),
]


@pytest.mark.parametrize(("name", "ours", "theirs", "field", "raws"), CASES, ids=[c[0] for c in CASES])
@FAST
@given(data=st.data())
def test_commands_agree_with_pyvesc(name: str, ours: Callable[[int], Command], theirs: Callable[[int], object],
                                    field: str, raws: st.SearchStrategy[int], data: st.DataObject) -> None:
    raw = data.draw(raws)
    our_frame = encode(ours(raw), MODERN)
    their_frame = pyvesc.encode(theirs(raw))
    assert our_frame == their_frame
    # pyvesc decodes our frame to the same raw value...
    decoded, consumed = pyvesc.decode(our_frame)
    assert consumed == len(our_frame)
    assert getattr(decoded, field) == raw
    # ...and we decode pyvesc's frame to the same message.
    (payload,) = FrameDecoder().feed(their_frame)
    assert parse_command(payload, MODERN) == ours(raw)


def test_get_values_request_agrees_with_pyvesc() -> None:
    assert encode(GetValuesRequest(), MODERN) == pyvesc.encode_request(pyvesc.GetValues)
    assert encode(GetValuesRequest(), LEGACY) == pyvesc.encode_request(pyvesc.GetValues)


def test_pyvesc_cannot_encode_its_own_get_values() -> None:
    # Its 'c' fault field has no scale, so `pack` drops it and struct refuses: this is why the
    # reply frames below are built by our encoder and checked with pyvesc's decoder.
    with pytest.raises(struct.error):
        pyvesc.encode(pyvesc.GetValues(*([0] * 18), b"\x00"))


# pyvesc field -> our field, for the firmware <= 3.00 layout.
PYVESC_FIELDS = {
    **{f"temp_mos{i}": f"temp_mos{i}_c" for i in range(1, 7)},
    "temp_pcb": "temp_pcb_c", "current_motor": "motor_current_a", "current_in": "input_current_a",
    "duty_now": "duty", "rpm": "erpm", "v_in": "input_voltage_v", "amp_hours": "amp_hours",
    "amp_hours_charged": "amp_hours_charged", "watt_hours": "watt_hours",
    "watt_hours_charged": "watt_hours_charged", "tachometer": "tachometer", "tachometer_abs": "tachometer_abs",
}


@FAST
@given(st.binary(min_size=values_length(LEGACY) - 1, max_size=values_length(LEGACY) - 1))
def test_legacy_values_agree_with_pyvesc(body: bytes) -> None:
    payload = b"\x04" + body
    ours = Values.from_bytes(payload, LEGACY)
    data = encode(ours, LEGACY)
    theirs, consumed = pyvesc.decode(data)
    assert consumed == len(data)
    assert isinstance(theirs, pyvesc.GetValues)
    for their_name, our_name in PYVESC_FIELDS.items():
        assert getattr(theirs, their_name) == getattr(ours, our_name), their_name
    assert theirs.mc_fault_code == bytes([ours.fault_code])
