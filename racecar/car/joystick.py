"""The joystick: a dead-man switch for autonomy, and teleop through the same safety gate.

As on the MIT and F1TENTH cars, the car drives itself only while a button is held (the
dead-man, `deadman_button`), and is driven by hand while another is held (`teleop_button`,
which wins over the dead-man). Unlike F1TENTH's stack, which enables autonomy while the
joystick is silent, a joystick that is lost (unplugged, read error), silent (no event and no
successful state poll for `timeout_s`, at most 0.25 s) or out of sync (the kernel dropped
events) counts as a released dead-man: the car stops. A button already held when the joystick
appears does not count until it has been seen released: a taped-down or stuck button cannot
start the car.

What it owns: the pure state (`DeadMan`: events in
with their monotonic times, `decide(now_s)` out), and an asyncio reader (`JoystickReader`) that
feeds it from a Linux input device through `evdev` (the `joystick` extra, imported only when a
real device is opened) or any source with evdev's shape (`InputSource`). What it must not do:
move the car. A teleop `DriveCommand` is a request: the caller passes it through the same
`racecar.control.gate.Gate` as the wall follower's (which lets backing away from an obstacle pass).
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import logging
import math
import time
from collections.abc import AsyncIterator, Callable, Iterable
from dataclasses import dataclass
from typing import Any, Protocol

from racecar.config import ABS_RX, ABS_Y, BTN_TL, BTN_TR, JoystickConfig  # noqa: F401 (re-exported)
from racecar.control.command import DriveCommand
from racecar.errors import ConfigError, install_hint

_LOGGER = logging.getLogger(__name__)

# Linux input event types and codes (linux/input-event-codes.h), so the pure part needs no evdev.
EV_SYN, EV_KEY, EV_ABS = 0x00, 0x01, 0x03
SYN_REPORT, SYN_DROPPED = 0, 3



class Mode(str, enum.Enum):
    STOP = "stop"  # neither button held, or the joystick lost, silent or out of sync
    AUTONOMY = "autonomy"  # the dead-man is held: the pipeline may drive
    TELEOP = "teleop"  # the teleop button is held: `command` goes to the gate


@dataclass(frozen=True, slots=True)
class Decision:
    """What the joystick allows now; `command` is set in TELEOP only, `reason` in STOP only."""

    mode: Mode
    command: DriveCommand | None = None
    reason: str = ""

    @property
    def autonomy_allowed(self) -> bool:
        return self.mode is Mode.AUTONOMY


class DeadMan:
    """The joystick's state from its events; pure (no I/O, no clock: every call has `now_s`)."""

    def __init__(self, config: JoystickConfig) -> None:
        self._cfg = config
        self._buttons = (config.deadman_button, config.teleop_button)
        self._held: dict[int, bool] = dict.fromkeys(self._buttons, False)
        # A button counts only once it has been seen released since the joystick appeared.
        self._armed: dict[int, bool] = dict.fromkeys(self._buttons, False)
        self._axes: dict[int, float] = {config.speed_axis: 0.0, config.steering_axis: 0.0}
        self._connected = False
        self._in_sync = False
        self._last_heard_s = -math.inf
        self._why = "no joystick yet"

    # --- events in -------------------------------------------------------------------------

    def connected(self, now_s: float) -> None:
        """The device opened; its state is unknown until the first `sync`."""
        self._connected, self._in_sync = True, False
        self._armed = dict.fromkeys(self._buttons, False)
        self._last_heard_s = now_s
        self._why = "joystick state not read yet"

    def lost(self, now_s: float, why: str) -> None:
        """The device is gone (unplugged, read error)."""
        self._connected = self._in_sync = False
        self._held = dict.fromkeys(self._buttons, False)
        self._armed = dict.fromkeys(self._buttons, False)
        self._axes = dict.fromkeys(self._axes, 0.0)
        self._why = f"joystick lost: {why}"

    def dropped(self, now_s: float) -> None:
        """The kernel dropped events (SYN_DROPPED): nothing is known until the next `sync`."""
        self._in_sync = False
        self._why = "joystick events dropped"

    def button(self, code: int, pressed: bool, now_s: float) -> None:
        self._last_heard_s = now_s
        if code in self._held:
            self._set_button(code, pressed)

    def axis(self, code: int, value: float, now_s: float) -> None:
        """An axis moved; `value` is normalised to [-1, 1] (see `normalise`)."""
        self._last_heard_s = now_s
        if code in self._axes:
            self._axes[code] = value

    def heartbeat(self, now_s: float) -> None:
        """The device spoke (an event batch ended, SYN_REPORT) or answered a state poll."""
        self._last_heard_s = now_s

    def sync(self, pressed: Iterable[int], axes: dict[int, float], now_s: float) -> None:
        """The device's whole state, polled: which keys are down and where the axes are."""
        down = set(pressed)
        for code in self._buttons:
            self._set_button(code, code in down)
        for code, value in axes.items():
            if code in self._axes:
                self._axes[code] = value
        self._in_sync = self._connected
        self._last_heard_s = now_s

    def _set_button(self, code: int, pressed: bool) -> None:
        self._held[code] = pressed
        if not pressed:
            self._armed[code] = True

    # --- decision out ----------------------------------------------------------------------

    def decide(self, now_s: float) -> Decision:
        cfg = self._cfg
        if not self._connected:
            return Decision(Mode.STOP, reason=self._why)
        if now_s - self._last_heard_s > cfg.timeout_s:
            return Decision(Mode.STOP, reason=f"joystick silent for {now_s - self._last_heard_s:.3f} s")
        if not self._in_sync:
            return Decision(Mode.STOP, reason=self._why)
        if self._pressed(cfg.teleop_button):
            speed = self._deflection(cfg.speed_axis) * cfg.speed_scale_mps
            steering = self._deflection(cfg.steering_axis) * math.radians(cfg.steering_scale_deg)
            return Decision(Mode.TELEOP, DriveCommand(speed, steering))
        if self._pressed(cfg.deadman_button):
            return Decision(Mode.AUTONOMY)
        for code in self._buttons:
            if self._held[code] and not self._armed[code]:
                return Decision(Mode.STOP, reason=f"button {code} held since connect: release it first")
        return Decision(Mode.STOP, reason="dead-man released")

    def _pressed(self, code: int) -> bool:
        return self._held[code] and self._armed[code]

    def _deflection(self, code: int) -> float:
        v = self._axes[code]
        dz = self._cfg.deadzone
        if abs(v) <= dz:
            return 0.0
        # Rescaled past the dead zone, so the command starts from 0 and full deflection is full.
        return math.copysign((abs(v) - dz) / (1.0 - dz), v) if dz < 1.0 else 0.0


