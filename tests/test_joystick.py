"""The joystick: autonomy only while the dead-man is held; teleop requests through the same gate
(forward into an obstacle stopped, backing away let through); a lost, silent or out-of-sync
joystick is a released dead-man within 0.25 s; a button held at connect does not count. The pure
state is fed synthetic events; the reader a fake device with evdev's shape (/dev/uinput is not
available here), replaying a recorded event stream."""

from __future__ import annotations

import asyncio
import math
import re
import time
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest
from fifo_pad import Event, Info
from synthetic_scans import world_scan

from racecar.car.joystick import (
    ABS_RX,
    ABS_Y,
    BTN_TL,
    BTN_TR,
    EV_ABS,
    EV_KEY,
    EV_SYN,
    SYN_DROPPED,
    SYN_REPORT,
    DeadMan,
    JoystickConfig,
    JoystickReader,
    Mode,
    normalise,
)
from racecar.config import Config, parse_section
from racecar.control.actuation import steering_range_rad
from racecar.control.command import DriveCommand, StopReason
from racecar.control.gate import Gate
from racecar.control.geometry import ScanPoints
from racecar.errors import ConfigError

CFG = JoystickConfig(enabled=True)
DEADMAN, TELEOP = CFG.deadman_button, CFG.teleop_button


def ready(t: float = 0.0, pressed: tuple[int, ...] = ()) -> DeadMan:
    s = DeadMan(CFG)
    s.connected(t)
    s.sync(pressed, {}, t)
    return s


def test_autonomy_only_while_the_deadman_is_held() -> None:
    s = DeadMan(CFG)
    assert s.decide(0.0).mode is Mode.STOP  # no joystick yet
    s.connected(0.0)
    assert s.decide(0.0).mode is Mode.STOP  # open, state not read yet
    s.sync((), {}, 0.0)
    d = s.decide(0.01)
    assert d.mode is Mode.STOP and d.reason == "dead-man released" and not d.autonomy_allowed
    s.button(DEADMAN, True, 0.1)
    assert s.decide(0.1).autonomy_allowed and s.decide(0.1).command is None
    s.button(DEADMAN, False, 0.2)
    assert s.decide(0.2).mode is Mode.STOP
    s.button(0x130, True, 0.3)  # another button (BTN_A) is not the dead-man
    assert s.decide(0.3).mode is Mode.STOP


def test_a_silent_joystick_releases_the_deadman_within_the_timeout() -> None:
    s = ready()
    s.button(DEADMAN, True, 0.0)
    assert s.decide(0.25).autonomy_allowed
    d = s.decide(0.2501)
    assert d.mode is Mode.STOP and "silent" in d.reason
    s.heartbeat(0.3)  # a poll answered: the hand is still on the button
    assert s.decide(0.4).autonomy_allowed


def test_a_lost_joystick_stops_at_once_and_must_be_pressed_afresh() -> None:
    s = ready()
    s.button(DEADMAN, True, 0.0)
    s.lost(0.1, "No such device")
    d = s.decide(0.1)
    assert d.mode is Mode.STOP and "lost" in d.reason
    # Plugged back in with the button still down: not until it has been released.
    s.connected(0.5)
    s.sync((DEADMAN,), {}, 0.5)
    d = s.decide(0.5)
    assert d.mode is Mode.STOP and "release it first" in d.reason
    s.button(DEADMAN, False, 0.6)
    s.button(DEADMAN, True, 0.7)
    assert s.decide(0.7).autonomy_allowed


def test_dropped_events_stop_until_the_state_is_polled_again() -> None:
    s = ready()
    s.button(DEADMAN, True, 0.0)
    s.dropped(0.05)
    assert s.decide(0.05).mode is Mode.STOP
    s.sync((DEADMAN,), {}, 0.06)
    assert s.decide(0.06).autonomy_allowed


def test_teleop_wins_and_scales_the_sticks_past_the_dead_zone() -> None:
    s = ready()
    s.button(DEADMAN, True, 0.0)
    s.button(TELEOP, True, 0.0)
    s.axis(ABS_Y, -1.0, 0.0)  # stick fully up
    s.axis(ABS_RX, 0.03, 0.0)  # inside the dead zone
    d = s.decide(0.0)
    assert d.mode is Mode.TELEOP and not d.autonomy_allowed
    assert d.command == DriveCommand(1.0, 0.0)
    s.axis(ABS_Y, 0.525, 0.1)  # half-way down past the 0.05 dead zone: half reverse speed
    s.axis(ABS_RX, 1.0, 0.1)  # full right
    d = s.decide(0.1)
    assert d.command is not None
    assert d.command.speed_mps == pytest.approx(-0.5)
    assert d.command.steering_rad == pytest.approx(-math.radians(19.5))
    s.button(TELEOP, False, 0.2)
    assert s.decide(0.2).autonomy_allowed  # back to the dead-man still held


