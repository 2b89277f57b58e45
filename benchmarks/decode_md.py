"""How long the host side takes per MD frame: feed + next_event + conversion to a Scan.

Builds one UST-10LX-sized frame (1081 steps, 3-character encoding, 51 data lines) with the
device-side encoder, then decodes it many times with a long-lived parser and converter, as the
driver does. Prints the median and p99 per frame in microseconds, then one JSON line.
A script, not a test: timings depend on the machine.

`--crlf` sends the frame with CR LF line ends, which the parser reads line by line instead of
taking the reply whole: the cost of that path, which is also the one every bad reply takes.

`--apart-ms 25` sleeps that long before each timed frame, as frames arrive a scan period apart:
on this VM the caches are cold by then (see benchmarks/control_step.py), and the figure is the
one the daemon and the floor pay (measured 2026-12-20: 24 us back to back, 89 us 2 ms apart,
289 us 25 ms apart).

    .venv/bin/python benchmarks/decode_md.py [--frames N] [--crlf] [--apart-ms MS]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from drivers.hokuyo_models import MODELS
from drivers.scip import NEED_DATA, ScanBlock, ScipParser
from drivers.scip_convert import ScanConverter
from drivers.scip_encode import encode_scan


def make_frame() -> tuple[bytes, np.ndarray]:
    """One UST-10LX MD frame (1081 steps, a few error codes) and the distances it carries."""
    params = MODELS["UST-10LX"]
    rng = np.random.default_rng(0)
    mm = rng.integers(20, 30000, params.step_count)
    mm[::50] = 1  # a few error codes, as a real room has
    return encode_scan("MD0000108001000", 123456, mm), mm


def time_ours(frame: bytes, frames: int, warmup: int, apart_s: float = 0.0) -> np.ndarray:
    """Seconds per frame for feed + next_event + to_scan, with a long-lived parser."""
    parser = ScipParser()
    converter = ScanConverter(MODELS["UST-10LX"], 0, 1080, 1)
    samples = np.empty(frames, dtype=np.float64)
    for i in range(warmup + frames):
        if apart_s and i >= warmup:
            time.sleep(apart_s)
        start = time.perf_counter()
        parser.feed(frame)
        block = parser.next_event()
        assert isinstance(block, ScanBlock)
        scan = converter.to_scan(block, start, i)
        assert parser.next_event() is NEED_DATA
        elapsed = time.perf_counter() - start
        if i >= warmup:
            samples[i - warmup] = elapsed
    _, mm = make_frame()
    assert np.array_equal(scan.valid, mm >= 20)
    return samples


def main() -> None:
    parser_args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser_args.add_argument("--frames", type=int, default=20000)
    parser_args.add_argument("--warmup", type=int, default=500)
    parser_args.add_argument("--crlf", action="store_true", help="CR LF line ends")
    parser_args.add_argument("--apart-ms", type=float, default=0.0,
                             help="sleep this long before each timed frame (a scan period: 25)")
    args = parser_args.parse_args()

    params = MODELS["UST-10LX"]
    frame, _ = make_frame()
    if args.crlf:
        frame = frame.replace(b"\n", b"\r\n")
    samples = time_ours(frame, args.frames, args.warmup, args.apart_ms / 1000.0)

    median_us = float(np.median(samples)) * 1e6
    p99_us = float(np.percentile(samples, 99)) * 1e6
    print(f"frame: {len(frame)} bytes, {params.step_count} steps, {args.frames} runs")
    print(f"median {median_us:.1f} us/frame, p99 {p99_us:.1f} us/frame")
    print(json.dumps({"benchmark": "decode_md", "frame_bytes": len(frame),
                      "line_ends": "crlf" if args.crlf else "lf", "apart_ms": args.apart_ms,
                      "steps": params.step_count, "frames": args.frames,
                      "median_us": round(median_us, 2), "p99_us": round(p99_us, 2),
                      "python": platform.python_version(), "numpy": np.__version__}))


if __name__ == "__main__":
    main()
