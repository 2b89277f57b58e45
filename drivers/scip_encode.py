"""The bytes each end of a SCIP 2.0 link sends: host requests and sensor replies.

Host side: request builders with fixed-width decimal fields and a validated string field
(`request`, `request_tm`, `request_scan`, `request_stream`, `request_scip2`).
Device side, for the emulated Hokuyo (`drivers.emulated.hokuyo`) and the tests: decoding a
command line (`parse_request`) and reply encoders with correct sums and 64-character data lines.
Both ends share `drivers.scip`'s checksum rule and number encoding, so they cannot drift
apart. Everything produced here is correct; corrupting bytes on purpose is the emulator's
business. No I/O, no timing, no knowledge of what a model answers (`drivers.hokuyo_models`).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from drivers.scip import DATA_LINE_CHARS, TAG_MAX_CHARS, checksum

_REQUEST_RE = re.compile(
    r"(?P<cmd>SCIP2\.0|TM[012]|[A-Z]{2})"
    r"(?:(?P<start>\d{4})(?P<end>\d{4})(?P<cluster>\d{2})(?:(?P<interval>\d)(?P<scans>\d{2}))?)?"
    r"(?P<tag>;.*)?"
)
# The string field: up to 16 letters, digits, spaces and . _ + @ (else status 0G / 0H).
_TAG_TEXT_RE = re.compile(rf"[A-Za-z0-9 ._+@]{{0,{TAG_MAX_CHARS}}}")


# --- requests (host -> sensor) ---------------------------------------------------------------


def _with_tag(body: str, tag: str | None) -> bytes:
    if tag is not None:
        if not _TAG_TEXT_RE.fullmatch(tag):
            raise ValueError(f"SCIP string field must be <= 16 of [A-Za-z0-9 ._+@]: {tag!r}")
        body += ";" + tag
    return body.encode("ascii") + b"\n"


def _field(value: int, width: int, name: str) -> str:
    if not 0 <= value < 10**width:
        raise ValueError(f"{name}={value} does not fit {width} decimal digits")
    return f"{value:0{width}d}"


def request_scip2() -> bytes:
    """`SCIP2.0`: switch a SCIP 1.1 sensor (URG-04LX after power-up) to SCIP 2.0."""
    return b"SCIP2.0\n"


def request(command: str, *, tag: str | None = None) -> bytes:
    """A parameterless command: VV, PP, II, BM, QT, RS or RT, with an optional string field."""
    if command not in {"VV", "PP", "II", "BM", "QT", "RS", "RT"}:
        raise ValueError(f"not a parameterless SCIP command: {command!r}")
    return _with_tag(command, tag)


def request_tm(mode: int, *, tag: str | None = None) -> bytes:
    """`TM0` enter time-adjust mode, `TM1` read the timer, `TM2` leave the mode."""
    if mode not in (0, 1, 2):
        raise ValueError(f"TM mode must be 0, 1 or 2, not {mode}")
    return _with_tag(f"TM{mode}", tag)


def request_scan(command: str, start: int, end: int, cluster: int = 0, *,
                 tag: str | None = None) -> bytes:
    """One scan: GD (3-char), GS (2-char) or GE (with intensity): start(4) end(4) cluster(2)."""
    if command not in {"GD", "GS", "GE"}:
        raise ValueError(f"not a single-scan command: {command!r}")
    _check_steps(start, end)
    return _with_tag(command + _field(start, 4, "start") + _field(end, 4, "end")
                     + _field(cluster, 2, "cluster"), tag)


def request_stream(command: str, start: int, end: int, cluster: int = 0, *, interval: int = 0,
                   scans: int = 0, tag: str | None = None) -> bytes:
    """Streaming: MD, MS or ME start(4) end(4) cluster(2) interval(1) scans(2).

    `scans=0` streams until QT; `interval` is the number of scans skipped between two sent.
    """
    if command not in {"MD", "MS", "ME"}:
        raise ValueError(f"not a streaming command: {command!r}")
    _check_steps(start, end)
    return _with_tag(command + _field(start, 4, "start") + _field(end, 4, "end")
                     + _field(cluster, 2, "cluster") + _field(interval, 1, "interval")
                     + _field(scans, 2, "scans"), tag)


def _check_steps(start: int, end: int) -> None:
    if end < start:
        raise ValueError(f"end step {end} is before start step {start}")


# --- device side -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class Request:
    """One host command line as the sensor reads it; fields absent from the command are None."""

    line: str  # the command without its terminator: what the sensor echoes
    command: str
    start: int | None = None
    end: int | None = None
    cluster: int | None = None
    interval: int | None = None
    scans: int | None = None
    tag: str | None = None  # the string field with its ';'

    @property
    def tag_ok(self) -> bool:
        return self.tag is None or _TAG_TEXT_RE.fullmatch(self.tag[1:]) is not None


def parse_request(line: bytes) -> Request | None:
    """Decode a command line (terminator stripped); None if it is not even command-shaped."""
    text = line.decode("latin-1")
    found = _REQUEST_RE.fullmatch(text)
    if found is None:
        return None

    def number(name: str) -> int | None:
        value = found[name]
        return None if value is None else int(value)

    return Request(line=text, command=found["cmd"], start=number("start"), end=number("end"),
                   cluster=number("cluster"), interval=number("interval"),
                   scans=number("scans"), tag=found["tag"])


def encode_number(value: int, width: int) -> bytes:
    """`value` as `width` SCIP characters, 6 bits each, most significant first."""
    if not 0 <= value < 1 << (6 * width):
        raise ValueError(f"{value} does not fit {width} SCIP characters")
    return bytes(((value >> (6 * i)) & 0x3F) + 0x30 for i in range(width - 1, -1, -1))


def encode_values(values: np.ndarray, width: int) -> bytes:
    """Many values as `width`-character SCIP numbers, vectorised; ValueError if one overflows."""
    ints = np.asarray(values, dtype=np.int64)
    if ints.size and (int(ints.min()) < 0 or int(ints.max()) >= 1 << (6 * width)):
        raise ValueError(f"a value does not fit {width} SCIP characters")
    shifts = 6 * np.arange(width - 1, -1, -1)
    digits = ((ints[:, None] >> shifts) & 0x3F) + 0x30
    return digits.astype(np.uint8).tobytes()


def summed(line: bytes) -> bytes:
    """A data, timestamp or status line with its sum and LF."""
    return line + bytes((checksum(line), 0x0A))


def encode_reply(echo: str, status: str, lines: Iterable[bytes] = ()) -> bytes:
    """Echo, 2-char status with sum, summed payload lines, empty line."""
    body = b"".join(summed(line) for line in lines)
    return echo.encode("latin-1") + b"\n" + summed(status.encode("ascii")) + body + b"\n"


def encode_legacy_reply(echo: str, status: str) -> bytes:
    """A SCIP 1.1 reply: echo, 1-character status without a sum, empty line."""
    return f"{echo}\n{status}\n\n".encode("latin-1")


def encode_info_reply(echo: str, info: Mapping[str, str], status: str = "00") -> bytes:
    """A VV/PP/II reply: each `KEY:value;sum`, the sum excluding the ';'."""
    body = bytearray()
    for key, value in info.items():
        text = f"{key}:{value}".encode("latin-1")
        body += text + b";" + bytes((checksum(text), 0x0A))
    return echo.encode("latin-1") + b"\n" + summed(status.encode("ascii")) + bytes(body) + b"\n"


def encode_scan(echo: str, timestamp_ms: int, values: np.ndarray, *, width: int = 3,
                status: str = "99", intensities: np.ndarray | None = None) -> bytes:
    """A scan block: echo, status, timestamp, data cut into 64-character summed lines, empty line.

    With `intensities` (ME/GE), each step is sent as distance then intensity.
    """
    if intensities is not None:
        values = np.column_stack((values, intensities)).ravel()
    data = encode_values(values, width)
    chunks = [data[i:i + DATA_LINE_CHARS] for i in range(0, len(data), DATA_LINE_CHARS)]
    return encode_reply(echo, status, [encode_number(timestamp_ms, 4), *chunks])
