"""The dead-man switch and teleop in `racecar run`: the real daemon, a subprocess, with the
emulated Hokuyo and VESC on ptys and a joystick whose kernel events arrive on a FIFO
(`fifo_pad`: no /dev/uinput here). Each test is a scenario, an action, and what the emulated
VESC saw. Times are measured and printed (-s) and only bounded generously.
"""

from __future__ import annotations

import asyncio
import os
import time
from pathlib import Path

from bench import Bench, is_forward, walls
from fifo_pad import AXIS_MAX, LAUNCHER, record

from drivers.vesc import SetCurrentBrake, SetDuty
from racecar.car.joystick import EV_ABS, EV_KEY, EV_SYN, SYN_REPORT
from racecar.config import ABS_Y, BTN_TL, BTN_TR

RELEASE_BOUND_S = 0.25 + 0.5  # the 0.25 s, plus scheduling on a loaded 2-core machine


class Pad:
    """The test's end of the FIFO: writes events as a gamepad's kernel driver would."""

    def __init__(self, path: Path) -> None:
        self.path = path
        os.mkfifo(path)
        self.fd: int | None = None
        self.plug()

    def plug(self) -> None:
        # O_RDWR: a FIFO opened this way neither blocks nor needs a reader yet (Linux).
        self.fd = os.open(self.path, os.O_RDWR | os.O_NONBLOCK)

    def unplug(self) -> None:
        assert self.fd is not None
        os.close(self.fd)
        self.fd = None

    def send(self, *events: tuple[int, int, int]) -> None:
        assert self.fd is not None
        os.write(self.fd, b"".join(record(*e) for e in events) + record(EV_SYN, SYN_REPORT, 0))

    def button(self, code: int, pressed: bool) -> None:
        self.send((EV_KEY, code, int(pressed)))


def _config(pad: Pad) -> dict[str, object]:
    return {"drive": {"mode": "straight", "speed_mps": 1.0},
            "joystick": {"enabled": True, "device": str(pad.path), "reopen_backoff_s": 0.1}}


def run(coro):  # type: ignore[no-untyped-def]
    return asyncio.run(asyncio.wait_for(coro, 30))


def test_autonomy_only_while_the_dead_man_is_held(tmp_path: Path) -> None:
    """Scenario: a healthy car with the joystick enabled. Action: nothing held, then the
    dead-man held, released, held again, then the pad unplugged while held. Outcome: it
    drives only while held, and brakes within 0.25 s of a release or an unplug."""

    async def scenario() -> tuple[float, float]:
        pad = Pad(tmp_path / "pad")
        async with Bench(tmp_path, source=walls(left_m=0.5, ahead_m=8.0), config=_config(pad),
                         launcher=LAUNCHER) as bench:
            await bench.wait_for(lambda: "armed" in bench.log(), 5, "armed")
            await asyncio.sleep(0.5)
            start = time.monotonic()
            assert not bench.driving(), f"autonomy needs the dead-man:\n{bench.log()}"
            assert any(isinstance(c, SetCurrentBrake)
                       for _t, c in bench.motor_commands_since(start - 0.5)), bench.log()
            pad.button(BTN_TR, True)
            await bench.wait_for(bench.driving, 2, "driving with the dead-man held")
            await asyncio.sleep(0.4)  # held with no events: the state polls keep it alive
            # (a hold for a late scan on this loaded machine may brake for a moment: wait it out)
            await bench.wait_for(bench.driving, 2, "still driving with the dead-man held")
            assert "joystick silent" not in bench.log()
            pad.button(BTN_TR, False)
            released = await bench.wait_for(bench.braking, RELEASE_BOUND_S, "brake on release")
            await asyncio.sleep(0.2)
            assert bench.braking(), bench.log()
            pad.button(BTN_TR, True)
            await bench.wait_for(bench.driving, 2, "driving again")
            pad.unplug()
            unplugged = await bench.wait_for(bench.braking, RELEASE_BOUND_S, "brake on unplug")
            await asyncio.sleep(0.3)
            assert bench.braking(), f"an unplugged joystick must not let the car run:\n{bench.log()}"
            assert "joystick" in bench.log()
            pad.plug()  # back, with nothing held: still stopped
            await asyncio.sleep(0.4)
            assert bench.braking(), bench.log()
            return released, unplugged

    released, unplugged = run(scenario())
    print(f"dead-man released: brake after {released * 1e3:.0f} ms; "
          f"joystick unplugged: brake after {unplugged * 1e3:.0f} ms")


def test_teleop_passes_the_same_gate_and_may_back_away(tmp_path: Path) -> None:
    """Scenario: an obstacle 0.3 m ahead of the lidar, the car stopped. Action: teleop held,
    the stick pushed forward, then pulled back. Outcome: forward is refused by the gate;
    reversing away passes."""

    async def scenario() -> list[float]:
        pad = Pad(tmp_path / "pad")
        async with Bench(tmp_path, source=walls(left_m=0.5, ahead_m=0.3), config=_config(pad),
                         launcher=LAUNCHER) as bench:
            await bench.wait_for(lambda: "armed" in bench.log(), 5, "armed")
            since = time.monotonic()
            pad.button(BTN_TL, True)
            pad.send((EV_ABS, ABS_Y, 0))  # stick fully up: forward
            await bench.wait_for(lambda: "gate stop" in bench.log(), 3, "the gate's stop")
            await asyncio.sleep(0.3)
            forward = [c for _t, c in bench.motor_commands_since(since) if is_forward(c)]
            assert not forward, "teleop into an obstacle must be refused"
            pad.send((EV_ABS, ABS_Y, AXIS_MAX))  # stick fully down: reverse
            await bench.wait_for(lambda: isinstance(bench.last_motor(), SetDuty)
                                 and bench.last_motor().duty < 0, 2, "reversing")
            since = time.monotonic()

            def duties() -> list[float]:
                return [c.duty for _t, c in bench.motor_commands_since(since)
                        if isinstance(c, SetDuty)]

            # Counted in commands, not time: a hold for a late scan on this loaded machine
            # brakes for 10 healthy scans (0.25 s) before the car may move again.
            await bench.wait_for(lambda: len(duties()) >= 12, 3, "12 reverse commands")
            return duties()

    duties = run(scenario())
    print(f"teleop reverse duty {min(duties):+.3f}..{max(duties):+.3f}")
    assert duties and all(d < 0 for d in duties)


def test_teleop_drives_by_hand_where_the_way_is_clear(tmp_path: Path) -> None:
    """Scenario: a clear road. Action: teleop held, the stick half up. Outcome: the car drives
    forward at about half the teleop speed scale; letting go of the button brakes."""

    async def scenario() -> tuple[float, float]:
        pad = Pad(tmp_path / "pad")
        async with Bench(tmp_path, source=walls(left_m=0.5, ahead_m=8.0), config=_config(pad),
                         launcher=LAUNCHER) as bench:
            await bench.wait_for(lambda: "armed" in bench.log(), 5, "armed")
            pad.button(BTN_TL, True)
            pad.send((EV_ABS, ABS_Y, 64))  # about half-way up
            await bench.wait_for(bench.driving, 2, "driving by hand")
            await asyncio.sleep(0.2)
            duty = bench.vesc.last_duty.value
            pad.button(BTN_TL, False)
            took = await bench.wait_for(bench.braking, RELEASE_BOUND_S, "brake on teleop release")
            return duty, took

    duty, took = run(scenario())
    print(f"teleop half stick: duty {duty:+.3f}; released: brake after {took * 1e3:.0f} ms")
    assert duty > 0
