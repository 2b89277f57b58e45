"""Whether the car may move at all, judged from the health of its inputs. Pure: no I/O, no clock.

The gate (`racecar.control.gate`) judges what the lidar shows; this judges whether the lidar and the
VESC can be believed. The car may drive only while:

- both devices are up: the lidar streaming (not lost, and not reporting a fault in its own
  diagnosis), the VESC connected and not reporting a fault code (a VESC in fault has stopped
  driving the motor itself and ignores commands for a while; braking is what it will obey next);
- the last healthy scan is younger than `stale_scan_periods` scan periods (a scan is healthy when
  its sensor timestamp advanced and at least `min_valid_fraction` of its beams are measured: a
  range, or no echo, which is what a sound sensor in open space returns; error codes (a blinded,
  dirty or interfered sensor) and too-near codes (a covered window) are not, so such a sensor is
  held at the stale time, as a stalled one is);
- after start-up and after any of the above failed, `healthy_scans_to_arm` healthy scans in a
  row have arrived since, every one of them while both devices were up: scans that arrive while
  the VESC is lost or in fault do not count, so the car re-arms only a run of scans after the
  VESC is back.

Telemetry is not needed to drive, but while it is missing, stale or untrustworthy (the VESC in
fault) the daemon caps the speed at `stale_telemetry_speed_mps` (the gate separately assumes the
worse of commanded and measured speed).

Every method takes the time it is asked about (`now_s`, monotonic seconds) so the daemon, the
simulator and the tests drive it the same way. It never touches a port and never writes a
command; it only says yes or no, and why.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from drivers.types import Beam, Scan
from racecar.config import DaemonConfig

# A plain int for the per-scan comparison (an enum member is a metaclass look-up per use).
_MEASURED_BELOW = int(Beam.NO_ECHO)


class Health(str, enum.Enum):
    STARTING = "starting"  # waiting for both devices and a run of healthy scans
    ARMED = "armed"  # inputs are healthy: the pipeline's gated command goes to the motor
    HELD = "held"  # an input failed: brake until it recovers and a healthy run has arrived


@dataclass(frozen=True, slots=True)
class Verdict:
    may_drive: bool
    reason: str  # why not, or "" when it may


class Supervisor:
    """The health state machine; see the module docstring for the rules."""

    def __init__(self, cfg: DaemonConfig, scan_period_s: float,
                 why_starting: str = "waiting for the lidar and the VESC") -> None:
        self._cfg = cfg
        self._scan_period_s = scan_period_s
        self.health = Health.STARTING
        self.reason = why_starting
        self._lidar_up = False
        self._vesc_up = False
        self._telemetry_fresh = False
        self._last_sensor_time_s: float | None = None
        self._last_healthy_s: float | None = None
        self._healthy_run = 0
        self._verdict = Verdict(False, why_starting)

    @property
    def stale_after_s(self) -> float:
        return self._cfg.stale_scan_periods * self._scan_period_s

    @property
    def stale_at_s(self) -> float | None:
        """While armed, the time at which the car is held if no healthy scan comes first."""
        if self.health is not Health.ARMED or self._last_healthy_s is None:
            return None
        return self._last_healthy_s + self.stale_after_s

    def set_scan_period(self, scan_period_s: float) -> None:
        """The lidar's period from its PP reply, known only once it has answered."""
        self._scan_period_s = scan_period_s

    def lidar(self, up: bool, reason: str) -> None:
        self._lidar_up = up
        if not up:
            self._hold(f"lidar: {reason}")

    def vesc(self, up: bool, reason: str) -> None:
        self._vesc_up = up
        if not up:
            self._hold(f"vesc: {reason}")

    def telemetry(self, fresh: bool) -> None:
        self._telemetry_fresh = fresh

    def speed_limit_mps(self) -> float | None:
        """The cap on commanded speed while telemetry is missing or stale; None when fresh."""
        return None if self._telemetry_fresh else self._cfg.stale_telemetry_speed_mps

    def scan(self, scan: Scan, now_s: float) -> str:
        """Judge one scan as it arrives: "" when healthy, else what is wrong with it.

        An unhealthy scan must not be driven on, but it does not stop the car by itself: the
        car is held once no healthy scan has come for `stale_after_s` (see `verdict`).
        """
        problem = self._scan_problem(scan)
        self._last_sensor_time_s = scan.sensor_time_s
        if problem:
            self._healthy_run = 0
            return problem
        self._last_healthy_s = now_s
        if not (self._lidar_up and self._vesc_up):
            self._healthy_run = 0  # a run counts only with every input up (see the docstring)
            return ""
        self._healthy_run += 1
        if self.health is not Health.ARMED and self._healthy_run >= self._cfg.healthy_scans_to_arm:
            self.health = Health.ARMED
            self.reason = ""
        return ""

    def verdict(self, now_s: float) -> Verdict:
        """May the car drive now? Holds the car when the last healthy scan is too old."""
        if self.health is Health.ARMED:
            if self._last_healthy_s is None or now_s - self._last_healthy_s > self.stale_after_s:
                self._hold(f"lidar: no healthy scan for {self.stale_after_s * 1e3:.0f} ms")
        verdict = self._verdict
        if verdict.may_drive is not (self.health is Health.ARMED) or verdict.reason != self.reason:
            verdict = self._verdict = Verdict(self.health is Health.ARMED, self.reason)
        return verdict  # the same object while nothing changes: none made per scan

    def _scan_problem(self, scan: Scan) -> str:
        if self._last_sensor_time_s is not None and scan.sensor_time_s <= self._last_sensor_time_s:
            return "timestamp did not advance"
        beams = scan.beams
        # One comparison for both: RANGE is 0 and NO_ECHO 1, the only classes below TOO_NEAR.
        measured = np.count_nonzero(beams <= _MEASURED_BELOW)
        fraction = measured / max(1, beams.size)
        if fraction < self._cfg.min_valid_fraction:
            return f"only {100 * fraction:.0f} % of beams measured (a range or no echo)"
        return ""

    def _hold(self, reason: str) -> None:
        self._healthy_run = 0
        if self.health is Health.STARTING:
            self.reason = reason
            return
        self.health = Health.HELD
        self.reason = reason
