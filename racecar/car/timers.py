"""The daemon's one deadline timer: when the tick next has work, and the timer armed for it.

The tick keeps the VESC fed, judges staleness, pings systemd's watchdog and logs the status
line. Rather than waking on a fixed beat (a 100 Hz one cost about a tenth of the daemon's
CPU), it sleeps until the next of those falls due: a keep-alive, the last healthy scan going
stale (the brake then comes at the stale time itself, not up to a beat later), the status
line or the watchdog, at the latest one keep-alive period from now. Without a joystick every
scan re-arms it, so while scans flow it wakes for the status line and the watchdog only.

Owns the deadlines and the `asyncio` timer handle; what the tick does is the daemon's.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

_MIN_TICK_S = 0.001  # the event loop's timers are in milliseconds (epoll)


def next_tick_s(now: float, keepalive_s: float, next_status_s: float,
                next_watchdog_s: float | None, last_write_s: float | None,
                stale_at_s: float | None) -> float:
    """The next time the tick has work (see the module docstring), never sooner than a timer
    can tell from now: a deadline met exactly is not yet passed (staleness is "older than"),
    so look again a moment later rather than spin."""
    due = min(now + keepalive_s, next_status_s)
    if next_watchdog_s is not None:
        due = min(due, next_watchdog_s)
    if last_write_s is not None:
        due = min(due, last_write_s + keepalive_s)
    if stale_at_s is not None:
        due = min(due, stale_at_s)
    return max(due, now + _MIN_TICK_S)


class TickTimer:
    """The timer and the two periodic deadlines it carries (status line, watchdog)."""

    def __init__(self, callback: Callable[[], None], watchdog_s: float | None) -> None:
        self._callback = callback
        self._handle: asyncio.TimerHandle | None = None
        self.watchdog_s = watchdog_s  # systemd sets it once, in the environment
        self._next_watchdog_s = 0.0
        self._next_status_s = 0.0

    def fired(self) -> None:
        self._handle = None

    def watchdog_due(self, now: float) -> bool:
        """True when the watchdog must be pinged now (and it is then due an interval later)."""
        if self.watchdog_s is None or now < self._next_watchdog_s:
            return False
        self._next_watchdog_s = now + self.watchdog_s
        return True

    def status_due(self, now: float, period_s: float) -> bool:
        """True when a status line is due now; the first call only starts the first window."""
        if now < self._next_status_s:
            return False
        first = not self._next_status_s
        self._next_status_s = now + period_s
        return not first

    def arm(self, now: float, keepalive_s: float, last_write_s: float | None,
            stale_at_s: float | None) -> None:
        """(Re)arm the timer at the next deadline. A timer already due is left to run: scans
        that keep arriving (a slow host) would otherwise push the tick, and with it the status
        line and the watchdog, back for ever."""
        loop = asyncio.get_running_loop()
        handle = self._handle
        if handle is not None:
            if handle.when() <= loop.time():
                return
            handle.cancel()
        watchdog = self._next_watchdog_s if self.watchdog_s is not None else None
        due = next_tick_s(now, keepalive_s, self._next_status_s, watchdog, last_write_s,
                          stale_at_s)
        self._handle = loop.call_at(loop.time() + (due - now), self._callback)
