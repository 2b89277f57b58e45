"""Controllers that go wrong on cue, for the daemon's tests (tests/test_controller.py).

Each drives straight at `speed_mps` until the file named by its `trigger` option exists; then
`Raising` raises, `Hanging` never returns (a busy loop: the worst case, it keeps the GIL).
"""

from __future__ import annotations

import os

from drivers.types import Scan, Telemetry
from racecar.control.command import DriveCommand


class Straight:
    def __init__(self, context) -> None:  # type: ignore[no-untyped-def]
        self.trigger = str(context.options.get("trigger", ""))
        self.speed_mps = float(context.options.get("speed_mps", 1.0))

    def triggered(self) -> bool:
        return bool(self.trigger) and os.path.exists(self.trigger)

    def step(self, scan: Scan, telemetry: Telemetry | None, now_s: float) -> DriveCommand:
        if self.triggered():
            self.fail()
        return DriveCommand(self.speed_mps, 0.0)

    def fail(self) -> None:
        pass


class Raising(Straight):
    def fail(self) -> None:
        raise RuntimeError("the user's bug")


class Hanging(Straight):
    def fail(self) -> None:
        while True:
            pass


class Slow(Straight):
    def fail(self) -> None:
        import time

        time.sleep(0.02)