def normalise(value: int, info: Any) -> float:
    """An axis reading to [-1, 1], the middle of its range at 0 (`info`: evdev's AbsInfo)."""
    span = info.max - info.min
    if span <= 0:
        return 0.0
    return max(-1.0, min(1.0, 2.0 * (value - info.min) / span - 1.0))


class InputEvent(Protocol):
    """evdev's `InputEvent`: the fields used here."""

    type: int
    code: int
    value: int


class InputSource(Protocol):
    """What the reader needs of a device: evdev's `InputDevice` has exactly these."""

    def async_read_loop(self) -> AsyncIterator[InputEvent]: ...

    def active_keys(self) -> list[int]: ...

    def absinfo(self, axis_num: int) -> Any: ...

    def close(self) -> None: ...


def open_evdev(path: str) -> InputSource:
    """Open a Linux input device with evdev (the `joystick` extra)."""
    try:
        import evdev
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ConfigError("joystick.enabled: needs the evdev package "
                          f"({install_hint('joystick')})") from err
    device: InputSource = evdev.InputDevice(path)
    return device


class JoystickReader:
    """Feeds a `DeadMan` from an input device; `run()` until cancelled, reopening when lost.

    Two things tell the state the joystick is alive: its events, and a poll of its whole state
    (EVIOCGKEY, EVIOCGABS: ioctls that return at once) every quarter of the timeout. A held
    button sends no events, so the poll is what keeps a steady hand alive; it also repairs
    the state after dropped events, and fails at once when the device is unplugged.
    """

    def __init__(self, config: JoystickConfig, state: DeadMan,
                 open_source: Callable[[str], InputSource] = open_evdev,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._cfg = config
        self.state = state
        self._open = open_source
        self._clock = clock
        self._axes = (config.speed_axis, config.steering_axis)
        self._info: dict[int, Any] = {}
        self._dropping = False  # between a SYN_DROPPED and the SYN_REPORT that ends it

    async def run(self) -> None:
        cfg = self._cfg
        while True:
            try:
                source = self._open(cfg.device)
            except OSError as err:
                self.state.lost(self._clock(), f"{cfg.device}: {err.strerror or err}")
                await asyncio.sleep(cfg.reopen_backoff_s)
                continue
            try:
                self._info = {code: source.absinfo(code) for code in self._axes}
                self._dropping = False
                self.state.connected(self._clock())
                _LOGGER.info("joystick %s open", cfg.device)
                await self._serve(source)
            except OSError as err:
                self.state.lost(self._clock(), f"{cfg.device}: {err.strerror or err}")
                _LOGGER.warning("joystick %s lost: %s", cfg.device, err)
            finally:
                with contextlib.suppress(OSError):
                    source.close()
            await asyncio.sleep(cfg.reopen_backoff_s)

    async def _serve(self, source: InputSource) -> None:
        """Read events and poll the state until either fails (OSError)."""
        loop = asyncio.get_running_loop()
        reader = loop.create_task(self._read(source))
        poller = loop.create_task(self._poll(source))
        try:
            done, _ = await asyncio.wait((reader, poller), return_when=asyncio.FIRST_COMPLETED)
            for task in done:
                task.result()  # raises the OSError that ended it
            # The event stream ended without an error: the device went away all the same.
            raise OSError("event stream ended")
        finally:
            for task in (reader, poller):
                task.cancel()
            await asyncio.gather(reader, poller, return_exceptions=True)

    async def _read(self, source: InputSource) -> None:
        async for event in source.async_read_loop():
            self._on_event(event, source)

    async def _poll(self, source: InputSource) -> None:
        period = self._cfg.timeout_s / 4.0
        while True:
            self._sync(source)
            await asyncio.sleep(period)

    def _sync(self, source: InputSource) -> None:
        keys = source.active_keys()
        axes = {code: normalise(source.absinfo(code).value, self._info[code]) for code in self._axes}
        self.state.sync(keys, axes, self._clock())

    def _on_event(self, event: InputEvent, source: InputSource) -> None:
        now = self._clock()
        if self._dropping:
            # After SYN_DROPPED the kernel's events up to the next SYN_REPORT are a partial,
            # stale picture (Documentation/input/event-codes.rst): skip them, then read the
            # whole state.
            if event.type == EV_SYN and event.code == SYN_REPORT:
                self._dropping = False
                self._sync(source)
            return
        if event.type == EV_KEY:
            # value 2 is autorepeat: still held.
            self.state.button(event.code, event.value != 0, now)
        elif event.type == EV_ABS and event.code in self._info:
            self.state.axis(event.code, normalise(event.value, self._info[event.code]), now)
        elif event.type == EV_SYN:
            if event.code == SYN_DROPPED:
                self.state.dropped(now)
                self._dropping = True
            elif event.code == SYN_REPORT:
                self.state.heartbeat(now)
