"""Tests of the SCIP 2.0 codec (drivers.scip, drivers.scip_encode): golden bytes, chunking,
conversion to SI, and hostile input. Golden vectors: docs/design/protocols.md#scip-examples A-D."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.errors import (
    BufferOverflowError,
    ChecksumError,
    FramingError,
    ProtocolError,
    StatusError,
)
from drivers.hokuyo_models import MODELS
from drivers.scip import (
    MAX_REPLY_BYTES,
    NEED_DATA,
    BadReply,
    Event,
    InfoReply,
    NeedData,
    Reply,
    ScanBlock,
    ScipParser,
    checksum,
    decode_number,
    decode_values,
)
from drivers.scip_convert import ScanConverter, TimestampUnwrapper, params_from_pp
from drivers.scip_encode import (
    encode_info_reply,
    encode_number,
    encode_reply,
    encode_scan,
    parse_request,
    request,
    request_scan,
    request_scip2,
    request_stream,
    request_tm,
)

HYPOTHESIS = settings(max_examples=60, deadline=None,
                      suppress_health_check=[HealthCheck.too_slow])

PP_URG = (b"PP\n00P\nMODL:URG-04LX(Hokuyo Automatic Co.,Ltd.);N\nDMIN:20;4\nDMAX:5600;_\n"
          b"ARES:1024;\\\nAMIN:44;7\nAMAX:725;o\nAFRT:384;6\nSCAN:600;e\n\n")
MD_REQUEST = b"MD0384038700001\n"
MD_ACK = b"MD0384038700001\n00P\n\n"
MD_SCAN = b"MD0384038700000\n99b\n0N90W\n0?X0CB1Dh00Cl\n\n"


def events(data: bytes, chunks: list[int] | None = None) -> list[Event]:
    """Feed `data` (whole, or cut at the given sizes) and collect every event."""
    parser = ScipParser()
    out: list[Event] = []
    pieces = [data] if chunks is None else _cut(data, chunks)
    for piece in pieces:
        parser.feed(piece)
        while not isinstance(event := parser.next_event(), NeedData):
            out.append(event)
    return out


def _cut(data: bytes, sizes: list[int]) -> list[bytes]:
    pieces, pos = [], 0
    for size in sizes:
        pieces.append(data[pos:pos + size])
        pos += size
    pieces.append(data[pos:])
    return pieces


def key(event: Event) -> tuple[object, ...]:
    """A comparable form of an event (ScanBlock holds arrays)."""
    if isinstance(event, ScanBlock):
        return ("scan", event.echo, event.status, event.timestamp_ms,
                event.distances_mm.tolist(),
                None if event.intensities is None else event.intensities.tolist())
    if isinstance(event, BadReply):
        return ("bad", type(event.error).__name__)
    return ("reply", event)


def only(data: bytes) -> Event:
    found = events(data)
    assert len(found) == 1, found
    return found[0]


# --- golden examples (docs/design/protocols.md#scip-examples) ---------------------------------


def test_a_pp_reply_verifies_and_parses() -> None:
    event = only(PP_URG)
    assert isinstance(event, InfoReply)
    assert event.info["DMIN"] == "20" and event.info["MODL"].startswith("URG-04LX")
    assert params_from_pp(event.info) == MODELS["URG-04LX"]
    assert checksum(b"DMIN:20") == ord("4") and checksum(b"DMIN:20;") == ord("o")


def test_a_info_sum_including_semicolon_is_accepted_as_urg_c_does() -> None:
    event = only(b"VV\n00P\nPROT:SCIP 2.0;" + bytes((checksum(b"PROT:SCIP 2.0;"),)) + b"\n\n")
    assert isinstance(event, InfoReply) and event.info == {"PROT": "SCIP 2.0"}


def test_a_info_line_with_a_wrong_sum_is_a_checksum_error() -> None:
    event = only(PP_URG.replace(b"DMIN:20;4", b"DMIN:20;5"))
    assert isinstance(event, BadReply) and isinstance(event.error, ChecksumError)


UTM_LINES = [b"MODL:UTM-30LX-EW;I", b"DMIN:23;7", b"DMAX:60000;J", b"ARES:1440;^", b"AMIN:0;?",
             b"AMAX:1080;Z", b"AFRT:540;0", b"SCAN:2400;U"]
UST_LINES = [b"MODL:UST-10LX;D", b"DMIN:20;4", b"DMAX:30000;G", *UTM_LINES[3:]]


@pytest.mark.parametrize(("model", "lines"), [("UTM-30LX", UTM_LINES), ("UST-10LX", UST_LINES)])
def test_b_pp_lines_of_utm_and_ust(model: str, lines: list[bytes]) -> None:
    reply = b"PP\n00P\n" + b"\n".join(lines) + b"\n\n"
    event = only(reply)
    assert isinstance(event, InfoReply)
    assert params_from_pp(event.info) == MODELS[model]
    info = dict(line[:-2].decode().split(":", 1) for line in lines)
    assert encode_info_reply("PP", info) == reply


def test_c_md_request_ack_and_scan_bytes() -> None:
    assert request_stream("MD", 384, 387, 0, scans=1) == MD_REQUEST
    assert encode_reply("MD0384038700001", "00") == MD_ACK
    values = np.array([1000, 1234, 5432, 19])
    assert encode_scan("MD0384038700000", 123456, values) == MD_SCAN
    assert MD_SCAN.hex(" ") == (
        "4d 44 30 33 38 34 30 33 38 37 30 30 30 30 30 0a 39 39 62 0a 30 4e 39 30 57 0a "
        "30 3f 58 30 43 42 31 44 68 30 30 43 6c 0a 0a")
    ack, scan = events(MD_ACK + MD_SCAN)
    assert ack == Reply(echo="MD0384038700001", status="00")
    assert isinstance(scan, ScanBlock)
    assert (scan.start, scan.end, scan.cluster, scan.remaining) == (384, 387, 0, 0)
    assert scan.timestamp_ms == 123456
    assert scan.distances_mm.tolist() == [1000, 1234, 5432, 19]
    out = ScanConverter(MODELS["URG-04LX"], 384, 387, 0).to_scan(scan, 5.0, 7)
    assert out.ranges_m.dtype == np.float32
    assert out.valid.tolist() == [True, True, True, False]
    np.testing.assert_allclose(out.ranges_m[:3], [1.0, 1.234, 5.432], rtol=1e-6)
    assert math.isnan(out.ranges_m[3])  # error code 19 is never a distance
    assert (out.sensor_time_s, out.host_time_s, out.seq) == (123.456, 5.0, 7)


D_LINE_1 = b"0@F" + b"0?X" * 20 + b"0"  # 1046, 20 x 1000, then the first char of 710
D_REPLY = b"GD0000002100\n00P\n0N90W\n" + D_LINE_1 + b"b\n;6a\n\n"


def test_d_a_value_straddling_two_data_lines() -> None:
    assert len(D_LINE_1) == 64 and checksum(D_LINE_1) == ord("b") and checksum(b";6") == ord("a")
    scan = only(D_REPLY)
    assert isinstance(scan, ScanBlock)
    assert scan.distances_mm.tolist() == [1046] + [1000] * 20 + [710]
    assert encode_scan("GD0000002100", 123456, scan.distances_mm, status="00") == D_REPLY


# --- encodings and requests ------------------------------------------------------------------


@pytest.mark.parametrize(("value", "text"), [(1234, b"CB"), (5432, b"1Dh"), (16_000_000, b"m2@0")])
def test_spec_number_encodings(value: int, text: bytes) -> None:
    assert encode_number(value, len(text)) == text
    assert decode_number(text) == value
    assert decode_values(text * 3, len(text)).tolist() == [value] * 3


def test_number_encoding_rejects_what_does_not_fit() -> None:
    with pytest.raises(ValueError):
        encode_number(4096, 2)
    with pytest.raises(FramingError):
        decode_values(b"0\x7f0", 3)
    with pytest.raises(FramingError):
        decode_values(b"0000", 3)


@pytest.mark.parametrize(("built", "wire"), [
    (request_scip2(), b"SCIP2.0\n"),
    (request("VV"), b"VV\n"),
    (request("PP", tag="a.b_c+d@e 1"), b"PP;a.b_c+d@e 1\n"),
    (request("II"), b"II\n"),
    (request("BM"), b"BM\n"),
    (request("QT"), b"QT\n"),
    (request("RS"), b"RS\n"),
    (request_tm(0), b"TM0\n"),
    (request_tm(1, tag="t"), b"TM1;t\n"),
    (request_tm(2), b"TM2\n"),
    (request_scan("GD", 44, 725, 1), b"GD0044072501\n"),
    (request_scan("GS", 10, 750, 0, tag="x"), b"GS0010075000;x\n"),
    (request_stream("MD", 0, 1080, 1), b"MD0000108001000\n"),
    (request_stream("MS", 10, 750, 2, interval=9, scans=99, tag="s"), b"MS0010075002999;s\n"),
    (request_stream("ME", 0, 1080, 3, interval=1, scans=5), b"ME0000108003105\n"),
])
def test_request_builders(built: bytes, wire: bytes) -> None:
    assert built == wire
    parsed = parse_request(wire.rstrip(b"\n"))
    assert parsed is not None and parsed.line == wire.rstrip(b"\n").decode()


@pytest.mark.parametrize("call", [
    lambda: request("PP", tag="x" * 17),
    lambda: request("PP", tag="bad!"),
    lambda: request("GD"),
    lambda: request_tm(3),
    lambda: request_scan("MD", 0, 10),
    lambda: request_scan("GD", 10, 9),
    lambda: request_stream("MD", 0, 10000),
    lambda: request_stream("MD", 0, 10, interval=10),
    lambda: request_stream("MD", 0, 10, scans=100),
])
def test_request_builders_reject_bad_arguments(call: object) -> None:
    assert callable(call)
    with pytest.raises(ValueError):
        call()


# --- chunking and line ends ------------------------------------------------------------------

STREAM = (PP_URG + MD_ACK + MD_SCAN + D_REPLY + b"QT\n00P\n\n"
          + encode_scan("MD0384038700000", 16_777_000, np.array([20, 5600, 5601, 0])))


def test_whole_and_byte_at_a_time_give_the_same_events() -> None:
    whole = [key(e) for e in events(STREAM)]
    assert len(whole) == 6 and all(k[0] != "bad" for k in whole)
    assert [key(e) for e in events(STREAM, [1] * len(STREAM))] == whole


@HYPOTHESIS
@given(st.lists(st.integers(0, 80), max_size=60))
def test_random_chunks_give_the_same_events(sizes: list[int]) -> None:
    assert [key(e) for e in events(STREAM, sizes)] == [key(e) for e in events(STREAM)]


@pytest.mark.parametrize("ending", [b"\r\n", b"\r"])
def test_cr_lf_and_cr_line_ends(ending: bytes) -> None:
    converted = STREAM.replace(b"\n", ending)
    assert [key(e) for e in events(converted, [1] * len(converted))] == [
        key(e) for e in events(STREAM)]


def test_scip1_replies_are_understood() -> None:
    qt, scip2 = events(b"QT\nE\n\nSCIP2.0\n0\n\n")
    assert qt == Reply(echo="QT", status="E", legacy=True)
    assert scip2 == Reply(echo="SCIP2.0", status="0", legacy=True)


def test_tm1_reply_and_status_checks() -> None:
    tm1 = only(encode_reply("TM1", "00", [b"0N90"]))
    assert isinstance(tm1, Reply) and decode_number(tm1.lines[0].encode()) == 123456
    bm = only(encode_reply("BM", "02"))
    assert isinstance(bm, Reply) and bm.expect("00", "02") is bm
    with pytest.raises(StatusError) as raised:
        bm.expect()
    assert raised.value.status == "02"


# --- conversions -----------------------------------------------------------------------------


def test_timestamp_unwrap_across_the_24_bit_wrap() -> None:
    unwrap = TimestampUnwrapper()
    raw = [16_777_100, 16_777_190, 14, 104, 104, 100, 16_777_215, 3]
    assert [unwrap.unwrap(t) for t in raw] == [
        16_777_100, 16_777_190, 16_777_230, 16_777_320, 16_777_320, 16_777_316,
        33_554_431, 33_554_435]


def test_scans_unwrap_through_the_converter() -> None:
    first, second = [e for e in events(STREAM) if isinstance(e, ScanBlock)
                     and e.echo.startswith("MD")]
    conv = ScanConverter(MODELS["URG-04LX"], 384, 387, 1)
    conv.to_scan(second, 0.0, 0)  # 16_777_000 ms
    assert conv.to_scan(first, 0.0, 1).sensor_time_s == (123456 + (1 << 24)) / 1000.0


def test_angles_ust10lx() -> None:
    conv = ScanConverter(MODELS["UST-10LX"], 0, 1080, 1)
    angles = np.degrees(conv.angles_rad)
    assert angles.size == 1081
    assert angles[0] == pytest.approx(-135.0) and angles[-1] == pytest.approx(135.0)
    assert angles[540] == 0.0
    assert not conv.angles_rad.flags.writeable


def test_angles_urg04lx_and_clusters() -> None:
    params = MODELS["URG-04LX"]
    angles = np.degrees(ScanConverter(params, 44, 725, 1).angles_rad)
    assert angles[0] == pytest.approx(-119.53, abs=0.01)
    assert angles[-1] == pytest.approx(119.88, abs=0.01)
    clustered = ScanConverter(params, 383, 389, 3).angles_rad  # groups 383-385, 386-388, 389
    np.testing.assert_allclose(clustered, params.step_angle_rad(np.array([384, 387, 389])))


def test_angle_array_is_shared_by_every_scan_of_a_stream() -> None:
    conv = ScanConverter(MODELS["URG-04LX"], 384, 387, 0)
    scan = only(MD_SCAN)
    assert isinstance(scan, ScanBlock)
    assert conv.to_scan(scan, 0.0, 0).angles_rad is conv.to_scan(scan, 0.0, 1).angles_rad
    with pytest.raises(FramingError):
        ScanConverter(MODELS["URG-04LX"], 384, 388, 0).to_scan(scan, 0.0, 0)


def test_validity_against_dmin_dmax() -> None:
    scan = [e for e in events(STREAM) if isinstance(e, ScanBlock)][-1]
    out = ScanConverter(MODELS["URG-04LX"], 384, 387, 1).to_scan(scan, 0.0, 0)
    assert out.valid.tolist() == [True, True, False, False]  # 20, 5600 ok; 5601, 0 are not


@pytest.mark.parametrize("model", sorted(MODELS))
@pytest.mark.parametrize("two_char", [False, True])
def test_every_encodable_value_converts_by_the_definition(model: str, two_char: bool) -> None:
    params = MODELS[model]
    mm = np.arange(1 << (12 if two_char else 18), dtype=np.uint32)
    command = "MS" if two_char else "MD"
    block = ScanBlock(echo=command, command=command, status="99", start=0, end=mm.size - 1,
                      cluster=1, remaining=0, timestamp_ms=0, distances_mm=mm)
    scan = ScanConverter(params, 0, mm.size - 1, 1, two_char=two_char).to_scan(block, 0.0, 0)
    dmin, dmax = round(params.range_min_m * 1000), round(params.range_max_m * 1000)
    valid = (mm >= dmin) & (mm <= (min(dmax, 4095) if two_char else dmax))
    assert np.array_equal(scan.valid, valid)
    assert np.array_equal(scan.ranges_m[valid], mm[valid].astype(np.float32) * np.float32(0.001))
    assert scan.ranges_m.dtype == np.float32 and np.isnan(scan.ranges_m[~valid]).all()


def test_ms_two_character_encoding() -> None:
    values = np.array([20, 4095, 1234, 3])
    frame = encode_scan("MS0000000301000", 99, values, width=2)
    assert frame.split(b"\n")[3][:-1] == b"0DooCB03"  # 20, 4095, 1234, 3
    scan = only(frame)
    assert isinstance(scan, ScanBlock) and scan.distances_mm.tolist() == values.tolist()
    out = ScanConverter(MODELS["UST-10LX"], 0, 3, 0, two_char=True).to_scan(scan, 0.0, 0)
    assert out.valid.tolist() == [True, True, True, False]


def test_me_distance_and_intensity() -> None:
    frame = encode_scan("ME0000000201000", 5, np.array([1000, 2000, 1]),
                        intensities=np.array([7, 8, 0]))
    scan = only(frame)
    assert isinstance(scan, ScanBlock) and scan.intensities is not None
    assert scan.distances_mm.tolist() == [1000, 2000, 1]
    assert scan.intensities.tolist() == [7, 8, 0]


def test_params_from_pp_names_the_missing_key() -> None:
    info = dict(MODELS_INFO)
    del info["AFRT"]
    with pytest.raises(FramingError, match="AFRT"):
        params_from_pp(info)
    with pytest.raises(FramingError, match="SCAN"):
        params_from_pp({**MODELS_INFO, "SCAN": "fast"})


MODELS_INFO = {"MODL": "X", "DMIN": "20", "DMAX": "30000", "ARES": "1440", "AMIN": "0",
               "AMAX": "1080", "AFRT": "540", "SCAN": "2400"}

# --- hostile input ---------------------------------------------------------------------------


def good_frames(count: int) -> list[bytes]:
    return [encode_scan("MD0000000900000", 1000 + i, np.arange(10) * 100 + i)
            for i in range(count)]


@HYPOTHESIS
@given(st.binary(max_size=2000), st.lists(st.integers(1, 300), max_size=20))
def test_random_bytes_only_produce_events(noise: bytes, sizes: list[int]) -> None:
    for event in events(noise, sizes):
        assert isinstance(event, (Reply, InfoReply, ScanBlock, BadReply))


@HYPOTHESIS
@given(st.lists(st.binary(max_size=120), min_size=5, max_size=5))
def test_garbage_between_frames_never_costs_a_good_frame(garbage: list[bytes]) -> None:
    frames = good_frames(5)
    stream = b"".join(g + f for g, f in zip(garbage, frames, strict=True))
    recovered = [key(e) for e in events(stream) if isinstance(e, ScanBlock)]
    assert recovered == [key(e) for e in events(b"".join(frames))]


@HYPOTHESIS
@given(st.lists(st.integers(0, 3), min_size=6, max_size=6),
       st.lists(st.integers(1, 200), max_size=10))
def test_truncated_frames_are_dropped_and_the_rest_kept(cuts: list[int], sizes: list[int]) -> None:
    frames = good_frames(6)
    # 0: intact; 1..3: cut to a third, half, or just before the end
    sent = [f if c == 0 else f[: [0, len(f) // 3, len(f) // 2, len(f) - 2][c]]
            for f, c in zip(frames, cuts, strict=True)]
    got = [key(e) for e in events(b"".join(sent) + frames[0], sizes) if isinstance(e, ScanBlock)]
    intact = [key(e) for e, c in zip(events(b"".join(frames)), cuts, strict=True) if c == 0]
    assert got == [*intact, key(events(frames[0])[0])]


@HYPOTHESIS
@given(st.sets(st.integers(0, 7)), st.integers(1, 63))
def test_wrong_checksums_are_counted_and_skipped(bad: set[int], delta: int) -> None:
    frames = good_frames(8)
    sent = []
    for i, frame in enumerate(frames):
        at = frame.rindex(b"\n", 0, len(frame) - 2) - 1  # the last data line's sum character
        spoilt = bytes((0x30 + (frame[at] - 0x30 + delta) % 64,))
        sent.append(frame[:at] + spoilt + frame[at + 1:] if i in bad else frame)
    parser = ScipParser()
    parser.feed(b"".join(sent))
    out = []
    while (event := parser.next_event()) is not NEED_DATA:
        out.append(event)
    assert [isinstance(e, ScanBlock) for e in out] == [i not in bad for i in range(8)]
    assert parser.stats.checksum_errors == len(bad)
    assert all(isinstance(e.error, ChecksumError) for e in out if isinstance(e, BadReply))


@HYPOTHESIS
@given(st.text("0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ", min_size=2, max_size=2))
def test_unknown_status_codes_surface_raw(status: str) -> None:
    scan_status = only(encode_reply("MD0000108000000", status))
    other = only(encode_reply("BM", status))
    if status == "00":
        assert isinstance(scan_status, Reply)  # the MD acknowledgement
    elif status == "99":  # a scan block must carry a timestamp and data
        assert isinstance(scan_status, BadReply) and isinstance(scan_status.error, FramingError)
    else:
        assert isinstance(scan_status, BadReply) and isinstance(scan_status.error, StatusError)
        assert scan_status.error.status == status
    if status == "99":
        assert isinstance(other, BadReply) and isinstance(other.error, FramingError)
    else:
        assert isinstance(other, Reply) and other.status == status


def test_buffer_stays_bounded_without_line_ends() -> None:
    parser = ScipParser()
    errors = []
    for _ in range(300):  # about 1.2 MiB of noise with no LF or CR
        parser.feed(b"x" * 4096)
        assert len(parser._lines) <= MAX_REPLY_BYTES + 4096
        while (event := parser.next_event()) is not NEED_DATA:
            assert isinstance(event, BadReply)
            errors.append(event.error)
    assert errors and all(isinstance(e, BufferOverflowError) for e in errors)
    parser.feed(b"\n\n" + MD_SCAN)
    assert isinstance(parser.next_event(), (BadReply, ScanBlock))
    assert parser.stats.overflows == len(errors)


def test_endless_lines_without_a_blank_line_are_bounded() -> None:
    parser = ScipParser()
    for _ in range(100):
        parser.feed(b"y" * 1000 + b"\n")
        while (event := parser.next_event()) is not NEED_DATA:
            assert isinstance(event, BadReply) and isinstance(event.error, BufferOverflowError)
    assert parser._reply_bytes <= MAX_REPLY_BYTES
    assert parser.stats.overflows == 1
    parser.feed(b"\n" + MD_SCAN)
    assert [type(e) for e in events_of(parser)] == [BadReply, ScanBlock]


def events_of(parser: ScipParser) -> list[Event]:
    out = []
    while not isinstance(event := parser.next_event(), NeedData):
        out.append(event)
    return out


def test_only_protocol_errors_are_ever_reported() -> None:
    noisy = b"".join(good_frames(3)).replace(b"9", b"\x00", 2) + bytes(range(256)) * 4
    for event in events(noisy):
        if isinstance(event, BadReply):
            assert isinstance(event.error, ProtocolError)


def test_noise_glued_to_an_echo_is_skipped_and_counted() -> None:
    parser = ScipParser()
    parser.feed(MD_SCAN + b"\x00junk;\x7f" + MD_SCAN + b"more\njunk\r" + MD_SCAN)
    found = events_of(parser)
    assert [type(e) for e in found] == [ScanBlock, BadReply, ScanBlock, BadReply, ScanBlock]
    assert parser.stats.resyncs == 2 and parser.stats.framing_errors == 2
    assert parser.stats.good == 3


# --- whole scan replies against the line-by-line parse -----------------------------------------


class LineByLine(ScipParser):
    """The reference: every reply parsed line by line, never taken whole."""

    def _next_scan(self) -> None:
        return None


@st.composite
def scan_frames(draw: st.DrawFn) -> bytes:
    """A scan reply of any command, with data lines full, short or exactly 64 characters."""
    command = draw(st.sampled_from(["MD", "MS", "ME", "GD", "GS", "GE"]))
    steps = draw(st.integers(1, 200) | st.sampled_from([21, 32, 43, 64, 85, 128, 1081]))
    cluster, start = draw(st.integers(0, 3)), draw(st.integers(0, 99))
    echo = f"{command}{start:04d}{start + steps * max(cluster, 1) - 1:04d}{cluster:02d}"
    if command[0] == "M":
        echo += f"{draw(st.integers(0, 9))}{draw(st.integers(0, 99)):02d}"
    echo += draw(st.sampled_from(["", ";", ";tag 1"]))
    width = 2 if command[1] == "S" else 3
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    values = rng.integers(0, 1 << 6 * width, steps)
    return encode_scan(echo, draw(st.integers(0, (1 << 24) - 1)), values, width=width,
                       status="99" if command[0] == "M" else "00",
                       intensities=values[::-1] if command[1] == "E" else None)


def exact(event: Event) -> tuple[object, ...]:
    """`key`, with the dtype of a scan's values and the text of an error."""
    if isinstance(event, ScanBlock):
        return (*key(event), event.remaining, event.distances_mm.dtype)
    if isinstance(event, BadReply):
        return ("bad", type(event.error).__name__, str(event.error), event.echo)
    return key(event)


