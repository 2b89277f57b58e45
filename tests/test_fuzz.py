"""The two wire decoders under fuzzing: random bytes, mutated valid traffic, any chunking.

Contracts under test (from the codecs' own docstrings):

- SCIP (`drivers.scip.ScipParser`): `feed`/`next_event` never raise; every error comes out as
  a `BadReply` carrying a `ProtocolError`; a valid reply after any garbage and a blank line is
  parsed intact; unfinished input never holds more than the cap (a stream without LFs, or
  lines without the blank line that ends a reply, cannot grow memory without bound).
- VESC (`drivers.vesc`): `FrameDecoder.feed` never raises and holds at most one frame's worth
  of bytes; valid frames pass through unchanged whatever the chunking; a valid frame after
  garbage is still found; `parse_reply`/`parse_command` raise nothing but `drivers.errors`.

Hypothesis runs ~6,400 generated inputs in total here; then atheris (coverage-guided, libFuzzer)
runs each target of `tests/fuzz_targets.py` for a bounded number of inputs in a subprocess.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import fuzz_targets
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.scip import MAX_REPLY_BYTES, BadReply, InfoReply, Reply, ScanBlock, ScipParser
from drivers.scip_encode import encode_info_reply, encode_legacy_reply, encode_reply, encode_scan
from drivers.vesc import (
    DEFAULT_MAX_PAYLOAD,
    Alive,
    FrameDecoder,
    FwVersion,
    GetValuesRequest,
    SetCurrent,
    SetCurrentBrake,
    SetDuty,
    SetRpm,
    SetServoPos,
    Values,
    encode,
    frame,
)

HERE = Path(__file__).resolve().parent


def fuzz(examples: int) -> settings:
    """Hypothesis settings for a fuzz test: `examples` inputs, no per-input deadline."""
    return settings(max_examples=examples, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


SMALL_CAP = 1024
FIRMWARES = [(2, 18), (3, 6), (3, 7), (3, 34), (3, 40), (3, 48), (3, 60), (5, 3), (6, 0)]

# --- strategies -------------------------------------------------------------------------------


def chunked(data: bytes, sizes: list[int]) -> list[bytes]:
    """`data` cut into pieces of the given sizes, cycling; the last piece takes the rest."""
    out, pos, i = [], 0, 0
    while pos < len(data):
        size = sizes[i % len(sizes)] if sizes else len(data)
        out.append(data[pos:pos + size])
        pos += size
        i += 1
    return out


chunk_sizes = st.lists(st.integers(1, 300), min_size=1, max_size=8)


@st.composite
def scip_replies(draw: st.DrawFn) -> tuple[bytes, type]:
    """One valid SCIP reply from the encoders, and the event type it must parse into."""
    kind = draw(st.sampled_from(["md", "ms", "ge", "ack", "plain", "info", "legacy"]))
    if kind in ("md", "ms", "ge"):
        start = draw(st.integers(0, 200))
        end = start + draw(st.integers(0, 400))
        cluster = draw(st.integers(0, 3))
        n = -(-(end - start + 1) // max(cluster, 1))
        width = 2 if kind == "ms" else 3
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))  # cheap to draw
        values = rng.integers(0, 1 << 6 * width, n)
        stamp = draw(st.integers(0, (1 << 24) - 1))
        if kind == "ge":
            echo = f"GE{start:04d}{end:04d}{cluster:02d}"
            return encode_scan(echo, stamp, values, status="00", intensities=values[::-1]), ScanBlock
        cmd = "MD" if kind == "md" else "MS"
        echo = f"{cmd}{start:04d}{end:04d}{cluster:02d}0{draw(st.integers(0, 99)):02d}"
        return encode_scan(echo, stamp, values, width=width), ScanBlock
    if kind == "ack":
        return encode_reply("MD0000108001000", "00"), Reply
    if kind == "plain":
        return encode_reply(draw(st.sampled_from(["BM", "QT", "RS", "TM0", "TM2"])),
                            draw(st.sampled_from(["00", "01", "02"]))), Reply
    if kind == "info":
        keys = draw(st.lists(st.from_regex(r"[A-Z]{4}", fullmatch=True), min_size=1,
                             max_size=6, unique=True))
        info = {k: draw(st.from_regex(r"[A-Za-z0-9 .\-]{0,20}", fullmatch=True)) for k in keys}
        return encode_info_reply(draw(st.sampled_from(["VV", "PP", "II"])), info), InfoReply
    return encode_legacy_reply("SCIP2.0", "0"), Reply


@st.composite
def mutated(draw: st.DrawFn, data: bytes) -> bytes:
    """`data` with a few random byte flips, insertions, deletions, duplications, truncation."""
    buf = bytearray(data)
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["flip", "insert", "delete", "dup", "cut"]))
        pos = draw(st.integers(0, max(0, len(buf) - 1)))
        if op == "flip" and buf:
            buf[pos] ^= 1 << draw(st.integers(0, 7))
        elif op == "insert":
            buf[pos:pos] = draw(st.binary(min_size=1, max_size=16))
        elif op == "delete" and buf:
            del buf[pos:pos + draw(st.integers(1, 16))]
        elif op == "dup":
            buf[pos:pos] = buf[pos:pos + draw(st.integers(1, 64))]
        elif op == "cut":
            del buf[pos:]
    return bytes(buf)


def scip_events(parser: ScipParser, pieces: list[bytes], cap: int) -> list[object]:
    """Feed the pieces, draining and checking the contract after each (fuzz_targets' check)."""
    events: list[object] = []
    for piece in pieces:
        parser.feed(piece)
        events += fuzz_targets.drain_scip(parser, cap, len(piece))
    return events


# --- SCIP -------------------------------------------------------------------------------------


@fuzz(1500)
@given(data=st.binary(max_size=3000), sizes=chunk_sizes)
def test_scip_random_bytes_never_raise_and_stay_bounded(data: bytes, sizes: list[int]) -> None:
    """Random bytes, random chunking: only typed events, buffers within the cap."""
    parser = ScipParser(max_reply_bytes=SMALL_CAP)
    scip_events(parser, chunked(data, sizes), SMALL_CAP)


@fuzz(600)
@given(st.data())
def test_scip_mutated_replies_then_a_clean_one_parses(data: st.DataObject) -> None:
    """Valid replies, mutated, then a blank line and a clean reply: no exception, and the clean
    reply comes out intact as the last event (the parser recovers from anything)."""
    stream = b"".join(r for r, _ in data.draw(st.lists(scip_replies(), min_size=1, max_size=4)))
    damaged = data.draw(mutated(stream))
    clean, kind = data.draw(scip_replies())
    sizes = data.draw(chunk_sizes)
    parser = ScipParser()
    events = scip_events(parser, chunked(damaged + b"\n\n" + clean, sizes), MAX_REPLY_BYTES)
    assert events, "a clean reply must produce an event"
    assert isinstance(events[-1], kind), events[-1]
    reference = ScipParser()
    reference.feed(clean)
    expected = reference.next_event()
    last = events[-1]
    assert getattr(last, "echo") == getattr(expected, "echo")
    if isinstance(last, ScanBlock):
        assert isinstance(expected, ScanBlock)
        assert np.array_equal(last.distances_mm, expected.distances_mm)
        assert last.timestamp_ms == expected.timestamp_ms


@fuzz(500)
@given(st.lists(scip_replies(), min_size=1, max_size=5), chunk_sizes)
def test_scip_valid_stream_parses_exactly_whatever_the_chunking(
        replies: list[tuple[bytes, type]], sizes: list[int]) -> None:
    """The oracle for the fuzzers above: unmutated traffic gives one good event per reply."""
    parser = ScipParser()
    events = scip_events(parser, chunked(b"".join(r for r, _ in replies), sizes), MAX_REPLY_BYTES)
    assert [type(e) for e in events] == [k for _, k in replies]
    assert parser.stats.good == len(replies)


@fuzz(200)
@given(st.sampled_from([b"", b"\r", b"\n", b"MD0000108001001\n99b\n"]),
       st.integers(1, 255).filter(lambda b: b not in (10, 13)), st.integers(500, 9000))
def test_scip_stream_without_a_frame_end_is_capped(prefix: bytes, fill: int, chunk: int) -> None:
    """200 KB with no line end (after any prefix): the buffer never exceeds the cap plus one
    chunk, the overflow is reported as BufferOverflowError, and nothing accumulates."""
    parser = ScipParser(max_reply_bytes=SMALL_CAP)
    pieces = [prefix] + [bytes([fill]) * chunk] * (200_000 // chunk)
    events = scip_events(parser, pieces, SMALL_CAP)
    assert len(parser._lines) <= SMALL_CAP + chunk
    assert parser.stats.overflows >= 1
    assert all(isinstance(e, BadReply) for e in events)


def test_scip_lines_without_the_blank_line_are_capped_at_the_default_cap() -> None:
    """1 MB of short lines that never end a reply, at the real cap (64 KiB): the half-read
    reply is dropped at the cap each time (BufferOverflowError), never kept growing."""
    parser = ScipParser()
    line = b"0123456789abcdef0123456789abcdef\n"
    events = scip_events(parser, [line * 1000] * 32, MAX_REPLY_BYTES)
    assert parser._reply_bytes <= MAX_REPLY_BYTES
    overflows = [e for e in events if isinstance(e, BadReply)]
    assert len(overflows) >= 32 * 1000 * len(line) // MAX_REPLY_BYTES - 1
    assert parser.stats.overflows == len(overflows)


def test_scip_random_megabyte_at_the_default_cap() -> None:
    """1 MB of random bytes in 4 KiB chunks at the real cap: typed events, bounded buffers."""
    rng = np.random.default_rng(11)
    data = rng.integers(0, 256, 1 << 20, dtype=np.uint8).tobytes()
    parser = ScipParser()
    events = scip_events(parser, chunked(data, [4096]), MAX_REPLY_BYTES)
    assert all(isinstance(e, (Reply, InfoReply, ScanBlock, BadReply)) for e in events)


# --- VESC -------------------------------------------------------------------------------------

VESC_MAX_BUFFER = DEFAULT_MAX_PAYLOAD + 6
_VALUES = Values(motor_current_a=1.5, input_current_a=0.5, duty=0.1, erpm=4000.0,
                 input_voltage_v=11.1, amp_hours=0.1, amp_hours_charged=0.0, watt_hours=1.0,
                 watt_hours_charged=0.0, tachometer=100, tachometer_abs=100, fault_code=0,
                 temp_fet_c=30.0, temp_motor_c=28.0, avg_id_a=0.0, avg_iq_a=1.0,
                 pid_pos_deg=0.0, controller_id=0, temp_mos1_c=30.0, temp_mos2_c=30.0,
                 temp_mos3_c=30.0, avg_vd_v=0.0, avg_vq_v=0.0, status=0,
                 temp_mos4_c=30.0, temp_mos5_c=30.0, temp_mos6_c=30.0, temp_pcb_c=30.0)


@st.composite
def vesc_frames(draw: st.DrawFn) -> bytes:
    """One valid frame: a command the host sends or a reply the VESC sends, any firmware;
    sometimes a raw long frame (payload 256..512 bytes)."""
    fw = draw(st.sampled_from(FIRMWARES))
    kind = draw(st.sampled_from(["duty", "current", "brake", "rpm", "servo", "alive", "get",
                                 "values", "fw", "long"]))
    message = {
        "duty": lambda: SetDuty(draw(st.floats(-1.0, 1.0))),
        "current": lambda: SetCurrent(draw(st.floats(-100.0, 100.0))),
        "brake": lambda: SetCurrentBrake(draw(st.floats(0.0, 100.0))),
        "rpm": lambda: SetRpm(float(draw(st.integers(-100_000, 100_000)))),
        "servo": lambda: SetServoPos(draw(st.floats(0.0, 1.0))),
        "alive": Alive,
        "get": GetValuesRequest,
        "values": lambda: _VALUES,
        "fw": lambda: FwVersion(fw[0], fw[1], "60", bytes(12)),
        "long": None,
    }[kind]
    if message is None:
        return frame(draw(st.binary(min_size=256, max_size=DEFAULT_MAX_PAYLOAD)))
    return encode(message(), fw)


def decode_all(decoder: FrameDecoder, pieces: list[bytes]) -> list[bytes]:
    payloads: list[bytes] = []
    for piece in pieces:
        got = decoder.feed(piece)
        assert decoder.buffered <= VESC_MAX_BUFFER, decoder.buffered
        for payload in got:
            fuzz_targets.decode_payload(payload)
        payloads += got
    return payloads


@fuzz(1500)
@given(data=st.binary(max_size=3000), sizes=chunk_sizes)
def test_vesc_random_bytes_never_raise_and_stay_bounded(data: bytes, sizes: list[int]) -> None:
    decode_all(FrameDecoder(), chunked(data, sizes))


@fuzz(600)
@given(st.data())
def test_vesc_mutated_frames_then_a_clean_one_is_found(data: st.DataObject) -> None:
    """Valid frames, mutated, then one frame's worth of filler (the receive timeout's job: it
    rejects any false start still waiting), a clean frame and filler again: no exception,
    bounded buffer, and the clean frame's payload is the last one out.

    Without the first filler the property does not hold, by the protocol's design: the end
    byte and the long-frame start are both 0x03, so a truncated frame just before may take the
    clean frame's first byte as its end (hypothesis found b"\x02\x01\x1d\xc3\x9c" + a long
    frame) and the firmware would lose that frame too."""
    stream = b"".join(data.draw(st.lists(vesc_frames(), min_size=1, max_size=4)))
    damaged = data.draw(mutated(stream))
    clean = data.draw(vesc_frames())
    flush = bytes(VESC_MAX_BUFFER)  # 0x00 never starts a frame, and is never an end byte
    payloads = decode_all(FrameDecoder(),
                          chunked(damaged + flush + clean + flush, data.draw(chunk_sizes)))
    assert payloads and payloads[-1] == FrameDecoder().feed(clean)[0]


@fuzz(500)
@given(st.lists(vesc_frames(), min_size=1, max_size=6), chunk_sizes)
def test_vesc_valid_frames_pass_unchanged_whatever_the_chunking(frames: list[bytes],
                                                                sizes: list[int]) -> None:
    decoder = FrameDecoder()
    payloads = decode_all(decoder, chunked(b"".join(frames), sizes))
    assert payloads == [FrameDecoder().feed(f)[0] for f in frames]
    assert decoder.skipped_bytes == 0 and decoder.buffered == 0


@fuzz(1000)
@given(st.one_of(st.binary(max_size=120),
                 st.tuples(st.sampled_from([0, 4, 5, 6, 7, 8, 11, 12, 29, 30]),
                           st.binary(max_size=80)).map(lambda t: bytes([t[0]]) + t[1])),
       st.sampled_from([None, *FIRMWARES]))
def test_vesc_payload_decoders_raise_only_driver_errors(payload: bytes, firmware) -> None:  # type: ignore[no-untyped-def]
    """Any payload (often with a real COMM id in front) on any firmware."""
    fuzz_targets.decode_payload_as(payload, firmware)


def test_vesc_false_start_holds_at_most_one_frame() -> None:
    """A long-frame start claiming 512 bytes, then 100 KB of non-start bytes in small chunks:
    the buffer never exceeds one frame and the false start is counted, not kept."""
    decoder = FrameDecoder()
    decode_all(decoder, [bytes([0x03, 0x02, 0x00])] + [b"\x55" * 97] * 1000)
    assert decoder.buffered <= VESC_MAX_BUFFER
    assert decoder.framing_errors >= 1


# --- coverage-guided: atheris ------------------------------------------------------------------


def test_the_fuzz_targets_accept_their_seed_corpus() -> None:
    """The targets themselves, on valid traffic, in this process (and without atheris)."""
    for name, seeds in fuzz_targets.seed_corpus().items():
        for data in seeds:
            fuzz_targets.TARGETS[name](data)


def test_fuzz_target_catches_a_contract_violation() -> None:
    """The harness can fail: a decoder whose buffer outgrows its cap trips the target's check."""
    class Leaky(ScipParser):
        def feed(self, data: bytes) -> None:
            self._lines._buf += data  # bypasses the cap

    parser = Leaky(max_reply_bytes=64)
    parser.feed(b"x" * 1000)
    with pytest.raises(AssertionError):
        fuzz_targets.drain_scip(parser, 64, 10)


ATHERIS_RUNS = {"scip": 3000, "vesc": 10000}


@pytest.mark.parametrize("target", sorted(ATHERIS_RUNS))
def test_atheris_bounded_run(target: str, tmp_path: Path) -> None:
    """Each target under libFuzzer's coverage guidance for a bounded number of inputs, from
    the seed corpus; a crash (contract violation or stray exception) or an input that hangs
    for 5 s fails the test, and libFuzzer writes the input to tmp_path."""
    pytest.importorskip("atheris")
    corpus = fuzz_targets.write_corpus(target, tmp_path / "corpus")
    proc = subprocess.run(
        [sys.executable, str(HERE / "fuzz_targets.py"), target, f"-runs={ATHERIS_RUNS[target]}",
         "-max_total_time=5", "-timeout=5", "-max_len=4096", "-seed=1",
         f"-artifact_prefix={tmp_path}/", str(corpus)],
        capture_output=True, text=True, timeout=50, env=dict(os.environ, PYTHONHASHSEED="0"))
    crashes = sorted(p.name for pattern in ("crash-*", "timeout-*", "oom-*")
                     for p in tmp_path.glob(pattern))
    assert proc.returncode == 0 and not crashes, (crashes, proc.stderr[-3000:])
    done = re.search(r"Done (\d+) runs", proc.stderr)
    assert done is not None, proc.stderr[-2000:]
    print(f"atheris {target}: {done.group(0)}")
    assert int(done.group(1)) >= 500  # it really fuzzed, not just loaded the corpus
