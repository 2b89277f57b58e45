"""The wall follower: slice the scan by angle, fit the wall, steer on it (PID or state law).

Owns the seed's algorithm (report §2.1) and our repairs to it, each switched by config:
- slicing: the field of view split by ANGLE into three equal parts (right, front, left; never by
  index, so 240 and 270 degree sensors slice alike); the side away from the wall discarded; a
  corner when the median range of the front third within `corner_cone_deg` of the heading (a
  wall coming into view ahead; 180 = the whole third, the seed's) is under `corner_factor` x
  the desired distance, and (`corner_gap_m`) the outline from beside the car to that cone is
  unbroken (else the wall ahead is a bend's or a hairpin's far wall, not the followed one
  turning across the path); the whole front third joined to the side only at a corner; the
  closest `keep_fraction` of the chosen points kept (rounded up);
- the fit: a least-squares line (`ols`, the seed's y-on-x, or `tls`, perpendicular distances),
  giving the distance from the lidar to the wall and the wall's angle;
- the steering law (`[steering] law`): the PID (`Pid`) on the error of that distance, or of the
  distance predicted `lookahead_m` ahead, or the state law (`racecar.control.steering_law`) on the
  distance and the wall's angle, giving the steering angle: left positive, so following a left
  wall too far from it steers left;
- the turn limit: steering toward either side capped so that the car's inner side, on its
  turning circle, keeps `turn_clearance_m` beyond the gate's side cushion from every point
  beside the car (a convex corner, a wall followed closely), so the follower never asks for
  an arc the gate must refuse;
- the speed: constant, or adapted to the turn and the free distance ahead (the followed wall
  is not in the way while the state law can still turn out onto the line before it); with the
  dynamic window on, both limits are the window's, on the arc it hands on (the free distance
  straight ahead says little of a car that is turning: in a hairpin the outer wall is always
  just ahead, and the car crawled round at the speed floor on an arc clear for a metre);
- a lost wall (no fit: the wall ended, the room opened out): the heading held at
  `lost_wall_speed_mps` for `lost_wall_m`, looking for the wall again, then a stop whose reason
  says how far it searched (0 m: the seed's stop at once). Only beams with a range are wall
  points; a beam with no echo is nothing there.

It produces the *desired* command only. The gate (`racecar.control.gate`) decides what reaches the
motor. No I/O, no clock: time comes in as the scan's timestamp.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from racecar.config import Config, FollowSide, SteeringLaw
from racecar.control.command import DriveCommand, StopReason
from racecar.control.footprints import gate_footprint
from racecar.control.geometry import ScanPoints, beams_of, median
from racecar.control.pid import Pid
from racecar.control.steering_law import StateLaw
from racecar.control.wall_fit import WallEstimate, fit_line, wall_angle


def _turning_radius_m(wheelbase_m: float, steering_rad: float) -> float:
    """The rear axle's turning radius at `steering_rad` (infinite unless it turns that way)."""
    return wheelbase_m / math.tan(steering_rad) if steering_rad > 0.0 else math.inf


def no_wall_reason(searched_m: float) -> str:
    """The stop's reason once the search for a lost wall is over, with the distance searched."""
    return f"{StopReason.NO_WALL.value}: searched {searched_m:.2f} m"


class FollowMode(enum.Enum):
    FOLLOW = "follow"  # a wall is fitted and the car may move
    LOST = "lost"  # no usable fit: searching straight ahead, then a stop
    HELD = "held"  # the gate held the car last step


