"""The safety gate: the only producer of the DriveCommand that may move the car.

Owns the seed's safety controller (report §2.2) and our repairs, each switched by config:
- the stopping distance: the seed's fit (0.33 s x v up to 1.5 m/s, 0.85 m above) or physics
  (reaction time x v + v^2 / (2 a_brake), the reaction time being one scan period, the
  processing and the actuation delay);
- the speed in it: the desired command's (the seed's "last drive command"), the larger of that
  and the speed the VESC measures (stale or missing telemetry: also the last forward speed the
  gate let through, even across stops, so the car is never assumed slower than it may be), or
  the speed the car can reach before the brake acts (fresh telemetry: the measured speed plus
  `max_accel_mps2` over the telemetry's age and the reaction time, capped by what it was told;
  otherwise, and for a held car's release, as the larger-of rule);
- the test: the seed's three cones (front +-15 deg, sides 20-40 deg, each the median of its
  lowest 25 % of ranges, stop when nearest - stopping <= 0.25 m in front or 0.18 m at the sides,
  a side stop only while the front is under 0.8 m), or the car's footprint (with its cushions,
  the side one never wider than a fraction of the gap to the followed wall) swept along the
  commanded arc over the stopping distance, against every usable point;
- the footprint's stopping path (`straight_escape`): the commanded steering held until the car
  is at rest, or only over the reaction distance (and the servo's time to straighten) with the
  braking run straight ahead, whichever is clear; a stop then brakes along the path the last
  command let through was judged on, so steering noise toward a wall at speed is not a stop;
- the cushions with something already inside them (`cushion_no_closer`): fixed, so that any
  path hits it, or relaxed so the car may move where it gets no closer (at rest: nothing
  closer than the deepest point; moving: no point deeper, none newly in); the bare car always
  stays clear;
- a lone point (`confirm_lone_point`): a moving car not held is stopped by a single point
  beside it (between its bumpers) in its swept cushions that neither neighbouring beam's point
  joins there (a range-noise spike off a wall beside it) only when one of the next
  `LONE_POINT_SCANS` scans finds something in the way too; a point ahead, or one the bare car
  would meet within the stopping distance and one more scan's travel, stops it at once, so
  waiting a scan still stops it short;
- the latch: once stopped, held until the test, with `release_margin_m` more clearance (for
  the footprint, that much more free path along the arc), has passed for `release_clear_s`;
- the beams without a range (`ScanPoints`' classes): a beam too near is an obstacle at the
  sensor's minimum range (`TOO_NEAR_RANGE_M`: inside the car, so the footprint stops for it on
  any path); a beam with no echo is no obstacle, and is either clear however far (`no_echo =
  "infinity"`, the seed's) or free only to the scan's detection range: its end there is where
  knowledge stops, and when that end lies in the region the gate would test, the speed is
  capped until the stopping region fits inside the detection range (`speed_for_stopping_m`);
- fail-safe inputs: too few beams that are not errors where the test looks, or a non-finite
  command, stop.

A backward command (the recovery's, or a person's by teleop) is judged too, with the footprint
method: the footprint swept backwards over the stopping distance, against the scan (the lidar
sees the rear sides) and the points remembered from recent scans (`behind`: the sector behind
the car, which no scan covers, was in front of it a moment ago); what is inside the cushions
already may be backed away from. What neither knows (something that moved in behind the car
since) it cannot see: backing up stays slow and short (`[recovery]`). The seed's cones look
forward only, and pass a backward command with its steering clipped, as the report's
controller did. A stop (speed 0) always passes. No I/O, no clock: the caller passes the time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.types import Telemetry
from racecar.config import Config, NoEcho, SafetyMethod, SpeedSource
from racecar.control.actuation import measured_speed_mps
from racecar.control.arcs import reversed_box, reversed_points
from racecar.control.command import DriveCommand, StopReason
from racecar.control.footprints import (
    car_footprint,
    cushion_depth,
    gate_footprint,
    relaxed_box,
    swept_path_mask,
)
from racecar.control.geometry import Footprint, ScanPoints, beams_of, median_of_lowest, swept_mask
from racecar.control.stopping import reaction_time_s, speed_for_stopping_m, stopping_distance_m

# The footprint test needs usable ranges over the forward half plane: the swept region of any
# steering angle the car can take lies in it (apart from the car's own rear, which the lidar
# cannot see anyway).
_FORWARD_HALF_ANGLE_RAD = 0.5 * math.pi
# Where a beam too near is taken to be: the least minimum range (DMIN) of the models the driver
# knows (UST-10LX and URG-04LX 20 mm, UTM-30LX 23 mm); nearer is the safer guess.
TOO_NEAR_RANGE_M = 0.02
# A lone point's stop is put off only if none was in this many scans before: any of the next
# ones that finds something in the way stops the car (one scan to confirm the point, and one
# more for a thing seen on every other scan only).
LONE_POINT_SCANS = 2


@dataclass(frozen=True, slots=True)
class GateVerdict:
    """What the gate saw and decided on one step, for logs.

    `reason` is NONE when the command passed. Cone distances are NaN for the footprint method,
    `path_hits` is 0 for the cones method. `steering_rad` and `swept_m` are the path tested:
    the commanded arc's steering and its length (the stopping distance, plus the release
    margin while latched); `speed_cap_mps` is the cap that kept the stopping region inside the
    detection range (inf: none); `lone_points` the points beside the car whose stop was put off
    for the next scans to confirm (`confirm_lone_point`).
    """

    reason: StopReason
    assumed_speed_mps: float
    stopping_distance_m: float
    latched: bool
    front_m: float = math.nan
    left_m: float = math.nan
    right_m: float = math.nan
    path_hits: int = 0
    steering_rad: float = 0.0
    swept_m: float = 0.0
    speed_cap_mps: float = math.inf
    lone_points: int = 0


class Gate:
    """Desired command in, gated command out. Keeps the latch and the last speed let through."""

    def __init__(self, config: Config, steering_range: tuple[float, float]) -> None:
        self._cfg = config.safety
        self._actuation = config.actuation
        self._telemetry_timeout_s = config.vesc.telemetry_timeout_s
        self._steer_lo, self._steer_hi = steering_range
        self._box = gate_footprint(config)
        self._car = car_footprint(config)
        self._side_cushion_m = self._box.half_width_m - self._car.half_width_m
        self._front_cushion_m = self._box.front_m - self._car.front_m
        self._reaction_s = reaction_time_s(self._cfg)
        # How far from the lidar the gate's box reaches before it moves (any corner).
        self._reach_m = math.hypot(max(self._box.front_m, self._box.rear_m),
                                   self._box.half_width_m)
        self._masks_angles: np.ndarray | None = None  # the angle array the masks are for
        self._cones: tuple[np.ndarray, np.ndarray, np.ndarray] = (np.empty(0, dtype=bool),) * 3
        self._region = np.empty(0, dtype=bool)
        self._region_sel: slice | np.ndarray = slice(0, 0)  # the same beams, to index by
        self._region_beams = 0
        self._latched_reason: StopReason | None = None
        self._clear_since_s: float | None = None
        # The last forward speed let through. A stop does not clear it: without fresh
        # telemetry nothing says how much of that speed the car has shed.
        self._last_speed_mps = 0.0
        # Straight escape: the steering of the braking path the last command let through was
        # judged on (None: nothing judged yet); a stop brakes with it. `_escape_rad` is this
        # step's test's own.
        self._brake_steering_rad: float | None = None
        self._escape_rad = 0.0
        # Cushion no closer: whether a forward command has been let through since the car was
        # last told to stop or back up (`_moving`), and whether the last one passed only with
        # the cushions relaxed while at rest, the car then leaving what was inside them
        # (`_leaving`, until a step finds nothing within `rest_noise_m` of them). `_relaxed`
        # is this step's.
        self._moving = False
        self._leaving = False
        self._rest_box: Footprint | None = None  # the relaxed box the car started from
        self._relaxed = False
        # Forward tests since a lone point's stop was last put off (`_unconfirmed`), and how
        # many points this step's test put off.
        self._since_lone = LONE_POINT_SCANS + 1
        self._put_off = 0
        self.last = GateVerdict(StopReason.NONE, 0.0, 0.0, False)

    @property
    def holding(self) -> bool:
        """True when the last command was a stop of the gate's own (latched or not)."""
        return self.last.reason is not StopReason.NONE

    def _refresh_masks(self, points: ScanPoints) -> None:
        """The beams each test looks at, by angle (rebuilt only for a new angle array)."""
        if points.angles is self._masks_angles:
            return
        cfg = self._cfg
        angles = points.angles
        if cfg.method is SafetyMethod.CONES:
            half_front = 0.5 * math.radians(cfg.front_cone_deg)
            inner = math.radians(cfg.side_cone_inner_deg)
            outer = math.radians(cfg.side_cone_outer_deg)
            self._cones = (np.abs(angles) <= half_front,
                           (angles >= inner) & (angles <= outer),
                           (angles >= -outer) & (angles <= -inner))
            self._region = self._cones[0] | self._cones[1] | self._cones[2]
        else:
            self._region = np.abs(angles) <= _FORWARD_HALF_ANGLE_RAD
        self._region_beams = int(np.count_nonzero(self._region))
        self._region_sel = beams_of(self._region)
        self._masks_angles = points.angles

    def _assumed_speed(self, desired_mps: float, telemetry: Telemetry | None,
                       now_s: float) -> float:
        """The speed the stopping distance is computed for (>= 0)."""
        commanded = max(desired_mps, 0.0)
        source = self._cfg.speed_source
        if source is SpeedSource.COMMAND:
            return commanded
        if telemetry is None:
            return max(commanded, self._last_speed_mps)
        measured = abs(measured_speed_mps(telemetry, self._actuation))
        age_s = now_s - telemetry.host_time_s
        # A held car is judged for the speed it is told to resume, not the little it could
        # gain before the next scan: otherwise every release would creep it closer.
        if (0.0 <= age_s <= self._telemetry_timeout_s and source is SpeedSource.REACHABLE
                and not self._latched):
            # Until the brake acts the car runs on the last command let through or this one,
            # gaining at most max_accel_mps2 from the speed measured age_s ago.
            told = max(commanded, self._last_speed_mps)
            gained = measured + self._cfg.max_accel_mps2 * (age_s + self._reaction_s)
            return max(measured, min(told, gained))
        if age_s <= self._telemetry_timeout_s:
            return max(commanded, measured)
        # Stale: the car may still be as fast as anything it was last told or seen to be.
        return max(commanded, self._last_speed_mps, measured)

    def _footprint_hits(self, points: ScanPoints, steering_rad: float, speed_mps: float,
                        stop_m: float, extra_m: float) -> int:
        """Points in the way of every stopping path the gate may take (0: one is clear).

        The hysteresis is more free path, not a wider car: a wider box would never release
        beside a wall followed closer than the margin allows. First the commanded arc over the
        whole stopping distance with the full cushions: the common, cheap case, clear. Else,
        with `cushion_no_closer` and something already inside the cushions, the cushions are
        relaxed (`_relaxed_hits`) and the arc tested again. Else, with `straight_escape`, the
        commanded arc over the reaction distance (lengthened by the servo's time to straighten)
        and the rest of the stopping distance straight ahead. Sets `_escape_rad`, the steering
        of the braking path found clear, and `_relaxed`, whether it was found so only with the
        cushions relaxed.
        """
        cfg = self._cfg
        x, y = self._obstacle_points(points)
        self._escape_rad, self._relaxed = steering_rad, False
        arc = (steering_rad, stop_m + extra_m, None)
        swept = self._swept(x, y, self._box, arc)
        hits = int(np.count_nonzero(swept))
        self._since_lone = min(self._since_lone + 1, LONE_POINT_SCANS + 1)
        if hits and cfg.confirm_lone_point and self._since_lone > LONE_POINT_SCANS and not (
                self._at_rest or self._leaving):
            lone = self._unconfirmed(x, y, swept, steering_rad, speed_mps)
            if lone.any():
                # Put off: this test goes on without them; the next ones stop for anything.
                self._since_lone = 0
                x, y = np.where(lone, np.nan, x), np.where(lone, np.nan, y)
                self._put_off = int(np.count_nonzero(lone))
                hits -= self._put_off
        if not hits:
            return 0
        depth, box = None, None
        if cfg.cushion_no_closer:
            depth = cushion_depth(x, y, self._car, self._side_cushion_m, self._front_cushion_m)
            front_deepest = float(np.nanmin(depth))
            if not (self._moving or self._latched):
                # One noisy point must not hold a car starting from rest: at the sides each
                # point counts the range noise nearer (the wall it belongs to may be that
                # deep). Never for a car the gate holds: its release stays as strict, or each
                # stop and release would let it the noise closer.
                depth = self._noise_depth(x, y)
            if not (np.nanmin(depth) < 1.0 or (self._leaving and self._rest_box is not None)):
                depth = None  # nothing inside the cushions: nothing to relax
            else:
                self._relaxed = True
                box = self._rest_box_for(depth, front_deepest)
                hits = self._relaxed_hits(x, y, depth, arc, box)
                if hits and box is not None and not self._at_rest:
                    # Leaving: the box it started with ends at one scan's deepest point, and a
                    # later scan's noise may reach deeper, the car turning away all the while.
                    # A moving car's own rule then decides: no point goes deeper into the
                    # cushions, none enters them.
                    hits = self._relaxed_hits(x, y, depth, arc, None)
                if not hits:
                    return 0
        if cfg.straight_escape and steering_rad != 0.0:
            escape = self._escape_path(steering_rad, speed_mps, stop_m, extra_m)
            if depth is None:
                blocked = int(np.count_nonzero(self._swept(x, y, self._box, escape)))
            else:
                blocked = self._relaxed_hits(x, y, depth, escape, box)
            if not blocked:
                self._escape_rad = 0.0
                return 0
        return hits

    def _unconfirmed(self, x: np.ndarray, y: np.ndarray, swept: np.ndarray,
                     steering_rad: float, speed_mps: float) -> np.ndarray:
        """The points of `swept` (those in the way) beside the car that neither neighbouring
        beam's point joins in it and that the bare car would not meet over one more scan's
        travel and the stopping distance from the speed it may then have, along the commanded
        arc or the straight escape: the ones whose stop may wait for the next scan."""
        joined = np.zeros_like(swept)
        joined[1:] |= swept[:-1]
        joined[:-1] |= swept[1:]
        # Beside the car only (between its bumpers): what lies ahead is what it drives into,
        # stopped for the scan it is first seen (Tables II and III measure that stop).
        car = self._car
        lone = swept & ~joined & (x >= -car.rear_m) & (x <= car.front_m)
        if not lone.any():
            return lone
        cfg = self._cfg
        travel_m = speed_mps * cfg.scan_period_s
        faster = speed_mps + cfg.max_accel_mps2 * cfg.scan_period_s
        stop_m = stopping_distance_m(faster, cfg)
        which = lone.nonzero()[0]
        lx, ly = x[which], y[which]
        met = self._swept(lx, ly, car, (steering_rad, travel_m + stop_m, None))
        if cfg.straight_escape and steering_rad != 0.0:
            steer, reaction_m, braking_m = self._escape_path(steering_rad, faster, stop_m, 0.0)
            met |= self._swept(lx, ly, car, (steer, travel_m + reaction_m, braking_m))
        lone[which[met]] = False
        return lone

    def _noise_depth(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Each point's depth in the cushions, those at the sides counted `rest_noise_m`
        nearer (`cushion_depth`)."""
        near_y = np.maximum(np.abs(y) - self._cfg.rest_noise_m, 0.0)
        return cushion_depth(x, near_y, self._car, self._side_cushion_m, self._front_cushion_m)

    def _near_cushions(self, points: ScanPoints) -> bool:
        """Whether a point lies inside the cushions, the side ones counted `rest_noise_m`
        nearer."""
        depth = self._noise_depth(*self._obstacle_points(points))
        return bool(np.nanmin(depth, initial=np.inf) < 1.0)

    def _escape_path(self, steering_rad: float, speed_mps: float, stop_m: float,
                     extra_m: float) -> tuple[float, float, float]:
        """The straight escape: the commanded arc over the reaction distance (and the servo's
        time to straighten), then the rest of the stopping distance straight ahead."""
        reaction_m = min(stop_m, speed_mps * (
            self._reaction_s + abs(steering_rad) / self._cfg.steering_rate_radps))
        braking_m = max(stop_m - speed_mps * self._reaction_s, 0.0) + extra_m
        return (steering_rad, reaction_m, braking_m)

    def _obstacle_points(self, points: ScanPoints) -> tuple[np.ndarray, np.ndarray]:
        """The points the footprint must not touch: every usable one, and each beam too near
        where the gate looks, placed at TOO_NEAR_RANGE_M (NaN elsewhere)."""
        if not points.too_near[self._region_sel].any():
            return points.x, points.y
        near = points.too_near & self._region
        return (np.where(near, TOO_NEAR_RANGE_M * points.cos, points.x),
                np.where(near, TOO_NEAR_RANGE_M * points.sin, points.y))

    def _detection_cap(self, points: ScanPoints, steering_rad: float,
                       speed_mps: float) -> float:
        """The highest speed whose stopping region stays inside what the beams with no echo
        prove free (inf: no cap needed).

        Such a beam proves the space free to the scan's detection range D and says nothing
        beyond it: its point at D is where knowledge ends. Only when one of those ends lies in
        the region the gate would test at `speed_mps` (the commanded arc, or the straight
        escape) is the speed capped, to the speed whose stopping distance s keeps the whole
        swept box within D of the lidar: every point of the box starts within `_reach_m` and
        moves along its circle by at most k s (k the box's farthest radius from the turning
        centre times the curvature, at least 1), so `_reach_m` + k s <= D.
        """
        cfg = self._cfg
        if cfg.no_echo is NoEcho.INFINITY or cfg.method is not SafetyMethod.FOOTPRINT:
            return math.inf
        stop_m = stopping_distance_m(speed_mps, cfg)
        box = self._box
        curvature = abs(box.curvature(steering_rad))
        far_m = math.hypot(box.rear_axle_m + box.front_m,
                           (1.0 / curvature if curvature else 0.0) + box.half_width_m)
        k = max(1.0, far_m * curvature)
        d = points.detection_range_m
        if self._reach_m + k * stop_m <= d:
            return math.inf  # the whole region lies within the detection range
        ends = (points.no_echo & self._region).nonzero()[0]
        if ends.size == 0:
            return math.inf
        ex, ey = d * points.cos[ends], d * points.sin[ends]
        hit = self._swept(ex, ey, box, (steering_rad, stop_m, None)).any()
        if not hit and cfg.straight_escape and steering_rad != 0.0:
            escape = self._escape_path(steering_rad, speed_mps, stop_m, 0.0)
            hit = self._swept(ex, ey, box, escape).any()
        if not hit:
            return math.inf
        return speed_for_stopping_m((d - self._reach_m) / k, cfg)

    @staticmethod
    def _swept(x: np.ndarray, y: np.ndarray, box: Footprint,
               path: tuple[float, float, float | None]) -> np.ndarray:
        """The points `box` touches along `path`: (steering, distance, None), one arc; or
        (steering, reaction distance, braking distance), that arc and then straight ahead."""
        return swept_path_mask(x, y, box, *path)

    def _shrunk(self, side_depth: float, front_depth: float) -> Footprint:
        """The car with its cushions shrunk to end the tolerance short of these depths."""
        tol = self._cfg.cushion_tolerance_m
        side, front = self._side_cushion_m, self._front_cushion_m
        return self._car.expanded(min(side, max(side_depth * side - tol, 0.0)),
                                  min(front, max(front_depth * front - tol, 0.0)))

    def _rest_box_for(self, depth: np.ndarray, front_deepest: float) -> Footprint | None:
        """The one box the cushions relax to, or None for a moving car (point by point).

        A car at rest (held, or not let forward since it was last told to stop): the cushions
        shrink to the deepest point (`depth`: for a car not held, each point counted
        `rest_noise_m` nearer at the sides, so one noisy point does not hold it), the front one
        to the deepest as measured (`front_deepest`: the noise allowance is for a wall beside
        the car, never for what is ahead of it), so it may move where nothing gets closer
        than that point already is. Leaving the wall it started beside, the box stays the one
        it started with, so scan by scan the noise does not let it closer; where a later
        scan's noise reaches into that box, the moving car's rule decides (`_footprint_hits`).
        """
        if self._at_rest:
            self._rest_box = self._shrunk(float(np.nanmin(depth)), min(front_deepest, 1.0))
            return self._rest_box
        if self._leaving:
            if self._rest_box is not None:
                return self._rest_box
            deepest = float(np.nanmin(depth))
            return self._shrunk(deepest, deepest)
        return None

    def _relaxed_hits(self, x: np.ndarray, y: np.ndarray, depth: np.ndarray,
                      path: tuple[float, float, float | None], box: Footprint | None) -> int:
        """Hits along `path` with the cushions relaxed for what is already inside them: with
        `box` (`_rest_box_for`), against it; without (a moving car), each point already inside
        the cushions against cushions shrunk to its own depth (in steps of the tolerance),
        every other point against the full ones: no point goes deeper into them, none enters
        them."""
        if box is not None:
            return int(np.count_nonzero(self._swept(x, y, box, path)))
        inside = depth < 1.0  # NaN: False
        outside = ~inside
        hits = int(np.count_nonzero(self._swept(x[outside], y[outside], self._box, path)))
        step = self._cfg.cushion_tolerance_m / max(self._side_cushion_m, self._front_cushion_m,
                                                   1e-9)
        d_in = np.maximum(depth[inside], 0.0)
        x_in, y_in = x[inside], y[inside]
        bins = np.floor(d_in / step)
        for b in np.unique(bins):
            same = bins == b
            d = float(d_in[same].min())
            hits += int(np.count_nonzero(self._swept(x_in[same], y_in[same],
                                                     self._shrunk(d, d), path)))
        return hits

    def _test(self, points: ScanPoints, steering_rad: float, speed_mps: float, stop_m: float,
              extra_m: float) -> tuple[StopReason, float, float, float, int]:
        """The configured test, asking `extra_m` more clearance (the latch's hysteresis).

        Returns the reason to stop (NONE: clear), the three cone distances (NaN unless
        cones) and the number of points in the swept footprint (0 unless footprint).
        """
        cfg = self._cfg
        nan = math.nan
        # Only errors say nothing: no echo is free space, too near an obstacle.
        seen = self._region_beams - int(np.count_nonzero(points.error[self._region_sel]))
        if seen == 0 or seen < cfg.min_valid_fraction * self._region_beams:
            return StopReason.NO_DATA, nan, nan, nan, 0
        if cfg.method is SafetyMethod.FOOTPRINT:
            hits = self._footprint_hits(points, steering_rad, speed_mps, stop_m, extra_m)
            return (StopReason.PATH if hits else StopReason.NONE), nan, nan, nan, hits
        # Each beam that is not an error is a range in the cones: no echo infinitely far (the
        # seed's "inf" for no return) or at the detection range, too near at the minimum range.
        # A side cone of errors alone sees nothing near; the front cone must see something: it
        # is what justifies moving at all.
        no_echo_m = (math.inf if cfg.no_echo is NoEcho.INFINITY
                     else points.detection_range_m)
        ranges = np.where(points.no_echo, no_echo_m,
                          np.where(points.too_near, TOO_NEAR_RANGE_M, points.r))
        known = ~points.error
        cones = (ranges[cone & known] for cone in self._cones)
        front, left, right = (median_of_lowest(r, cfg.cone_lowest_fraction) if r.size
                              else math.inf for r in cones)
        if not (self._cones[0] & known).any():
            return StopReason.NO_DATA, nan, nan, nan, 0
        reason = StopReason.NONE
        if front - stop_m <= cfg.front_min_distance_m + extra_m:
            reason = StopReason.FRONT
        elif front < cfg.side_stop_front_below_m + extra_m:
            if left - stop_m <= cfg.side_min_distance_m + extra_m:
                reason = StopReason.SIDE_LEFT
            elif right - stop_m <= cfg.side_min_distance_m + extra_m:
                reason = StopReason.SIDE_RIGHT
        return reason, front, left, right, 0

    def _latch(self, reason: StopReason, now_s: float) -> StopReason:
        """Apply the latch to a test's outcome: the reason to stop for, or NONE to go."""
        if not self._cfg.latch:
            return reason
        if self._latched_reason is None:
            if reason is not StopReason.NONE:
                self._latched_reason = reason
                self._clear_since_s = None
            return reason
        if reason is not StopReason.NONE:
            self._clear_since_s = None
            return self._latched_reason
        if self._clear_since_s is None:
            self._clear_since_s = now_s
        if now_s - self._clear_since_s < self._cfg.release_clear_s:
            return self._latched_reason
        self._latched_reason = None
        self._clear_since_s = None
        return StopReason.NONE

    def check(self, desired: DriveCommand, points: ScanPoints, telemetry: Telemetry | None,
              now_s: float, behind: tuple[np.ndarray, np.ndarray] | None = None) -> DriveCommand:
        """Gate one desired command against the scan `points` at time `now_s` (s, monotonic).

        `behind` is what the car remembers of the space around it from recent scans, in the
        lidar frame (`racecar.control.odometry.ScanMemory`): a backward command is judged on
        it and the scan together. Returns the command to send: the desired one with its
        steering clipped to the servo's range, or a braking stop whose `reason` says why.
        `last` holds the verdict.
        """
        if not (math.isfinite(desired.speed_mps) and math.isfinite(desired.steering_rad)):
            self.last = GateVerdict(StopReason.BAD_COMMAND, 0.0, 0.0, self._latched)
            return self._stop(0.0, StopReason.BAD_COMMAND)
        steering = min(max(desired.steering_rad, self._steer_lo), self._steer_hi)
        if desired.speed_mps <= 0.0:
            # Not forward: no clear time accrues toward a release.
            self._clear_since_s = None
            self._brake_steering_rad = None
            self._moving = self._leaving = False
            if desired.speed_mps < 0.0 and not desired.brake and self._judges_backward:
                return self._check_backward(desired, steering, points, behind, telemetry, now_s)
            self.last = GateVerdict(StopReason.NONE, 0.0, 0.0, self._latched)
            return DriveCommand(desired.speed_mps, steering, desired.brake, desired.reason)
        self._refresh_masks(points)
        cap = self._detection_cap(points, steering, desired.speed_mps)
        wanted = min(desired.speed_mps, cap)
        speed = self._assumed_speed(wanted, telemetry, now_s)
        stop_m = stopping_distance_m(speed, self._cfg)
        latched = self._latched
        extra_m = self._cfg.release_margin_m if latched else 0.0
        self._put_off = 0
        if wanted > 0.0:
            tested, front, left, right, hits = self._test(points, steering, speed, stop_m,
                                                          extra_m)
            reason = self._latch(tested, now_s)
        else:  # nothing proves even the shortest stop free: not an obstacle, so not latched
            reason, front, left, right, hits = StopReason.DETECTION_RANGE, *(math.nan,) * 3, 0
        self.last = GateVerdict(reason, speed, stop_m, self._latched, front, left, right, hits,
                                steering, stop_m + extra_m, cap, self._put_off)
        if reason is not StopReason.NONE:
            # A stop brakes along the path the last command let through was judged on.
            brake = self._brake_steering_rad if self._escapes else None
            return self._stop(steering if brake is None else brake, reason)
        self._last_speed_mps = wanted
        self._brake_steering_rad = self._escape_rad
        # At rest (or leaving), a pass that needed the cushions relaxed starts the car leaving;
        # it has left once nothing is within the range noise of the cushions (as it started:
        # one scan whose noise put the wall just outside them must not end it).
        relaxed = self._relaxed or (self._leaving and self._near_cushions(points))
        self._leaving = relaxed and (self._leaving or not self._moving or latched)
        self._moving = True
        if wanted < desired.speed_mps:
            return DriveCommand(wanted, steering, reason=StopReason.DETECTION_RANGE)
        return DriveCommand(desired.speed_mps, steering)

    def _check_backward(self, desired: DriveCommand, steering: float, points: ScanPoints,
                        behind: tuple[np.ndarray, np.ndarray] | None,
                        telemetry: Telemetry | None, now_s: float) -> DriveCommand:
        """A backward command: the footprint swept backwards along its arc over the stopping
        distance, against the scan's obstacle points and the remembered ones. With something
        already inside the cushions (backing away from a wall beside the car), the cushions
        shrink to the deepest point, as for a car at rest going forward: it may back away
        where nothing gets closer. Not latched: a backward stop holds only while it is seen;
        a backward command that passes releases a forward stop's latch."""
        speed = self._assumed_speed(-desired.speed_mps, telemetry, now_s)
        stop_m = stopping_distance_m(speed, self._cfg)
        x, y = self._obstacle_points(points)
        if behind is not None and behind[0].size:
            x, y = np.concatenate((x, behind[0])), np.concatenate((y, behind[1]))
        box = self._box
        if self._cfg.cushion_no_closer:
            box = relaxed_box(x, y, self._car, box, self._cfg.cushion_tolerance_m)
        hits = int(np.count_nonzero(swept_mask(reversed_points(x, box.rear_axle_m), y,
                                               reversed_box(box), steering, stop_m)))
        reason = StopReason.REAR if hits else StopReason.NONE
        self.last = GateVerdict(reason, speed, stop_m, self._latched, path_hits=hits,
                                steering_rad=steering, swept_m=stop_m)
        if hits:
            return self._stop(steering, reason)
        # Backing away from what stopped the car ends that stop's latch: the next forward
        # command is judged afresh where the car then is, not held for the release's margin.
        self._latched_reason = None
        return DriveCommand(desired.speed_mps, steering)

    @property
    def _at_rest(self) -> bool:
        """Held, or not let forward since it was last told to stop."""
        return self._latched or not self._moving

    @property
    def _judges_backward(self) -> bool:
        """The footprint judges backward commands; the seed's cones look forward only."""
        return self._cfg.method is SafetyMethod.FOOTPRINT

    @property
    def _escapes(self) -> bool:
        return self._cfg.straight_escape and self._cfg.method is SafetyMethod.FOOTPRINT

    @property
    def _latched(self) -> bool:
        return self._latched_reason is not None

    @staticmethod
    def _stop(steering_rad: float, reason: StopReason) -> DriveCommand:
        return DriveCommand(0.0, steering_rad, brake=True, reason=reason)
