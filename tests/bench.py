"""The car on a bench: an emulated Hokuyo and VESC on real pseudo-terminals, and the real
daemon (`racecar run`, a subprocess) talking to them through pyserial, exactly as on the car.

`Bench` writes a config pointing at the two pty paths, starts the daemon, collects its log
lines, and offers small waits that measure how long the daemon took to do something, seen
from the emulated VESC's side. `walls()` makes range sources for the emulated lidar.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import socket
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from drivers.emulated.hokuyo import EmulatedHokuyo, RangeSource
from drivers.emulated.ports import PtyPort, without_gc_pauses
from drivers.emulated.vesc import EmulatedVesc
from drivers.hokuyo_models import MODELS
from drivers.vesc import Command, SetCurrentBrake, SetDuty, SetRpm
from racecar.config import to_toml
from racecar.sim.scenario import merge_tables

REPO = Path(__file__).resolve().parent.parent
# This VM stalls whole processes now and then, and a gap of 75 ms in the scans holds the car: the
# motor commands one hold brakes are at most those of the stale time and of the 10 scans of
# re-arming at 40 Hz, keep-alives included.
BRAKED_COMMANDS_PER_HOLD = 16


def walls(model: str = "UST-10LX", *, left_m: float | None = None,
          right_m: float | None = None, ahead_m: float | None = None) -> RangeSource:
    """Straight walls parallel to the car (left/right) and across its path (ahead); the
    sensor at the origin looking along +x. Steps that hit nothing read as no return."""
    params = MODELS[model]
    angles = np.asarray(params.step_angle_rad(np.arange(params.first_step, params.last_step + 1)))
    c, s = np.cos(angles), np.sin(angles)
    ranges = np.full(angles.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        hits = [left_m / s if left_m is not None else None,
                -right_m / s if right_m is not None else None,
                ahead_m / c if ahead_m is not None else None]
        for t in hits:
            if t is not None:
                ranges = np.where(t > 0, np.minimum(ranges, t), ranges)
    return lambda _t: ranges


class Switchable:
    """A range source whose picture the test can change while the sensor streams."""

    def __init__(self, source: RangeSource) -> None:
        self.source = source

    def __call__(self, t: float) -> np.ndarray:
        return self.source(t)


def is_motor(command: Command) -> bool:
    return isinstance(command, (SetDuty, SetRpm, SetCurrentBrake))


def is_forward(command: Command) -> bool:
    return isinstance(command, (SetDuty, SetRpm)) and (
        command.duty > 0 if isinstance(command, SetDuty) else command.erpm > 0)


# A launcher prelude's switch: `_armed` turns True when the test sends the daemon SIGUSR1, so
# the part it replaces acts once, at the moment the test chooses.
ARMED_BY_SIGUSR1 = """
import signal
_armed = False
def _arm(signum, frame):
    global _armed
    _armed = True
signal.signal(signal.SIGUSR1, _arm)
"""


def launcher(prelude: str) -> str:
    """Code for `Bench(launcher=...)`: `prelude` (which replaces one part of the daemon), then
    `racecar run` on the config path the bench passes."""
    return prelude + """