def parsed(parser: ScipParser, data: bytes, sizes: list[int]) -> tuple[list[object], object]:
    out = []
    for piece in _cut(data, sizes):
        parser.feed(piece)
        out += [exact(e) for e in events_of(parser)]
    return out, parser.stats


@HYPOTHESIS
@given(st.lists(scan_frames(), min_size=1, max_size=3), st.lists(st.integers(1, 400), max_size=8))
def test_whole_scan_replies_give_what_the_line_by_line_parse_gives(
        frames: list[bytes], sizes: list[int]) -> None:
    parser = ScipParser()
    parser.feed(frames[0])
    assert isinstance(ScipParser._next_scan(parser), ScanBlock)  # taken whole, or this is moot
    stream = b"".join(frames)
    assert parsed(ScipParser(), stream, sizes) == parsed(LineByLine(), stream, [])


@HYPOTHESIS
@given(scan_frames(), st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255),
                                         st.sampled_from(["set", "insert", "delete"])),
                               min_size=1, max_size=3))
def test_damaged_scan_replies_give_what_the_line_by_line_parse_gives(
        frame: bytes, damage: list[tuple[int, int, str]]) -> None:
    buf = bytearray(frame)
    for pos, byte, op in damage:
        pos %= len(buf)
        if op == "set":
            buf[pos] = byte
        elif op == "insert":
            buf[pos:pos] = bytes((byte,))
        else:
            del buf[pos]
    stream = bytes(buf) + b"\n" + frame  # a clean reply after it, as the sensor's next
    assert parsed(ScipParser(), stream, []) == parsed(LineByLine(), stream, [])


