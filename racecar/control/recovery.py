"""A stop is not the end: what the car does when the gate has stopped it for something that
does not go away.

    DRIVE ──stopped at rest, the wish blocked for wait_s──▶ CREEP: the nearest arc forward
      ▲                                                     clear at creep speed, creep_distance_m
      │                                                    (none, or stopped again: ▼)
      │                                                    BACK ◀──▶ TURN: a many-point turn,
      ├──── the wish's arc clear again, after any leg ───── backing up with one lock, creeping
      │                                                     forward with the other
      └── the wish clear again ── STUCK: attempts used without progress; a stop that says why

An attempt is one recovery, from the stall until the follower drives again: a creep, or a
turn of at most `turn_legs` legs backwards (a turn that runs out of legs is a failed attempt;
the next one turns the other way). `progress_m` driven forward by the follower since the last
attempt counts the attempts from 0 again, so a car that recovers and drives on never runs out
of them. Every command of a recovery goes through the gate like any other: a forward one
is judged on its arc, a backward one on the footprint swept backwards against the scan and the
remembered points (`racecar.control.odometry.ScanMemory`).

The turn swings the car's nose toward the side with the more room (the forward full-lock arc
and the backward arc of the other lock, clear the farther together): backing up steered away
from that side, then creeping forward steered toward it, each leg on the arc that turns the
most that way for its length and as far as that arc is clear, until the wish's own arc is clear far enough (the window's look ahead) to drive on. So a
car in a pocket too small to turn in backs out and turns round; a car that turned too tight
round a thin wall's tip backs off it and comes round wider. It never backs farther than it
has driven forward, so it stays on ground its scans saw. Forward legs keep the window's box
clear (the gate's and a noise margin), backward legs the gate's, shrunk to what is already
inside it; so a leg backwards may end with a wall in the forward legs' margin, and then, before
the car is stuck, one leg forwards keeps only the gate's cushions, shrunk the same way.

No I/O, no clock: time is the scans', distances the odometry's.
"""

from __future__ import annotations

import enum
from typing import Protocol

import numpy as np

from racecar.config import Config
from racecar.control.arcs import arc_clearance_m, reversed_box, reversed_points
from racecar.control.command import DriveCommand, StopReason
from racecar.control.footprints import car_footprint, gate_footprint, pose_after_arc, relaxed_box
from racecar.control.geometry import Footprint, ScanPoints
from racecar.control.odometry import Odometry
from racecar.control.window import Window


