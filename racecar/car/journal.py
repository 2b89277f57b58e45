"""What a person reads in the journal while the car runs: a line per state change, and a status
line a period (scan rate, latency, speed, steering, the gate), never one per scan.

Owns the formatting and the "has it changed" test only. It reads the supervisor's, the gate's
and the joystick's state as the daemon hands them over, and must not change any of them.
"""

from __future__ import annotations

import logging
import statistics

from racecar.car.joystick import Decision, Mode
from racecar.car.supervisor import Health, Supervisor
from racecar.control.command import StopReason
from racecar.control.gate import GateVerdict
from racecar.control.recovery import Phase, Recovery

_LOGGER = logging.getLogger("racecar")


class StatusWindow:
    """What happened since the last status line."""

    def __init__(self) -> None:
        self.scans = 0
        self.replaced = 0
        self.latencies_s: list[float] = []

    def describe(self) -> str:
        if not self.latencies_s:
            return "none"
        return (f"median {statistics.median(self.latencies_s) * 1e3:.2f} ms, "
                f"max {max(self.latencies_s) * 1e3:.2f} ms")


class Journal:
    """`state` on every scan and tick (it logs only what changed); `status` once a period."""

    def __init__(self) -> None:
        self.window = StatusWindow()
        self._shown = ("", "")  # (health line, gate line) last logged
        self._shown_state: tuple[object, ...] = ()  # what they were made from
        self._recovery_shown: tuple[Phase, int] = (Phase.DRIVE, 0)

    def state(self, sup: Supervisor, verdict: GateVerdict, hand: Decision | None) -> None:
        # Called every tick and every scan: compare the raw state, format only on a change.
        state = (sup.health, sup.reason, verdict.reason, hand.mode if hand is not None else None)
        if state == self._shown_state:
            return
        self._shown_state = state
        health = "armed" if sup.health is Health.ARMED else f"{sup.health.value}: {sup.reason}"
        if hand is not None and hand.mode is not Mode.AUTONOMY and sup.health is Health.ARMED:
            health = f"armed, joystick: {hand.mode.value}{f' ({hand.reason})' if hand.reason else ''}"
        gate = "" if verdict.reason is StopReason.NONE else f"gate stop: {verdict.reason.value}"
        if health != self._shown[0]:
            _LOGGER.log(logging.WARNING if sup.health is Health.HELD else logging.INFO, "%s", health)
        if gate != self._shown[1]:
            if gate:
                _LOGGER.warning("%s", gate)
            else:
                _LOGGER.info("gate clear")
        self._shown = (health, gate)

    def recovery(self, recovery: Recovery | None) -> None:
        """A line when a recovery begins (each attempt), one when the car drives on, and one
        saying why when it is stuck; never one per leg."""
        if recovery is None:
            return
        phase = recovery.phase
        shown_phase, shown_attempt = self._recovery_shown
        if phase is Phase.DRIVE:
            if shown_phase is not Phase.DRIVE:
                _LOGGER.info("recovered: driving on")
        elif phase is Phase.STUCK:
            if shown_phase is not Phase.STUCK:
                _LOGGER.warning("%s", recovery.reason)
        elif shown_phase in (Phase.DRIVE, Phase.STUCK) or recovery.attempts != shown_attempt:
            _LOGGER.info("recovering: %s", recovery.reason)
        self._recovery_shown = (phase, recovery.attempts)

    def status(self, period_s: float, speed_mps: float, steering_rad: float,
               measured_mps: float | None) -> str:
        """Log the status line of the window that ends now, start a new one, return the line."""
        window, self.window = self.window, StatusWindow()
        measured = f"{measured_mps:.2f}" if measured_mps is not None else "none"
        line = (f"scans {window.scans / period_s:.1f}/s "
                f"(replaced {window.replaced}), latency {window.describe()}, "
                f"speed {speed_mps:.2f} m/s (measured {measured}), steering {steering_rad:+.3f} rad, "
                f"{self._shown[0]}{', ' + self._shown[1] if self._shown[1] else ''}")
        _LOGGER.info("status: %s", line)
        return line
