"""Coverage-guided fuzz targets for the two wire codecs, for atheris (libFuzzer for Python).

Each target takes one fuzzer input (bytes), splits it into a chunking prefix and a byte stream,
feeds the stream to the codec in those chunks and checks the codec's contract after every feed:

- `scip`: `drivers.scip.ScipParser` (with a small cap, so the overflow paths are reachable)
  never raises, returns only its event types, reports errors as `BadReply` carrying a
  `ProtocolError`, and holds at most cap + chunk bytes of unfinished line and at most `cap`
  bytes of unfinished reply once drained.
- `vesc`: `drivers.vesc.FrameDecoder` never raises and holds at most one frame's worth of bytes
  (max_payload + 6); every payload it returns, decoded with `parse_reply` and `parse_command`
  for an old, a 3.x and a current firmware, raises nothing but `drivers.errors.DriverError`s.

A violated contract raises `AssertionError` or lets the unexpected exception escape, which
atheris reports as a crash (and writes the input to `crash-*`). Run one target by hand:

    .venv/bin/python tests/fuzz_targets.py scip -runs=100000 [CORPUS_DIR]
    .venv/bin/python tests/fuzz_targets.py vesc -max_total_time=60

`tests/test_fuzz.py` runs each target for a bounded number of inputs from a seed corpus of
valid frames (`seed_corpus()`). The targets are plain functions of bytes, so they work without
atheris too (the tests also call them directly).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path

if __name__ == "__main__":  # instrument the codecs for coverage feedback before importing them
    import atheris

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    with atheris.instrument_imports(include=["drivers"]):
        pass

import numpy as np

from drivers.errors import DriverError, ProtocolError
from drivers.scip import NEED_DATA, BadReply, InfoReply, Reply, ScanBlock, ScipParser
from drivers.scip_encode import encode_info_reply, encode_legacy_reply, encode_reply, encode_scan
from drivers.vesc import (
    DEFAULT_MAX_PAYLOAD,
    Firmware,
    FrameDecoder,
    FwVersion,
    GetValuesRequest,
    SetCurrentBrake,
    SetDuty,
    SetRpm,
    SetServoPos,
    Values,
    encode,
    parse_command,
    parse_reply,
)

SCIP_CAP = 512  # small, so a fuzzer reaches the overflow paths with short inputs
VESC_FRAME_MAX = DEFAULT_MAX_PAYLOAD + 6  # the long frame's overhead around the payload
FIRMWARES = ((2, 18), (3, 40), (5, 3))
_EVENT_TYPES = (Reply, InfoReply, ScanBlock, BadReply)


def chunks(data: bytes) -> Iterator[bytes]:
    """The stream after the first byte, cut into pieces of 1..64 bytes whose sizes follow from
    that byte (0: one piece), so the fuzzer controls the chunking too."""
    if not data:
        return
    pattern, rest = data[0], data[1:]
    pos, i = 0, 0
    while pos < len(rest):
        size = 1 + (pattern * (i + 1) + i) % 64 if pattern else len(rest)
        yield rest[pos:pos + size]
        pos += size
        i += 1


def drain_scip(parser: ScipParser, cap: int, chunk: int) -> list[object]:
    """Every event the parser has ready, checking its contract on each and its buffers after."""
    events: list[object] = []
    while (event := parser.next_event()) is not NEED_DATA:
        assert isinstance(event, _EVENT_TYPES), type(event)
        if isinstance(event, BadReply):
            assert isinstance(event.error, ProtocolError), repr(event.error)
        events.append(event)
    # White box: the parser has no public size; its line buffer and half-read reply are these.
    # Unterminated bytes are dropped once they pass the cap, checked when bytes arrive, so
    # after a drain at most the cap plus the last chunk can be waiting.
    assert len(parser._lines) <= cap + chunk, (len(parser._lines), cap, chunk)
    assert parser._reply_bytes <= cap, (parser._reply_bytes, cap)
    return events


def scip_target(data: bytes) -> None:
    parser = ScipParser(max_reply_bytes=SCIP_CAP)
    for piece in chunks(data):
        parser.feed(piece)
        drain_scip(parser, SCIP_CAP, len(piece))


def decode_payload_as(payload: bytes, firmware: Firmware | None) -> None:
    """Both decoders on one payload for one firmware (None: before FW_VERSION is known, which
    only replies can be); only the drivers' own errors pass."""
    try:
        parse_reply(payload, firmware)
    except DriverError:
        pass
    if firmware is not None:
        try:
            parse_command(payload, firmware)
        except DriverError:
            pass


