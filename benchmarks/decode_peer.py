"""Our SCIP decoder against a published one, `hokuyolx` (PyPI), on the same 1081-step MD frame.

`hokuyolx.HokuyoLX` reads from a TCP socket; its decoding is in methods that take the received
text, so the benchmark builds an instance without connecting (`HokuyoLX.__new__`, timestamp
conversion to UNIX time off, as its `convert_time=False` does) and drives, per frame, exactly
what `HokuyoLX._iter_meas` does after `_recv` has the bytes: the ASCII decode and split into
lines that `_recv` does, the status line's sum (`_check_sum`), the timestamp (`_convert2ts`),
and the distances (`_process_scan_data`). Ours is `benchmarks/decode_md.py`'s loop: feed +
next_event + ScanConverter.to_scan (which also makes SI ranges and the validity mask, work the
peer does not do). Both must return the frame's distances, checked before timing.

`hokuyolx` is a benchmark-only dependency: `.venv/bin/pip install -e '.[bench]'`.

    .venv/bin/python benchmarks/decode_peer.py [--frames N] [--peer-frames N]

Prints both medians per frame and the ratio, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import time
from codecs import decode

import numpy as np
from decode_md import make_frame, time_ours
from hokuyolx import HokuyoLX

from drivers.scip import ScipParser


def peer() -> HokuyoLX:
    lx = HokuyoLX.__new__(HokuyoLX)  # no socket: only its decoding is used
    lx.convert_time = False
    lx._logger = logging.getLogger("hokuyolx")
    return lx


def peer_decode(lx: HokuyoLX, frame: bytes) -> tuple[int, np.ndarray]:
    """hokuyolx's path from a received MD frame to (timestamp, distances)."""
    data = decode(frame[:-2], "ascii").split("\n")  # HokuyoLX._recv
    data.pop(0)  # the echo (_iter_meas checks its prefix)
    status = lx._check_sum(data.pop(0))
    if status != "99":
        raise RuntimeError(status)
    timestamp = lx._convert2ts(data.pop(0))
    return timestamp, lx._process_scan_data(data, False)


def time_peer(frame: bytes, frames: int, warmup: int) -> np.ndarray:
    lx = peer()
    samples = np.empty(frames, dtype=np.float64)
    for i in range(warmup + frames):
        start = time.perf_counter()
        peer_decode(lx, frame)
        elapsed = time.perf_counter() - start
        if i >= warmup:
            samples[i - warmup] = elapsed
    return samples


def main() -> None:
    args_parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args_parser.add_argument("--frames", type=int, default=20000, help="frames timed for ours")
    args_parser.add_argument("--peer-frames", type=int, default=1000, help="frames timed for hokuyolx")
    args = args_parser.parse_args()
    frame, mm = make_frame()

    stamp, peer_mm = peer_decode(peer(), frame)
    parser = ScipParser()
    parser.feed(frame)
    block = parser.next_event()
    assert np.array_equal(peer_mm, mm) and np.array_equal(block.distances_mm, mm)  # type: ignore[union-attr]
    assert stamp == block.timestamp_ms == 123456  # type: ignore[union-attr]

    ours = float(np.median(time_ours(frame, args.frames, 500))) * 1e6
    theirs = float(np.median(time_peer(frame, args.peer_frames, 20))) * 1e6
    ratio = theirs / ours
    print(f"1081-step MD frame ({len(frame)} bytes), median per frame:")
    print(f"  ours (racecar drivers.scip): {ours:8.1f} us  ({args.frames} frames)")
    print(f"  hokuyolx:                    {theirs:8.1f} us  ({args.peer_frames} frames)")
    print(f"  ratio: {ratio:.1f}x faster (goal >= 50x)")
    print(json.dumps({"benchmark": "decode_peer", "frame_bytes": len(frame), "steps": mm.size,
                      "ours_median_us": round(ours, 2), "hokuyolx_median_us": round(theirs, 2),
                      "ratio": round(ratio, 1), "python": platform.python_version(),
                      "numpy": np.__version__}))


if __name__ == "__main__":
    main()