UST_FRAME = encode_scan("MD0000108001000", 123456, np.arange(1081) * 27)  # 50 lines + 43 chars


@pytest.mark.parametrize("line", [0, 1, 25, 49, 50])
def test_a_bad_sum_on_any_data_line_is_a_checksum_error_naming_it(line: int) -> None:
    lines = UST_FRAME.split(b"\n")
    data = lines[3 + line]  # after the echo, status and timestamp lines
    lines[3 + line] = data[:-1] + bytes((0x30 + (data[-1] - 0x2F) % 64,))
    event = only(b"\n".join(lines))
    assert isinstance(event, BadReply) and isinstance(event.error, ChecksumError)
    assert repr(lines[3 + line][:16]) in str(event.error)


@pytest.mark.parametrize("line", [0, 50])
@pytest.mark.parametrize("char", [b"/", b"p", b"\x00", b"\xff"])
def test_a_non_digit_under_a_right_sum_is_a_framing_error(line: int, char: bytes) -> None:
    lines = UST_FRAME.split(b"\n")
    data = char + lines[3 + line][1:-1]
    lines[3 + line] = data + bytes((checksum(data),))
    stream = b"\n".join(lines)
    event = only(stream)
    assert isinstance(event, BadReply) and isinstance(event.error, FramingError)
    assert parsed(ScipParser(), stream, []) == parsed(LineByLine(), stream, [])


@pytest.mark.parametrize("line", [0, 25, 49])
@pytest.mark.parametrize("byte", [b"0", b"\r", b"\x00"])
def test_a_data_line_end_replaced(line: int, byte: bytes) -> None:
    at = UST_FRAME.index(b"\n", len("MD0000108001000\n99b\n0N90W\n") + line * 66)
    stream = UST_FRAME[:at] + byte + UST_FRAME[at + 1:]
    # A CR still ends the line; anything else joins two lines, whose sum is then wrong.
    assert isinstance(only(stream), ScanBlock if byte == b"\r" else BadReply)
    assert parsed(ScipParser(), stream, []) == parsed(LineByLine(), stream, [])