def decode_payload(payload: bytes) -> None:
    """`decode_payload_as` for every firmware."""
    for firmware in (None, *FIRMWARES):
        decode_payload_as(payload, firmware)


def vesc_target(data: bytes) -> None:
    decoder = FrameDecoder()
    for piece in chunks(data):
        for payload in decoder.feed(piece):
            assert 1 <= len(payload) <= DEFAULT_MAX_PAYLOAD
            decode_payload(payload)
        assert decoder.buffered <= VESC_FRAME_MAX, decoder.buffered


TARGETS: dict[str, Callable[[bytes], None]] = {"scip": scip_target, "vesc": vesc_target}


def seed_corpus() -> dict[str, list[bytes]]:
    """Valid traffic for each target, a chunking byte in front: where the fuzzer starts."""
    rng = np.random.default_rng(7)
    scip = [
        encode_scan("MD0000108001001", 1234, rng.integers(0, 4096, 1081)),
        encode_scan("MS0044072500000", 77, rng.integers(0, 4096, 682), width=2),
        encode_scan("GE0000001000", 5, rng.integers(0, 3000, 11),
                    intensities=rng.integers(0, 3000, 11), status="00"),
        encode_reply("MD0000108001000", "00"),
        encode_reply("BM", "02"),
        encode_info_reply("PP", {"MODL": "UST-10LX", "DMIN": "20", "DMAX": "30000",
                                 "ARES": "1440", "AMIN": "0", "AMAX": "1080", "AFRT": "540",
                                 "SCAN": "2400"}),
        encode_legacy_reply("SCIP2.0", "0"),
    ]
    fw = (5, 3)
    values = Values(motor_current_a=1.5, input_current_a=0.5, duty=0.1, erpm=4000.0,
                    input_voltage_v=11.1, amp_hours=0.1, amp_hours_charged=0.0,
                    watt_hours=1.0, watt_hours_charged=0.0, tachometer=100, tachometer_abs=100,
                    fault_code=0, temp_fet_c=30.0, temp_motor_c=28.0, avg_id_a=0.0,
                    avg_iq_a=1.0, pid_pos_deg=0.0, controller_id=0, temp_mos1_c=30.0,
                    temp_mos2_c=30.0, temp_mos3_c=30.0, avg_vd_v=0.0, avg_vq_v=0.0, status=0)
    vesc = [
        encode(SetDuty(0.12), fw) + encode(SetServoPos(0.53), fw),
        encode(SetCurrentBrake(30.0), fw) + encode(SetRpm(4614.0), fw),
        encode(GetValuesRequest(), fw) + encode(values, fw),
        encode(FwVersion(5, 3, "60", bytes(12), 0, 0, 0, 0, 0, 0, 0), fw),
        encode(values, (3, 40)) + encode(SetServoPos(0.5), (2, 18)),
    ]
    return {"scip": [bytes([b]) + s for b in (0, 0x5A) for s in scip],
            "vesc": [bytes([b]) + v for b in (0, 0xA5) for v in vesc]}


def write_corpus(target: str, folder: Path) -> Path:
    """The seed corpus of `target` as files in `folder` (libFuzzer's corpus directory)."""
    folder.mkdir(parents=True, exist_ok=True)
    for i, data in enumerate(seed_corpus()[target]):
        (folder / f"seed-{i}").write_bytes(data)
    return folder


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in TARGETS:
        raise SystemExit(f"usage: {sys.argv[0]} {{{'|'.join(TARGETS)}}} [libFuzzer options]")
    target = TARGETS[sys.argv.pop(1)]
    atheris.Setup(sys.argv, target)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