def test_teleop_requests_pass_the_same_gate_forward_stopped_reverse_allowed() -> None:
    config = Config()
    gate = Gate(config, steering_range_rad(config.actuation, math.radians(config.car.max_steering_deg)))
    points = ScanPoints()
    # A wall straight across, 0.35 m ahead of the lidar: 0.14 m from the bumper.
    points.update(world_scan([((0.35, -5.0), (0.35, 5.0)), ((-5.0, 1.0), (5.0, 1.0))]))
    s = ready()
    s.button(TELEOP, True, 0.0)
    s.axis(ABS_Y, -0.6, 0.0)  # forward
    forward = s.decide(0.0).command
    assert forward is not None and forward.speed_mps > 0.0
    gated = gate.check(forward, points, None, 0.0)
    assert gated.brake and gated.speed_mps == 0.0 and gated.reason is StopReason.PATH
    s.axis(ABS_Y, 0.6, 0.1)  # back away
    reverse = s.decide(0.1).command
    assert reverse is not None and reverse.speed_mps < 0.0
    gated = gate.check(reverse, points, None, 0.1)
    assert gated.speed_mps == reverse.speed_mps and not gated.brake


def test_normalise_maps_the_axis_range_onto_minus_one_to_one() -> None:
    info = Info(0, 0, 255)
    assert normalise(0, info) == -1.0 and normalise(255, info) == 1.0
    assert normalise(128, info) == pytest.approx(1.0 / 255.0)
    assert normalise(-32768, Info(0, -32768, 32767)) == -1.0
    assert normalise(7, Info(0, 5, 5)) == 0.0  # a broken axis reads as centred


def test_the_section_parses_and_keeps_the_timeout_at_most_a_quarter_second() -> None:
    cfg = parse_section(JoystickConfig, {"enabled": True, "deadman_button": 304,
                                         "timeout_s": 0.1}, "joystick")
    assert cfg.deadman_button == 304 and cfg.timeout_s == 0.1
    with pytest.raises(ConfigError, match="joystick.timeout_s"):
        parse_section(JoystickConfig, {"timeout_s": 0.5}, "joystick")
    with pytest.raises(ConfigError, match="joystick.teleop_button"):
        parse_section(JoystickConfig, {"deadman_button": 310}, "joystick")


KERNEL_CODES = Path("/usr/include/linux/input-event-codes.h")  # Debian's linux-libc-dev


@pytest.mark.skipif(not KERNEL_CODES.exists(), reason="the kernel's input headers are not installed")
def test_the_codes_are_the_kernels() -> None:
    defined = dict(re.findall(r"^#define\s+(\w+)\s+(0x[0-9a-fA-F]+|\d+)", KERNEL_CODES.read_text(), re.M))
    ours = {"EV_SYN": EV_SYN, "EV_KEY": EV_KEY, "EV_ABS": EV_ABS, "SYN_REPORT": SYN_REPORT,
            "SYN_DROPPED": SYN_DROPPED, "BTN_TL": BTN_TL, "BTN_TR": BTN_TR, "ABS_Y": ABS_Y,
            "ABS_RX": ABS_RX}
    assert {name: int(defined[name], 0) for name in ours} == ours


# --- the reader, on a fake device with evdev's shape -------------------------------------


class FakePad:
    """A gamepad: events pushed by the test, state polls answered from what was pushed."""

    def __init__(self, held: tuple[int, ...] = ()) -> None:
        self.events: asyncio.Queue[Event | None] = asyncio.Queue()
        self.keys = set(held)
        self.axes = {ABS_Y: 128, ABS_RX: 128}
        self.gone = False
        self.closed = False
        self.polls = 0

    def push(self, type_: int, code: int, value: int, apply: bool = True) -> None:
        if apply:
            if type_ == EV_KEY:
                (self.keys.add if value else self.keys.discard)(code)
            elif type_ == EV_ABS:
                self.axes[code] = value
        self.events.put_nowait(Event(0, 0, type_, code, value))

    def unplug(self) -> None:
        self.gone = True
        self.events.put_nowait(None)

    async def async_read_loop(self) -> AsyncIterator[Event]:
        while True:
            event = await self.events.get()
            if event is None:
                raise OSError(19, "No such device")
            yield event

    def active_keys(self) -> list[int]:
        if self.gone:
            raise OSError(19, "No such device")
        self.polls += 1
        return sorted(self.keys)

    def absinfo(self, axis_num: int) -> Info:
        if self.gone:
            raise OSError(19, "No such device")
        return Info(self.axes[axis_num], 0, 255)

    def close(self) -> None:
        self.closed = True


async def _until(predicate: Any, timeout_s: float = 1.0) -> float:
    """Wait until `predicate()`; returns how long it took."""
    start = time.monotonic()
    while not predicate():
        if time.monotonic() - start > timeout_s:
            raise AssertionError("timed out")
        await asyncio.sleep(0.002)
    return time.monotonic() - start


