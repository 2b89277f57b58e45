"""One control step: scan (and the car's state) in, gated DriveCommand out.

Owns the wiring of the control core, the same for the daemon, the simulator and the tests:

    scan ─▶ ScanPoints ─▶ wall follower ─▶ window ─▶ recovery ─▶ gate ─▶ command
                 └──▶ odometry, scan memory ──────────┴──────────┘

the scan's points (`ScanPoints`); the desired command: the wall follower's wish shaped by the
dynamic window (`racecar.control.window`), or a controller's (`[drive] mode = "controller"`,
`racecar.control.controller`: shaped and recovered from only if it asks, `keep_going`), or the
`straight` mode (constant speed, steering zero, as the seed's safety experiments drove), or a
person's teleop command, neither shaped;
the recovery (`racecar.control.recovery`), which takes over the follower's place after a stop
that does not go away; and the gate, which alone produces the returned command. The odometry
and the memory of recent scans (`racecar.control.odometry`) serve the recovery and the gate's
test of a backward command. Deterministic: the same sequence of inputs gives the same
sequence of commands. No I/O and no clock of its own: the caller passes `now_s`.

The conversion to VESC units (`racecar.control.actuation.Actuator`) is a separate step, so the caller
decides when commands are sent.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.types import Scan, Telemetry
from racecar.config import Config, DriveMode, SafetyMethod
from racecar.control.actuation import measured_speed_mps, steering_range_rad
from racecar.control.command import DriveCommand, StopReason
from racecar.control.controller import StepRunner, controller_step
from racecar.control.footprints import car_footprint
from racecar.control.gate import Gate, GateVerdict
from racecar.control.geometry import ScanPoints
from racecar.control.odometry import Odometry, ScanMemory
from racecar.control.recovery import Recovery
from racecar.control.wall_fit import WallEstimate
from racecar.control.wall_follower import WallFollower
from racecar.control.window import Window

# The gate's stops for something in the way (not for missing data or a speed cap): the ones a
# recovery may drive round.
_OBSTACLE_STOPS = frozenset((StopReason.PATH, StopReason.FRONT, StopReason.SIDE_LEFT,
                             StopReason.SIDE_RIGHT, StopReason.REAR))
_AT_REST_MPS = 0.05  # slower than this by the VESC's telemetry: standing still
_AT_REST_WITHOUT_TELEMETRY_S = 0.5  # told to stop this long, with no telemetry: standing still


class Pipeline:
    """`step()` once per scan; `desired`, `wall` and `verdict` describe the last step."""

    def __init__(self, config: Config, runner: StepRunner | None = None) -> None:
        self.config = config
        self.steering_range = steering_range_rad(config.actuation,
                                                 math.radians(config.car.max_steering_deg))
        self._points = ScanPoints()
        self._follower = WallFollower(config, self.steering_range)
        self._gate = Gate(config, self.steering_range)
        # mode "controller": drive.controller's wish in the follower's place (`runner` calls
        # its step: the daemon's has a thread of its own, racecar.control.controller).
        self._controller = controller_step(config, self.steering_range, self._points,
                                           lambda: self._gate.holding, runner)
        self._window = Window(config, self.steering_range)
        self._shaping = config.window.enabled
        following = (config.drive.mode is DriveMode.WALL_FOLLOW
                     or (self._controller is not None and self._controller.keep_going))
        self.recovery = (Recovery(config, self._window, self.steering_range)
                         if config.recovery.enabled and following else None)
        self.odometry = Odometry(config.car.wheelbase_m, config.car.rear_axle_m,
                                 config.safety.steering_rate_radps)
        # The footprint judges backward commands on what the car remembers behind it.
        remembers = config.safety.method is SafetyMethod.FOOTPRINT
        self._memory = ScanMemory(config.recovery.memory_m if remembers else 0.0)
        self._car = car_footprint(config)
        self._last = DriveCommand(0.0, 0.0, brake=True)  # the command of the last step
        self._last_moving_s = -math.inf  # when the car was last told to move or seen moving
        self._behind: tuple[np.ndarray, np.ndarray] | None = None
        self.desired = DriveCommand(0.0, 0.0)

    @property
    def wall(self) -> WallEstimate | None:
        """The last wall estimate (None in straight mode or when the fit failed)."""
        return self._follower.last

    @property
    def verdict(self) -> GateVerdict:
        return self._gate.last

    def step(self, scan: Scan, telemetry: Telemetry | None, now_s: float,
             speed_limit_mps: float | None = None,
             desired: DriveCommand | None = None) -> DriveCommand:
        """One control step.

        Args:
            scan: the newest scan.
            telemetry: the newest VESC reply, or None if there is none; the gate judges its age.
            now_s: the monotonic time of this step (s).
            speed_limit_mps: a cap on the desired forward speed set by the caller (the daemon
                caps it while telemetry is stale); None for no cap.
            desired: a command to gate instead of the driving mode's (teleop); the wall
                follower does not run on this step.

        Returns:
            The gate's command: the desired one if it may pass, else a braking stop with its
            reason.
        """
        self._points.update(scan)
        time_s = scan.sensor_time_s
        measured = self._fresh_speed(telemetry, now_s)
        self.odometry.update(time_s, self._last.speed_mps if measured is None else measured,
                             self._last.steering_rad)
        if self.odometry.jumped:
            self._memory.clear()
        self._memory.remember(self._points, self.odometry.pose)
        self._behind = None  # this step's, worked out once when first asked for
        teleop = desired is not None
        if desired is None:
            desired = self._mode_command(scan, telemetry, now_s, measured)
        if speed_limit_mps is not None and desired.speed_mps > speed_limit_mps:
            desired = DriveCommand(speed_limit_mps, desired.steering_rad, desired.brake,
                                   desired.reason)
        if self.recovery is not None and not teleop:
            override = self.recovery.step(desired, self._points, self._held(),
                                          self._at_rest(measured, now_s), self.odometry,
                                          self, time_s)
            if override is not None:
                desired = override
        self.desired = desired
        behind = self.behind() if desired.speed_mps < 0.0 else None
        command = self._gate.check(desired, self._points, telemetry, now_s, behind)
        if command.speed_mps != 0.0 or (measured is not None and abs(measured) >= _AT_REST_MPS):
            self._last_moving_s = now_s
        self._last = command
        return command

    def _fresh_speed(self, telemetry: Telemetry | None, now_s: float) -> float | None:
        """The VESC's measured speed (signed), while its telemetry is fresh; else None."""
        if (telemetry is not None
                and 0.0 <= now_s - telemetry.host_time_s <= self.config.vesc.telemetry_timeout_s):
            return measured_speed_mps(telemetry, self.config.actuation)
        return None

    def _held(self) -> bool:
        """The gate stopped the car on the last step for something in its way."""
        return self._gate.last.reason in _OBSTACLE_STOPS

    def _at_rest(self, measured: float | None, now_s: float) -> bool:
        """Standing still: by fresh telemetry; without it, told to stop for a while."""
        if measured is not None:
            return abs(measured) < _AT_REST_MPS
        return now_s - self._last_moving_s >= _AT_REST_WITHOUT_TELEMETRY_S

    # What the car knows beyond the scan (`racecar.control.recovery.Surroundings`).

    def behind(self) -> tuple[np.ndarray, np.ndarray]:
        """The remembered points the scan cannot see, in the lidar frame (the recovery and the
        gate both ask on a step backwards: worked out once a step)."""
        if self._behind is None:
            self._behind = self._memory.behind(self.odometry.pose, self._points.field_of_view,
                                               self._car)
        return self._behind

    def known_free(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Which points (lidar frame) are known free: seen through now, or where the car was."""
        return self._memory.known_free(x, y, self.odometry.pose, self._points, self._car)

    def _mode_command(self, scan: Scan, telemetry: Telemetry | None, now_s: float,
                      measured: float | None) -> DriveCommand:
        """The driving mode's wish; `measured` the VESC's speed while fresh (None: not)."""
        drive = self.config.drive
        if self._controller is not None:  # the controller's wish, where the follower's goes
            wish = self._controller.step(scan, telemetry, now_s)
            if not (self._shaping and self._controller.keep_going):
                return wish
            wall = self._controller.wall
        elif drive.mode is DriveMode.STRAIGHT:
            return DriveCommand(drive.speed_mps, 0.0)
        else:
            # The follower schedules its steering on the speed the VESC measures, while fresh.
            wish = self._follower.step(self._points, scan.sensor_time_s,
                                       held=self._gate.holding,
                                       speed_mps=None if measured is None else abs(measured))
            if not self._shaping:
                return wish
            wall = self._follower.last
        # The window plans forward: a car still backing up has no forward speed yet.
        return self._window.shape(wish, self._points, scan.sensor_time_s,
                                  None if measured is None else max(measured, 0.0), wall)