class WallFollower:
    """Scan points in, desired DriveCommand out; keeps the PID and the slicing masks.

    `steering_range` is (lowest, highest) achievable steering in rad; `last` is the latest
    wall estimate (None when the fit failed), `mode` the latest `FollowMode`.
    """

    def __init__(self, config: Config, steering_range: tuple[float, float]) -> None:
        self._drive = config.drive
        self._wall = config.wall_follow
        self._speed = config.speed
        self._pid_cfg = config.pid
        self._steering = config.steering
        self._side = 1.0 if config.drive.side is FollowSide.LEFT else -1.0
        lo, hi = steering_range
        # The law's output u is "toward the wall" positive; steering = side x u.
        toward = (lo, hi) if self._side > 0 else (-hi, -lo)
        self._pid = Pid(config.pid, *toward)
        # The gate's box, side cushion included: the speed and turn limits keep out of it.
        self._corridor_m = gate_footprint(config).half_width_m
        self._law = (StateLaw(config.steering, toward, config.car.wheelbase_m,
                              config.car.rear_axle_m, config.pid.max_dt_s, config.car.front_m,
                              self._corridor_m)
                     if config.steering.law is SteeringLaw.STATE else None)
        # With the window on, the turn's and the free way's limits are the window's, on the
        # arc the car will take.
        self._window_speeds = config.window.enabled
        self._front_m = config.car.front_m
        self._rear_m = config.car.rear_m
        self._rear_axle_m = config.car.rear_axle_m
        self._wheelbase_m = config.car.wheelbase_m
        self._turn_width_m = self._corridor_m + config.wall_follow.turn_clearance_m
        self._beside_mid_m = 0.5 * (self._front_m - self._rear_m)
        self._beside_half_m = 0.5 * (self._front_m + self._rear_m)
        # Points farther to the side than the tightest turning radius (either way) bound no turn.
        self._band_m = max(_turning_radius_m(self._wheelbase_m, -lo),
                           _turning_radius_m(self._wheelbase_m, hi))
        self._masks_angles: np.ndarray | None = None  # the angle array the masks are for
        self._side_mask = np.empty(0, dtype=bool)
        self._joined_mask = np.empty(0, dtype=bool)
        self._cone_mask = np.empty(0, dtype=bool)
        self._left_beams: slice | np.ndarray = slice(0, 0)
        self._right_beams: slice | np.ndarray = slice(0, 0)
        self._forward_mask = np.empty(0, dtype=bool)
        self._toward_cone: slice | np.ndarray = slice(0, 0)
        self.last: WallEstimate | None = None
        self.mode = FollowMode.LOST
        # The search for a lost wall: how far it has gone (None: a wall is fitted), and the
        # time and speed of the last command asked for, to integrate that distance.
        self.searched_m: float | None = None
        self._asked: tuple[float, float] | None = None

    def _refresh_masks(self, points: ScanPoints) -> None:
        """The beams each stage looks at, by angle (rebuilt only for a new angle array): the
        field of view split into three equal parts, the beams to either side for the turn limit
        and those ahead for the speed."""
        if points.angles is self._masks_angles:
            return
        lo, hi = points.field_of_view
        third = (hi - lo) / 3.0
        first, second = lo + third, lo + 2.0 * third
        angles = points.angles
        front = (angles >= first) & (angles <= second)
        self._side_mask = angles > second if self._side > 0 else angles < first
        self._joined_mask = self._side_mask | front
        # The corner test's cone: the front third's ranges within corner_cone_deg of the heading.
        cone = math.radians(self._wall.corner_cone_deg)
        self._cone_mask = front & (np.abs(angles) <= cone)
        # A range is positive, so a point lies on the side its beam's sine says (the turn limit
        # toward one side needs only that side's beams) and ahead when its cosine is positive.
        self._left_beams = beams_of(points.sin > 0.0)
        self._right_beams = beams_of(points.sin < 0.0)
        self._forward_mask = points.cos > 0.0
        # From beside the car, on the followed side, to the corner cone, in beam order.
        toward = self._side * angles
        self._toward_cone = beams_of((toward >= cone) & (toward <= 0.5 * math.pi))
        self._masks_angles = points.angles

    def estimate(self, points: ScanPoints) -> WallEstimate | None:
        """Slice and fit: the wall, or None when fewer than two points or a degenerate fit."""
        self._refresh_masks(points)
        usable = points.usable
        front = points.r[self._cone_mask & usable]
        near = self._wall.corner_factor * self._drive.desired_distance_m
        # The median is never below the nearest: with nothing nearer, no partition is needed.
        corner = (front.size > 0 and float(front.min()) < near and median(front) < near
                  and (self._wall.corner_gap_m <= 0.0 or self._unbroken_to_ahead(points)))
        chosen = ((self._joined_mask if corner else self._side_mask) & usable).nonzero()[0]
        keep = math.ceil(self._wall.keep_fraction * chosen.size)
        if keep < chosen.size:
            chosen = chosen[points.r[chosen].argpartition(keep - 1)[:keep]]
        line = fit_line(points.xy.take(chosen, axis=1), self._wall.fit)
        if line is None:
            return None
        nx, ny, d = line
        return WallEstimate(d, wall_angle(nx, ny), d + self._wall.lookahead_m * nx, corner,
                            int(chosen.size))

    def _unbroken_to_ahead(self, points: ScanPoints) -> bool:
        """Whether the scan's outline runs unbroken from beside the car, on the followed side,
        to the corner cone: no two neighbouring points `corner_gap_m` apart. Unbroken, the
        wall ahead is the followed wall turning across the path (an inside corner). Broken,
        the followed wall bends or ends toward its own side, and the wall ahead is another
        one (a bend's outer wall, the far side of a hairpin): fitting the two as one wall
        would read the bend as a corner the other way and steer away from the turn."""
        x, y = points.xy[:, self._toward_cone]
        seen = np.isfinite(x)
        x, y = x[seen], y[seen]
        if x.size < 2:
            return True
        return not bool((np.hypot(np.diff(x), np.diff(y)) > self._wall.corner_gap_m).any())

    def step(self, points: ScanPoints, time_s: float, held: bool,
             speed_mps: float | None = None) -> DriveCommand:
        """The desired command for one scan.

        Args:
            points: the scan's points, already updated.
            time_s: the scan's sensor timestamp (s).
            held: whether the gate held the car on the previous step (a mode change).
            speed_mps: the car's measured speed (m/s), None when unknown (the `state` law then
                schedules on the cruise speed).

        Returns:
            Speed and steering to ask the gate for; with no wall fitted, straight ahead at the
            search speed until `lost_wall_m` has been searched, then a braking stop whose
            reason is NO_WALL (with the distance searched, when there was a search).
        """
        wall = self.estimate(points)
        self.last = wall
        mode = FollowMode.HELD if held else FollowMode.FOLLOW if wall else FollowMode.LOST
        if mode is not self.mode and self._pid_cfg.reset_on_mode_change:
            self._pid.reset()
            if self._law is not None:
                self._law.reset()
        self.mode = mode
        cmd = (self._follow(points, wall, time_s, speed_mps) if wall
               else self._search(points, time_s, held))
        self._asked = (time_s, 0.0 if cmd.brake else cmd.speed_mps)
        return cmd

    def _search(self, points: ScanPoints, time_s: float, held: bool) -> DriveCommand:
        """No wall: hold the heading (steering zero) at the search speed, counting the distance
        from the speeds asked for (none while the gate held the car, nor across a gap the PID
        would not integrate over), until `lost_wall_m`; then stop."""
        cfg = self._wall
        if self.searched_m is None:
            self.searched_m = 0.0
        elif self._asked is not None and not held:
            dt = time_s - self._asked[0]
            if 0.0 < dt <= self._pid_cfg.max_dt_s:
                self.searched_m += self._asked[1] * dt
        if self.searched_m >= cfg.lost_wall_m:
            reason = (no_wall_reason(self.searched_m) if cfg.lost_wall_m > 0.0
                      else StopReason.NO_WALL)
            return DriveCommand(0.0, 0.0, brake=True, reason=reason)
        speed = min(cfg.lost_wall_speed_mps, self._adapted_speed(points, 0.0))
        return DriveCommand(speed, 0.0)

    def _follow(self, points: ScanPoints, wall: WallEstimate, time_s: float,
                speed_mps: float | None) -> DriveCommand:
        """The steering law on the fitted wall, the turn limit and the adapted speed."""
        self.searched_m = None
        desired = self._drive.desired_distance_m
        if self._law is None:
            measured = wall.ahead_m
            toward_wall = self._pid.update(measured - desired, measured, time_s)
            landing = None
        else:
            speed = self._drive.speed_mps if speed_mps is None else speed_mps
            away = self._side * wall.angle_rad
            # A second wall ahead (an inside corner): the line, fitted to both, says little of
            # it, the distance lookahead_m ahead does, and turns into the corner early.
            second = self._second_wall(points, wall, away)
            distance = wall.ahead_m if second else wall.distance_m
            toward_wall = self._law.update(distance, away, desired, speed, time_s)
            # The followed wall ahead is no obstacle to slow for while the law can still turn
            # out onto the line before it; the gate judges the path as ever.
            landing = (wall if not second and self._law.can_land(distance, away, desired)
                       else None)
        steering = self._side * toward_wall
        if self._wall.limit_turns and steering != 0.0:
            toward = math.copysign(1.0, steering)
            steering = toward * min(abs(steering), self._turn_limit(points, toward))
        return DriveCommand(self._adapted_speed(points, steering, landing), steering)

    def _second_wall(self, points: ScanPoints, wall: WallEstimate, away: float) -> bool:
        """At a corner, whether the wall ahead is a second wall (an inside corner): nearer than
        `second_wall_fraction` of where the fitted line reaches the heading. A car heading at
        the followed wall alone sees the line itself ahead."""
        if not wall.corner:
            return False
        front = points.r[self._cone_mask & points.usable]
        line_ahead = wall.distance_m / math.sin(-away) if away < 0.0 else math.inf
        return median(front) < self._steering.second_wall_fraction * line_ahead

    def _turn_limit(self, points: ScanPoints, toward: float) -> float:
        """The most steering (rad, >= 0) toward side `toward` (+1 left, -1 right) whose turn
        keeps the car's inner side clear of the points beside it.

        Turning left at radius R about the centre (-rear_axle, R), the car's nearest part to the
        centre is its left side at the rear axle, R - w away (w the half width with the gate's
        side cushion and `turn_clearance_m`). A point at (px, py) with py > w, nearer the centre
        than that, is never touched: (px + a)^2 + (R - py)^2 < (R - w)^2, i.e. the curvature
        1/R < 2 (py - w) / ((px + a)^2 + py^2 - w^2). Only the points beside the car (between
        its bumpers) bound the turn: those ahead are the gate's and the PID's to handle, and
        bounding by them would forbid any turn toward a wall. Nor do points farther to the side
        than the tightest turning radius (the larger of the two ways): the car reaches them, if
        at all, only after a quarter turn (and the bound, ~2/|py|, would forbid every tight turn
        in an open hall); out there the bound is already past the servo's limit whenever
        |px + a| < R - w, as for any car whose bumpers are within its turning radius.
        A point within w but outside the gate's strip forbids turning toward it at all (never
        forces a turn away: the bound is at least 0); one inside the strip is the gate's, which
        stops for it. Right turns mirror y.
        """
        self._refresh_masks(points)
        x, y = points.xy[:, self._left_beams if toward > 0.0 else self._right_beams]
        lateral = y if toward > 0.0 else -y
        # Between the bumpers (|x - mid| <= half the length) and in the band (NaN: never).
        near = ((np.abs(x - self._beside_mid_m) <= self._beside_half_m)
                & (lateral > self._corridor_m) & (lateral <= self._band_m)).nonzero()[0]
        if near.size == 0:
            return math.inf
        px = x[near] + self._rear_axle_m
        w = self._turn_width_m
        gap = np.maximum(lateral[near] - w, 0.0)
        # (px + a)^2 + py^2 - w^2 = (px + a)^2 + gap (gap + 2 w); the tiny term keeps a point
        # exactly at the rear axle and at w (0 / 0) a bound of 0.
        curvature = 2.0 * float((gap / (px * px + gap * (gap + 2.0 * w) + 1e-12)).min())
        return math.atan(self._wheelbase_m * curvature)

    def _adapted_speed(self, points: ScanPoints, steering_rad: float,
                       landing: WallEstimate | None = None) -> float:
        """drive.speed_mps, lowered for the turn's lateral acceleration and the free way ahead.

        `landing`, when given, is the followed wall the steering law will turn out onto the
        line before: its points (within `followed_wall_band_m` of the fitted line, or beyond
        it) are not in the way. Never below `min_speed_mps` (unless the cruise speed is):
        stopping is the gate's job.
        """
        cruise = self._drive.speed_mps
        cfg = self._speed
        if not cfg.adaptive or cruise <= 0.0 or self._window_speeds:
            return cruise
        limit = cruise
        curvature = abs(math.tan(steering_rad)) / self._wheelbase_m
        if curvature > 0.0:
            limit = min(limit, math.sqrt(cfg.max_lateral_accel_mps2 / curvature))
        self._refresh_masks(points)
        ahead = (np.abs(points.y) <= self._corridor_m) & self._forward_mask
        if landing is not None:
            # The wall's normal, from the lidar toward it, for the side it is on.
            nx = -self._side * math.sin(landing.angle_rad)
            ny = self._side * math.cos(landing.angle_rad)
            beyond = landing.distance_m - cfg.followed_wall_band_m
            ahead &= ~(points.x * nx + points.y * ny >= beyond)
        nearest = float(np.minimum.reduce(points.x, where=ahead, initial=math.inf))
        if nearest < math.inf:
            free = nearest - self._front_m - cfg.approach_standoff_m
            limit = min(limit, math.sqrt(2.0 * cfg.approach_decel_mps2 * max(free, 0.0)))
        return max(limit, min(cfg.min_speed_mps, cruise))