def _reader(pads: list[FakePad], cfg: JoystickConfig = CFG) -> JoystickReader:
    opened: list[str] = []

    def open_source(path: str) -> FakePad:
        opened.append(path)
        if not pads:
            raise OSError(2, "No such file or directory")
        return pads.pop(0)

    return JoystickReader(cfg, DeadMan(cfg), open_source=open_source)


def test_the_reader_replays_a_recorded_stream_and_stops_within_a_quarter_second_of_unplug() -> None:
    async def scenario() -> None:
        pad = FakePad()
        reader = _reader([pad])
        state = reader.state
        task = asyncio.create_task(reader.run())
        mode = lambda: state.decide(time.monotonic()).mode  # noqa: E731
        await _until(lambda: pad.polls > 0)
        assert mode() is Mode.STOP
        # A recorded session: dead-man down, teleop with the stick up and right, teleop up.
        for type_, code, value in [(EV_KEY, DEADMAN, 1), (EV_SYN, SYN_REPORT, 0)]:
            pad.push(type_, code, value)
        await _until(lambda: mode() is Mode.AUTONOMY)
        # Held still for longer than the timeout: no events, the polls keep it alive.
        await asyncio.sleep(0.4)
        assert mode() is Mode.AUTONOMY
        for type_, code, value in [(EV_KEY, TELEOP, 1), (EV_ABS, ABS_Y, 0), (EV_ABS, ABS_RX, 255),
                                   (EV_SYN, SYN_REPORT, 0)]:
            pad.push(type_, code, value)
        await _until(lambda: mode() is Mode.TELEOP)
        cmd = state.decide(time.monotonic()).command
        assert cmd is not None and cmd.speed_mps == pytest.approx(1.0)
        assert cmd.steering_rad == pytest.approx(-math.radians(19.5))
        pad.push(EV_KEY, TELEOP, 0)
        pad.push(EV_SYN, SYN_REPORT, 0)
        await _until(lambda: mode() is Mode.AUTONOMY)
        # Unplugged with the dead-man held.
        pad.unplug()
        took = await _until(lambda: mode() is Mode.STOP)
        assert took < 0.25
        assert "lost" in state.decide(time.monotonic()).reason and pad.closed
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)

    asyncio.run(scenario())


def test_the_reader_resyncs_after_dropped_events_and_ignores_a_button_held_at_open() -> None:
    async def scenario() -> None:
        pad = FakePad(held=(DEADMAN,))  # taped down before the pad was found
        reader = _reader([pad])
        state = reader.state
        task = asyncio.create_task(reader.run())
        await _until(lambda: pad.polls > 0)
        await asyncio.sleep(0.1)
        assert state.decide(time.monotonic()).mode is Mode.STOP
        pad.push(EV_KEY, DEADMAN, 0)
        pad.push(EV_KEY, DEADMAN, 1)
        await _until(lambda: state.decide(time.monotonic()).autonomy_allowed)
        # The kernel's buffer overflowed; the release itself was lost, the poll tells the truth.
        # A stale press after the drop is skipped; the SYN_REPORT ending it brings a poll.
        pad.keys.discard(DEADMAN)
        pad.push(EV_SYN, SYN_DROPPED, 0)
        pad.push(EV_KEY, DEADMAN, 1, apply=False)
        await _until(lambda: state.decide(time.monotonic()).mode is Mode.STOP)
        pad.push(EV_SYN, SYN_REPORT, 0)
        polls = pad.polls
        await _until(lambda: pad.polls > polls)
        assert state.decide(time.monotonic()).reason == "dead-man released"
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)

    asyncio.run(scenario())


def test_the_reader_reopens_a_lost_device() -> None:
    async def scenario() -> None:
        first, second = FakePad(), FakePad()
        cfg = JoystickConfig(enabled=True, reopen_backoff_s=0.05)
        reader = _reader([first, second], cfg)
        task = asyncio.create_task(reader.run())
        await _until(lambda: first.polls > 0)
        first.unplug()
        await _until(lambda: second.polls > 0)
        second.push(EV_KEY, DEADMAN, 1)
        await _until(lambda: reader.state.decide(time.monotonic()).autonomy_allowed)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        assert second.closed

    asyncio.run(scenario())


def test_events_between_a_drop_and_its_report_are_skipped_then_the_state_is_read() -> None:
    pad = FakePad()
    reader = _reader([])
    reader._info = {ABS_Y: Info(128, 0, 255), ABS_RX: Info(128, 0, 255)}  # as run() sets it
    state = reader.state
    state.connected(0.0)
    reader._sync(pad)
    pad.keys.add(DEADMAN)  # pressed for real, but the event saying so was lost
    for event in [Event(0, 0, EV_SYN, SYN_DROPPED, 0), Event(0, 0, EV_KEY, DEADMAN, 0)]:
        reader._on_event(event, pad)  # the stale release after the drop is skipped...
    assert state.decide(time.monotonic()).mode is Mode.STOP  # ...and nothing is trusted yet
    reader._on_event(Event(0, 0, EV_SYN, SYN_REPORT, 0), pad)
    assert state.decide(time.monotonic()).autonomy_allowed  # the poll found it held
