"""The rehearsal: the control step run once more on the last scan just before the next is due.

On a shared host the code of a step that runs once a scan period has gone cold by the next
scan: on this project's VM a step took three to four times as long 25 ms after the one before
as back to back (README, issue 18). With `[daemon] rehearse_lead_s` above 0 the daemon steps a
pipeline of the rehearsal's own on the last scan that long before the next scan is due, and
throws the command away, so that the step on the next scan finds the code warm.
`benchmarks/e2e_latency.py --together` measured the median from a scan's last byte to its
command's first at three quarters of the time without it, for 18 % more CPU (with the
GET_VALUES poll's lead the same, 3 ms, so that one wake-up does both). 0 turns it off: a
computer whose caches stay warm between scans gains nothing from it.

Owns only that pipeline. It has no motor and no link, shares no state with the pipeline that
drives the car, and what it computes goes nowhere: the car does exactly what it would do
without it. A rehearsal that raises ends the rehearsals (logged once), never the daemon.
"""

from __future__ import annotations

import asyncio
import logging
import time

from drivers.types import Scan, Telemetry
from racecar.command import DriveCommand
from racecar.config import Config
from racecar.pipeline import Pipeline

_LOGGER = logging.getLogger(__name__)


class Rehearsal:
    """`after_step` after each step on a scan; `rehearsals` counts the steps rehearsed."""

    def __init__(self, config: Config) -> None:
        self._config = config
        self._lead_s = config.daemon.rehearse_lead_s
        self._pipeline: Pipeline | None = None  # made at the first rehearsal
        self._timer: asyncio.TimerHandle | None = None
        self._failed = False
        self.rehearsals = 0

    def after_step(self, scan: Scan, telemetry: Telemetry | None, next_scan_s: float,
                   speed_limit_mps: float | None = None,
                   desired: DriveCommand | None = None) -> None:
        """Rehearse `scan` `rehearse_lead_s` before `next_scan_s` (monotonic; at once if that is
        past), with the step's own speed limit and desired command (teleop), so that it runs
        the same code: the step on the next scan re-arms it, so a scan early or late costs
        one rehearsal at most."""
        self.cancel()
        if self._failed:
            return
        # On the loop's clock, which is time.monotonic(): at the very time a poll set for the
        # same lead (`[vesc] telemetry_lead_s`, `VescLink.poll_at`) is due, so both share a
        # wake-up.
        self._timer = asyncio.get_running_loop().call_at(
            next_scan_s - self._lead_s, self._run, scan, telemetry, speed_limit_mps, desired)

    def cancel(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _run(self, scan: Scan, telemetry: Telemetry | None, speed_limit_mps: float | None,
             desired: DriveCommand | None) -> None:
        self._timer = None
        try:
            if self._pipeline is None:
                self._pipeline = Pipeline(self._config)
            self._pipeline.step(scan, telemetry, time.monotonic(), speed_limit_mps, desired)
        except Exception:  # the car's own step on the same code is the one that must not fail
            self._failed = True
            _LOGGER.exception("rehearsal failed; no more rehearsals")
            return
        self.rehearsals += 1