class Surroundings(Protocol):
    """What the car knows around it beyond the scan, in the lidar frame, worked out only when
    asked for (`racecar.control.odometry.ScanMemory`)."""

    def behind(self) -> tuple[np.ndarray, np.ndarray]:
        """The remembered points the scan cannot see."""

    def known_free(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Which points are known free: seen through now, or where the car was."""


# Backing up, the rear of the car is checked for known ground every this far along the leg.
_KNOWN_STEP_M = 0.05
# A leg needs at least this much clear, beyond its stopping distance, to be worth driving (a
# few centimetres gain nothing but wear); a leg ends when less than its stopping distance is.
_MIN_LEG_M = 0.05


class Phase(str, enum.Enum):
    DRIVE = "drive"  # the follower drives, through the window and the gate
    CREEP = "creep"  # the nearest arc forward clear at creep speed
    BACK = "back"  # a turn's leg backwards
    TURN = "turn"  # a turn's leg forwards, at full lock toward the turn's side
    STUCK = "stuck"  # the attempts are used: a stop, until the way clears


class Recovery:
    """`step()` once per scan: None while the follower drives, else the command in its place.
    `phase` and `reason` say what it is doing and why, for the journal."""

    def __init__(self, config: Config, window: Window, steering_range: tuple[float, float]) -> None:
        self._cfg = config.recovery
        self._window = window
        self._cruise_mps = config.drive.speed_mps
        self._box = gate_footprint(config)
        self._car = car_footprint(config)
        self._tolerance_m = config.safety.cushion_tolerance_m
        self._arcs = np.linspace(*steering_range, config.window.arcs)
        self._lo, self._hi = steering_range
        self.phase = Phase.DRIVE
        self.attempts = 0
        self.reason = ""
        self._blocked_since_s: float | None = None
        self._start_m = 0.0  # the odometry's distance (forward or backward) at the leg's start
        self._progress_from_m = 0.0  # the follower's forward distance at the last attempt
        self._driven_m = 0.0  # forward distance the follower drove (in DRIVE), in all
        self._last_forward_m = 0.0
        self.legs = 0  # legs backwards in this attempt
        self._side = 1.0  # the turn's side: +1 swings the nose left, -1 right
        self._steering = 0.0
        self._leg_box = self._window.box  # the box a forward leg keeps clear

    def step(self, wish: DriveCommand, points: ScanPoints, held: bool, at_rest: bool,
             odometry: Odometry, around: Surroundings, time_s: float) -> DriveCommand | None:
        """What to ask the gate for this step instead of the (shaped) wish, or None.

        Args:
            wish: the follower's command, shaped by the window.
            points: the scan's points.
            held: the gate stopped the car on the last step, for something in its way.
            at_rest: the car stands still (by fresh telemetry, or no drive command for a while).
            odometry: the car's dead-reckoned pose and distances.
            around: what the car knows beyond the scan (asked for only to back up).
            time_s: the scan's time (s).
        """
        if self.phase is Phase.DRIVE:
            self._driven_m += max(odometry.forward_m - self._last_forward_m, 0.0)
        self._last_forward_m = odometry.forward_m
        if self._driven_m - self._progress_from_m >= self._cfg.progress_m:
            self.attempts = 0
        if self.phase is Phase.STUCK:
            return self._stuck(wish, points, time_s)
        if self.phase is not Phase.DRIVE and self._wish_clear(wish, points):
            return self._resume()
        stalled = self._stalled(held, at_rest, time_s)
        if self.phase is Phase.DRIVE:
            if not stalled or not (wish.speed_mps > 0.0 and not wish.brake):
                return None
            return self._attempt(wish, points, odometry, around)
        if self.phase is Phase.CREEP:
            left_m = self._cfg.creep_distance_m - (odometry.forward_m - self._start_m)
            if left_m <= 0.0:
                return self._resume()
            creep = None if stalled else self._creep_arc(wish, points, left_m)
            if creep is None:
                return self._begin_turn(points, odometry, around)
            self._steering = creep
            return DriveCommand(self._cfg.creep_speed_mps, creep)
        if self.phase is Phase.BACK:
            backed_m = odometry.backward_m - self._start_m
            room_m = min(self._cfg.reverse_distance_m, odometry.forward_m)
            clear = self._back_clearances(points, around, room_m - backed_m,
                                          np.array([self._steering]))[0]
            if held or backed_m >= room_m or clear < self._leg_stop_m(reverse=True):
                return self._turn_forward(points, odometry, around)
            return DriveCommand(-self._cfg.reverse_speed_mps, self._steering)
        # TURN: forward along the leg's arc, as far as it is clear (of the box it began with).
        clear = self._forward_clearance(points, self._steering, self._cfg.reverse_distance_m,
                                        self._leg_box)
        if stalled or clear < self._leg_stop_m(reverse=False):
            return self._attempt_back(points, odometry, around)
        return DriveCommand(self._cfg.creep_speed_mps, self._steering)

    # --- the phases -------------------------------------------------------------------------

    def _stalled(self, held: bool, at_rest: bool, time_s: float) -> bool:
        """The gate has held the car at rest for `wait_s`."""
        if not (held and at_rest):
            self._blocked_since_s = None
            return False
        if self._blocked_since_s is None:
            self._blocked_since_s = time_s
        return time_s - self._blocked_since_s >= self._cfg.wait_s

    def _next_attempt(self, odometry: Odometry) -> bool:
        """Count an attempt; False when they are used up."""
        self._blocked_since_s = None
        self.attempts += 1
        self.legs = 0
        self._progress_from_m = self._driven_m
        return self.attempts <= self._cfg.attempts

    def _attempt(self, wish: DriveCommand, points: ScanPoints, odometry: Odometry,
                 around: Surroundings) -> DriveCommand:
        """Begin a recovery: creep forward if an arc is clear at creep speed, else turn."""
        if not self._next_attempt(odometry):
            return self._give_up()
        creep = self._creep_arc(wish, points, self._cfg.creep_distance_m)
        if creep is None:
            return self._begin_turn(points, odometry, around, counted=True)
        self.phase, self._steering, self._start_m = Phase.CREEP, creep, odometry.forward_m
        self.reason = f"creeping round (attempt {self.attempts} of {self._cfg.attempts})"
        return DriveCommand(self._cfg.creep_speed_mps, creep)

    def _begin_turn(self, points: ScanPoints, odometry: Odometry, around: Surroundings,
                    counted: bool = False) -> DriveCommand:
        """Choose the turn's side (the more room) and begin with a leg backwards."""
        locks = np.array([self._hi, self._lo])
        ahead = arc_clearance_m(points.x, points.y, self._window.box, locks, 2.0)
        back = self._back_clearances(points, around, 2.0, locks[::-1])
        self._side = 1.0 if ahead[0] + back[0] >= ahead[1] + back[1] else -1.0
        if not counted and not self._next_attempt(odometry):
            return self._give_up()
        return self._back(points, odometry, around)

    def _attempt_back(self, points: ScanPoints, odometry: Odometry,
                      around: Surroundings) -> DriveCommand | None:
        """The next leg backwards of the turn; out of legs, the next attempt, the other way."""
        self.legs += 1
        if self.legs > self._cfg.turn_legs:
            if not self._next_attempt(odometry):
                return self._give_up()
            self._side = -self._side
        return self._back(points, odometry, around)

    def _back(self, points: ScanPoints, odometry: Odometry, around: Surroundings) -> DriveCommand:
        """A leg backwards, the nose swinging toward the turn's side as far as the room allows;
        the forward leg if there is no room behind."""
        room_m = min(self._cfg.reverse_distance_m, odometry.forward_m)
        steering = self._leg_arc(self._back_clearances(points, around, room_m), -self._side,
                                 reverse=True)
        if steering is None:
            return self._turn_forward(points, odometry, around, backed=False)
        self.phase, self._steering, self._start_m = Phase.BACK, steering, odometry.backward_m
        self.reason = (f"backing up to turn {self._side_name} (attempt {self.attempts} of "
                       f"{self._cfg.attempts}, leg {self.legs + 1})")
        return DriveCommand(-self._cfg.reverse_speed_mps, steering)

    def _turn_forward(self, points: ScanPoints, odometry: Odometry, around: Surroundings,
                      backed: bool = True) -> DriveCommand:
        """A leg forwards, turning toward the turn's side as tightly as the room allows, clear
        of the window's box. If there is none and the car could not back up either, a last
        leg before it is stuck: one clear of the gate's cushions shrunk to what is already
        inside them (the noise margin and the cushions given up to what is there, nothing
        brought closer, as the gate lets a car at rest go). A leg backwards may end with a
        wall inside the window's margin (its own box is the gate's, relaxed), and from there
        no leg of the window's box begins."""
        self._leg_box = self._window.box
        steering = self._forward_leg(points)
        if steering is None and not backed:
            self._leg_box = relaxed_box(points.x, points.y, self._car, self._box,
                                        self._tolerance_m)
            steering = self._forward_leg(points)
        if steering is not None:
            self.phase, self._steering, self._start_m = Phase.TURN, steering, odometry.forward_m
            self.reason = (f"turning {self._side_name} (attempt {self.attempts} of "
                           f"{self._cfg.attempts})")
            return DriveCommand(self._cfg.creep_speed_mps, steering)
        if not backed:
            return self._give_up("blocked ahead and behind")
        return self._back(points, odometry, around)

    def _forward_leg(self, points: ScanPoints) -> float | None:
        """The forward leg's arc (`_leg_arc`) with `_leg_box` kept clear; None: no room."""
        clear = arc_clearance_m(points.x, points.y, self._leg_box, self._arcs,
                                self._cfg.reverse_distance_m)
        return self._leg_arc(clear, self._side, reverse=False)

    def _leg_arc(self, clear: np.ndarray, side: float, reverse: bool) -> float | None:
        """Of the arcs with room for a leg (`clear`, per candidate arc), the one that turns the
        most toward `side` (+1 left, -1 right), a longer leg counting for as much as a tighter
        turn; None when none has room."""
        room = clear - self._leg_stop_m(reverse)
        ok = room >= _MIN_LEG_M
        if not ok.any():
            return None
        span = max(self._hi - self._lo, 1e-9)
        score = side * self._arcs / span + np.minimum(room, self._cfg.reverse_distance_m) \
            / self._cfg.reverse_distance_m
        return float(self._arcs[int(np.argmax(np.where(ok, score, -np.inf)))])

    def _stuck(self, wish: DriveCommand, points: ScanPoints, time_s: float) -> DriveCommand | None:
        # The way has opened (what blocked it moved): the wish's arc clear, and clear for
        # wait_s. The attempts stay used until the car makes progress.
        if not self._wish_clear(wish, points):
            self._blocked_since_s = None
        elif self._blocked_since_s is None:
            self._blocked_since_s = time_s
        elif time_s - self._blocked_since_s >= self._cfg.wait_s:
            return self._resume()
        return DriveCommand(0.0, 0.0, brake=True, reason=self.reason)

    def _resume(self) -> None:  # the follower drives again
        self.phase, self.reason, self._blocked_since_s = Phase.DRIVE, "", None

    def _give_up(self, why: str = "") -> DriveCommand:
        self.phase, self._blocked_since_s = Phase.STUCK, None
        why = why or f"{self._cfg.attempts} attempts without {self._cfg.progress_m:g} m of progress"
        self.reason = f"{StopReason.STUCK.value}: {why}"
        return DriveCommand(0.0, 0.0, brake=True, reason=self.reason)

    # --- the arcs ---------------------------------------------------------------------------

    @property
    def _side_name(self) -> str:
        return "left" if self._side > 0.0 else "right"

    def _leg_stop_m(self, reverse: bool) -> float:
        """A leg's stopping distance: the gate's cushions are the margin at a crawl."""
        speed = self._cfg.reverse_speed_mps if reverse else self._cfg.creep_speed_mps
        return self._window.stop_m(speed)

    def _wish_clear(self, wish: DriveCommand, points: ScanPoints) -> bool:
        """The wish's own arc clear as far as the window looks at the speed the follower is
        asked to drive (the window slows a wish it finds blocked: at that speed it would look
        hardly at all)."""
        if not (wish.speed_mps > 0.0 and not wish.brake):
            return False
        look = self._window.look_m(max(wish.speed_mps, self._cruise_mps))
        steering = min(max(wish.steering_rad, self._lo), self._hi)
        return self._forward_clearance(points, steering, look) >= look

    def _forward_clearance(self, points: ScanPoints, steering: float, limit_m: float,
                           box: Footprint | None = None) -> float:
        box = self._window.box if box is None else box
        return float(arc_clearance_m(points.x, points.y, box, np.array([steering]),
                                     max(limit_m, 1e-3))[0])

    def _creep_arc(self, wish: DriveCommand, points: ScanPoints,
                   distance_m: float) -> float | None:
        """The arc nearest the wish clear at creep speed for `distance_m` more (None: none)."""
        need = distance_m + self._leg_stop_m(reverse=False)
        wished = min(max(wish.steering_rad, self._lo), self._hi)
        arcs = np.append(self._arcs, wished)
        clear = arc_clearance_m(points.x, points.y, self._window.box, arcs, need)
        ok = clear >= need
        if not ok.any():
            return None
        return float(arcs[int(np.argmin(np.where(ok, np.abs(arcs - wished), np.inf)))])

    def _back_clearances(self, points: ScanPoints, around: Surroundings, limit_m: float,
                         arcs: np.ndarray | None = None) -> np.ndarray:
        """How far the car can back up along each arc (default: every candidate), by the
        scan and the remembered points, up to `limit_m`. Backing away from something inside
        the cushions is allowed as long as nothing gets closer (the cushions shrink to it, as
        the gate's do); forward legs keep the window's full box, so a turn never works the
        car into a wedge."""
        x, y = points.x, points.y
        bx, by = around.behind()
        if bx.size:
            x, y = np.concatenate((x, bx)), np.concatenate((y, by))
        box = relaxed_box(x, y, self._car, self._box, self._tolerance_m)
        arcs = self._arcs if arcs is None else arcs
        clear = arc_clearance_m(reversed_points(x, box.rear_axle_m), y, reversed_box(box),
                                arcs, max(limit_m, 1e-3))
        return np.minimum(clear, self._known_back_m(around, arcs, clear))

    def _known_back_m(self, around: Surroundings, arcs: np.ndarray,
                      limits_m: np.ndarray) -> np.ndarray:
        """How far the car can back up along each arc with its rear (the bare car's rear
        corners and middle: the cushions are for what is seen) on known ground all the way, up
        to each arc's limit: unknown ground behind the car is as good as blocked. One question
        to the memory for all the arcs' rear points."""
        limits = np.asarray(limits_m, dtype=np.float64)
        steps = np.arange(_KNOWN_STEP_M, float(limits.max(initial=0.0)) + 1e-9, _KNOWN_STEP_M)
        if steps.size == 0:
            return limits
        box = self._car
        poses = np.array([[pose_after_arc(box, float(a), -d) for d in steps]
                          for a in arcs])  # (arcs, steps, 3)
        c, s = np.cos(poses[..., 2:3]), np.sin(poses[..., 2:3])
        rear = np.array([[-box.rear_m, -box.rear_m, -box.rear_m],
                         [-box.half_width_m, 0.0, box.half_width_m]])
        xs = poses[..., 0:1] + c * rear[0] - s * rear[1]
        ys = poses[..., 1:2] + s * rear[0] + c * rear[1]
        known = around.known_free(xs.ravel(), ys.ravel()).reshape(xs.shape).all(axis=2)
        unknown = ~known & (steps[None, :] <= limits[:, None] + 1e-9)
        first = np.argmax(unknown, axis=1)
        before = np.where(first > 0, steps[np.maximum(first - 1, 0)], 0.0)
        return np.where(unknown.any(axis=1), before, limits)