import sys
from racecar.cli import main
raise SystemExit(main(["run", "--config", sys.argv[1]]))
"""


class Bench:
    """Emulated devices plus a running daemon. Use as `async with Bench(tmp_path) as bench`."""

    def __init__(self, tmp_path: Path, *, config: Mapping[str, Any] | None = None,
                 model: str = "UST-10LX", source: RangeSource | None = None,
                 notify: bool = False, launcher: str | None = None) -> None:
        """`launcher` is Python code to run instead of `racecar run` (it gets the config path as
        `sys.argv[1]`): the real daemon with one part replaced, e.g. a slowed pipeline."""
        self.tmp_path = tmp_path
        self._launcher = launcher
        self.hokuyo = EmulatedHokuyo(model, source=source or walls(model, left_m=0.5, ahead_m=5.0))
        self.vesc = EmulatedVesc()
        self.lidar_port = PtyPort(self.hokuyo, link_dir=str(tmp_path), name="hokuyo")
        self.vesc_port = PtyPort(self.vesc, link_dir=str(tmp_path), name="vesc")
        self.config_path = tmp_path / "config.toml"
        self.extra_config = dict(config or {})
        self.lines: list[str] = []
        self.notifications: list[str] = []
        self.proc: asyncio.subprocess.Process | None = None
        self._notify = notify
        self._notify_sock: socket.socket | None = None
        self._reader: asyncio.Task[None] | None = None
        self._stack = contextlib.ExitStack()

    def write_config(self, extra: Mapping[str, Any] | None = None) -> None:
        ports = {"lidar": {"port": self.lidar_port.path, "reopen_backoff_max_s": 0.2},
                 "vesc": {"port": self.vesc_port.path, "reopen_backoff_max_s": 0.2}}
        table = merge_tables(ports, merge_tables(self.extra_config, extra or {}))
        self.config_path.write_text(to_toml(table))

    async def __aenter__(self) -> Bench:
        self._stack.enter_context(without_gc_pauses())
        self.lidar_port.plug()
        self.vesc_port.plug()
        self.write_config()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        if self._notify:
            path = str(self.tmp_path / "notify.sock")
            self._notify_sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self._notify_sock.bind(path)
            self._notify_sock.setblocking(False)
            asyncio.get_running_loop().add_reader(self._notify_sock.fileno(), self._on_notify)
            env.update(NOTIFY_SOCKET=path, WATCHDOG_USEC="200000")
        command = (["-c", self._launcher, str(self.config_path)] if self._launcher is not None
                   else ["-m", "racecar", "run", "--config", str(self.config_path)])
        self.proc = await asyncio.create_subprocess_exec(
            sys.executable, *command,
            stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT, env=env, cwd=str(REPO))
        self._reader = asyncio.get_running_loop().create_task(self._read_lines())
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.returncode is None:
            self.proc.kill()
            await self.proc.wait()
        if self._reader is not None:
            await asyncio.wait_for(self._reader, 5)
        if self._notify_sock is not None:
            asyncio.get_running_loop().remove_reader(self._notify_sock.fileno())
            self._notify_sock.close()
        self.lidar_port.close()
        self.vesc_port.close()
        self._stack.close()

    async def _read_lines(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        async for raw in self.proc.stdout:
            self.lines.append(raw.decode(errors="replace").rstrip())

    def _on_notify(self) -> None:
        assert self._notify_sock is not None
        try:
            while True:
                self.notifications.append(self._notify_sock.recv(4096).decode())
        except BlockingIOError:
            pass

    def log(self) -> str:
        return "\n".join(self.lines)

    async def wait_for(self, what: Callable[[], bool], timeout_s: float, label: str) -> float:
        """Wait until `what()` holds; returns the seconds it took. Fails with the daemon's log."""
        start = time.monotonic()
        while not what():
            if self.proc is not None and self.proc.returncode is not None:
                raise AssertionError(f"daemon exited ({self.proc.returncode}) waiting for {label}:\n{self.log()}")
            if time.monotonic() - start > timeout_s:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {label}:\n{self.log()}")
            await asyncio.sleep(0.005)
        return time.monotonic() - start

    def last_motor(self) -> Command | None:
        entry = self.vesc.last_motor_command
        return entry[1] if entry is not None else None

    def driving(self) -> bool:
        command = self.last_motor()
        return command is not None and is_forward(command)

    def braking(self) -> bool:
        return isinstance(self.last_motor(), SetCurrentBrake)

    def motor_commands_since(self, since_s: float) -> list[tuple[float, Command]]:
        return [(t, c) for t, c in self.vesc.history if t >= since_s and is_motor(c)]

    async def signal(self, sig: signal.Signals) -> None:
        assert self.proc is not None
        self.proc.send_signal(sig)

    async def exit_code(self, timeout_s: float = 5.0) -> int:
        assert self.proc is not None
        return await asyncio.wait_for(self.proc.wait(), timeout_s)


def servo_to_steering(servo: float, gain: float = -1.2135, offset: float = 0.5304) -> float:
    """The steering angle a servo position stands for, with the MIT/F1TENTH constants."""
    return (servo - offset) / gain


__all__ = ["Bench", "Switchable", "is_forward", "is_motor", "servo_to_steering", "walls"]


def host_commands(data: bytes | bytearray, firmware: tuple[int, int]) -> list[Command]:
    """Everything the host wrote to an emulated VESC (`EmulatedVesc.received`), decoded with our
    codec. Fails unless every byte belongs to a valid frame (CRC, length, end byte) carrying a
    command the codec knows; returns the commands in order."""
    from drivers.vesc import FrameDecoder, parse_command

    decoder = FrameDecoder()
    payloads = decoder.feed(bytes(data))
    assert (decoder.skipped_bytes, decoder.crc_errors, decoder.framing_errors) == (0, 0, 0), (
        f"{decoder.skipped_bytes} stray bytes, {decoder.crc_errors} bad CRCs, "
        f"{decoder.framing_errors} bad frames in what the host wrote")
    assert decoder.buffered == 0, f"the host's last {decoder.buffered} bytes are a partial frame"
    assert sum(len(p) + (5 if len(p) <= 255 else 6) for p in payloads) == len(data)
    return [parse_command(payload, firmware) for payload in payloads]  # FramingError if unknown
