"""A joystick for the daemon's tests: Linux `input_event` records arriving on a FIFO.

There is no /dev/uinput here to make a real input device, so the test writes the same 24-byte
records a /dev/input/event* node delivers into a named pipe, and the daemon subprocess reads
them through `FifoPad`, which has evdev's shape (`racecar.car.joystick.InputSource`). `install()`
puts it in place of `racecar.car.joystick.open_evdev`. Closing the test's end of the pipe is an
unplug: the daemon's next read fails as a real unplugged device's does (ENODEV).
"""

from __future__ import annotations

import asyncio
import errno
import os
import struct
from collections.abc import AsyncIterator
from typing import NamedTuple

from racecar.car.joystick import EV_ABS, EV_KEY

RECORD = struct.Struct("qqHHi")  # struct input_event on 64-bit Linux: timeval, type, code, value
AXIS_MIN, AXIS_MAX = 0, 255  # a Logitech F710's stick range


def record(type_: int, code: int, value: int) -> bytes:
    return RECORD.pack(0, 0, type_, code, value)


class Event(NamedTuple):  # evdev.InputEvent's fields
    sec: int
    usec: int
    type: int
    code: int
    value: int


class Info(NamedTuple):  # evdev.AbsInfo's leading fields
    value: int
    min: int
    max: int


class FifoPad:
    """Reads input_event records from a FIFO and keeps the pad's state for the state polls."""

    def __init__(self, path: str) -> None:
        self._fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        self._keys: set[int] = set()
        self._axes: dict[int, int] = {}
        self._gone = False

    async def async_read_loop(self) -> AsyncIterator[Event]:
        loop = asyncio.get_running_loop()
        pending = b""
        while True:
            ready = loop.create_future()
            loop.add_reader(self._fd, ready.set_result, None)
            try:
                await ready
            finally:
                loop.remove_reader(self._fd)
            data = os.read(self._fd, 4096)
            if not data:  # every writer closed its end: unplugged
                self._gone = True
                raise OSError(errno.ENODEV, "No such device")
            pending += data
            while len(pending) >= RECORD.size:
                event = Event(*RECORD.unpack_from(pending))
                pending = pending[RECORD.size:]
                if event.type == EV_KEY:
                    (self._keys.add if event.value else self._keys.discard)(event.code)
                elif event.type == EV_ABS:
                    self._axes[event.code] = event.value
                yield event

    def active_keys(self) -> list[int]:
        self._check()
        return sorted(self._keys)

    def absinfo(self, axis_num: int) -> Info:
        self._check()
        return Info(self._axes.get(axis_num, (AXIS_MIN + AXIS_MAX) // 2), AXIS_MIN, AXIS_MAX)

    def close(self) -> None:
        os.close(self._fd)

    def _check(self) -> None:
        if self._gone:
            raise OSError(errno.ENODEV, "No such device")


def install() -> None:
    """Make the daemon open `[joystick] device` as a FifoPad."""
    import racecar.car.joystick

    racecar.car.joystick.open_evdev = FifoPad  # type: ignore[assignment]


# What the daemon subprocess runs (tests.bench.Bench's `launcher`): `racecar run`, FIFO joystick.
LAUNCHER = """
import sys
sys.path.insert(0, "tests")
import fifo_pad
fifo_pad.install()
from racecar.cli import main
raise SystemExit(main(["run", "--config", sys.argv[1]]))
"""
