"""The floor: the least a host does per scan on this machine, written plainly.

No control, no asyncio, no timers: start the lidar's MD stream, then loop on a blocking read of
the lidar's pty, feed the bytes to `drivers.scip.ScipParser` (the daemon's own decoder: it
checks every line's sum and decodes the 1081 ranges in one numpy pass), take each scan's
ranges in metres and write one duty frame and one servo frame to the VESC's pty in one write.
The servo position is a function of the scan alone (the range straight to the left), so
`benchmarks/e2e_latency.py` can tell which scan a command answers, as it does for the daemon's.
What the daemon costs beyond this is what its safety and structure cost.

    .venv/bin/python benchmarks/floor.py --lidar PTY --vesc PTY [--model UST-10LX]

Runs until SIGTERM; then stops the stream (QT) and exits 0. A benchmark's peer, not a driver.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import tty

from drivers.hokuyo_models import MODELS
from drivers.scip import STATUS_SCAN, NeedData, ScanBlock, ScipParser
from drivers.scip_encode import request, request_stream
from drivers.vesc import FIRST_MODERN_FIRMWARE, SetDuty, SetServoPos, encode

DUTY = 0.05
# Servo 0.5 at a wall 0.725 m to the left, 0.025 per 5 cm: e2e_latency's 8 tags stay apart.
SERVO_PER_M = 0.5
CENTRE_M = 0.725


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lidar", required=True)
    parser.add_argument("--vesc", required=True)
    parser.add_argument("--model", default="UST-10LX")
    args = parser.parse_args()
    params = MODELS[args.model]
    left = round(params.front_step + params.steps_per_rev / 4) - params.first_step  # +90 deg
    lidar = os.open(args.lidar, os.O_RDWR | os.O_NOCTTY)
    # Raw, and a read blocks until a byte is in (VMIN 1): pyserial leaves VMIN 0 behind it.
    tty.setraw(lidar)
    vesc = os.open(args.vesc, os.O_RDWR | os.O_NOCTTY)
    duty = encode(SetDuty(DUTY), FIRST_MODERN_FIRMWARE)

    def stop(_signum: int, _frame: object) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, stop)
    scip = ScipParser()
    try:
        os.write(lidar, request("QT"))
        os.write(lidar, request_stream("MD", params.first_step, params.last_step, 1))
        while True:
            scip.feed(os.read(lidar, 65536))
            while not isinstance(event := scip.next_event(), NeedData):
                if not isinstance(event, ScanBlock) or event.status != STATUS_SCAN:
                    continue  # the QT and MD acknowledgements
                ranges_m = event.distances_mm * 0.001
                servo = 0.5 + SERVO_PER_M * (float(ranges_m[left]) - CENTRE_M)
                servo = min(1.0, max(0.0, servo)) if math.isfinite(servo) else 0.5
                os.write(vesc, duty + encode(SetServoPos(servo), FIRST_MODERN_FIRMWARE))
    finally:
        os.write(lidar, request("QT"))
        os.close(lidar)
        os.close(vesc)


if __name__ == "__main__":
    main()
