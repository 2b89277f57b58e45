"""The daemon's one deadline timer (`racecar.car.timers`): it wakes for the next thing due, not
on a beat. Scenario: the deadlines the tick has (a keep-alive, a scan going stale, the status
line, the watchdog). Outcome: the wake-up is the earliest of them, never a deadline already
passed, and the periodic lines fall due once a period."""

from __future__ import annotations

import asyncio

import pytest

from racecar.car.timers import TickTimer, next_tick_s

KEEPALIVE_S = 0.04


@pytest.mark.parametrize(("name", "status", "watchdog", "write", "stale", "due"), [
    # Nothing sooner: one keep-alive period from now at the latest.
    ("a keep-alive period", 10.0, None, None, None, 1.04),
    ("the keep-alive after the last write", 10.0, None, 0.99, None, 1.03),
    ("the last healthy scan going stale", 10.0, None, 0.99, 1.02, 1.02),
    ("the status line", 1.01, None, 0.99, 1.02, 1.01),
    ("the watchdog", 10.0, 1.005, 0.99, 1.02, 1.005),
    # Met exactly is not yet passed: a moment later, never a spin on a past deadline.
    ("a deadline already passed", 10.0, None, 0.9, 0.95, 1.001),
])
def test_the_tick_wakes_for_the_next_deadline(name, status, watchdog, write, stale, due) -> None:
    assert next_tick_s(1.0, KEEPALIVE_S, status, watchdog, write, stale) == pytest.approx(due)


def test_the_status_line_falls_due_once_a_period_after_a_first_window() -> None:
    timer = TickTimer(lambda: None, watchdog_s=None)
    assert not timer.status_due(5.0, 1.0)  # the first window starts: nothing to report yet
    assert [timer.status_due(t, 1.0) for t in (5.5, 6.0, 6.2, 7.0)] == [False, True, False, True]
    assert not timer.watchdog_due(100.0)  # no watchdog: never due


def test_the_watchdog_falls_due_at_once_then_every_interval() -> None:
    timer = TickTimer(lambda: None, watchdog_s=0.1)
    assert [timer.watchdog_due(t) for t in (1.0, 1.05, 1.11, 1.15, 1.22)] == [
        True, False, True, False, True]


def test_a_timer_already_due_is_not_pushed_back_by_a_re_arm() -> None:
    """Scenario: the timer falls due while scans keep re-arming it (a slow host). Outcome: it
    fires anyway, so the status line and the watchdog cannot be put off for ever."""
    async def scenario() -> int:
        loop = asyncio.get_running_loop()
        fired = []
        timer = TickTimer(lambda: fired.append(loop.time()), watchdog_s=None)
        now = loop.time()
        timer.arm(now, 0.01, None, None)
        while loop.time() < now + 0.02:  # due after 10 ms; the loop is busy past it
            pass
        timer.arm(loop.time(), 10.0, None, None)  # a scan's re-arm, far later
        await asyncio.sleep(0.05)
        return len(fired)

    assert asyncio.run(scenario()) == 1
