"""The dynamic window: the follower's wish turned into an arc the car can drive, before the gate.

After Fox, Burgard and Thrun's dynamic window approach (1997): among the arcs the car can take
(its steering range, reached no faster than the servo slews), the one nearest the wish whose
swept footprint stays clear for a horizon longer than the stopping distance, at a speed that
the clearance along it and its curvature allow. The horizon is what makes a turn start in
time: an arc is admissible at speed v when the gate's own footprint (cushions included) can
drive along it for the stopping distance at v, plus `horizon_s` x v, plus `margin_m`, so the
car slows and turns before the gate would have to stop it.

Per step, while the wish's own arc is clear as far as the wished speed looks (the common case:
one swept footprint test, as cheap as the gate's), the wish passes, its steering slewed; a car
speeding up, whose arc is clear only as far as the speed it has looks, gets no more than the
arc's clearance allows. Otherwise every candidate arc (`arcs` across the steering range, and
the wish's) gets the distance it is clear for (`racecar.control.arcs`) and the speed that
distance and its curvature allow; of those keeping at least `keep_speed_fraction` of the
fastest one's speed, the one nearest the wish's steering wins. Nothing admissible even at a
crawl: a crawl (`[speed] min_speed_mps`) on it goes to the gate, which stops the car if need
be, and the recovery (`racecar.control.recovery`) takes it from there. Whatever the arc, the
speed keeps `[speed] max_lateral_accel_mps2` on it. Both speed limits are the window's, on the
arc the car will drive: the follower leaves its turn limit and its limit for the free way
straight ahead out of its wish when the window is on (in a hairpin the outer wall is straight
ahead all the way round, and the car had crawled round at the speed floor on an arc clear for a
metre).

It shapes the follower's wish only, never a teleop command or the straight runs of the seed's
safety tables (the pipeline does not call it for those). The steering it asks for never moves
faster than the servo slews (`[safety] steering_rate_radps`), so a change of the follower's
mode alone cannot jump the wheels. No I/O, no clock: time is the scan's.
"""

from __future__ import annotations

import math

import numpy as np

from racecar.config import Config, FollowSide, StoppingModel
from racecar.control.arcs import arc_clearance_m
from racecar.control.command import DriveCommand
from racecar.control.footprints import gate_footprint, swept_path_mask
from racecar.control.geometry import Footprint, ScanPoints, swept_mask
from racecar.control.stopping import reaction_time_s
from racecar.control.wall_fit import WallEstimate

# The longest gap between two steps over which the steering is slewed from the last one; after
# a longer one (a restart, lost scans) the servo has had time to get anywhere.
_MAX_SLEW_GAP_S = 0.2
# Three times the lidar's range noise (about 1 cm).
_NOISE_MARGIN_M = 0.03
# With no arc open as far as the window looks, the arcs this close to the clearest one's
# distance count as the way on (the width of one candidate step at the look distance, about).
_NEARLY_AS_CLEAR_M = 0.1
# A point this near the followed wall's fitted line is that wall's (its noise and its fit's).
_ON_WALL_M = 0.05


class Window:
    """`shape()` once per step on the follower's wish."""

    def __init__(self, config: Config, steering_range: tuple[float, float]) -> None:
        self._cfg = config.window
        self._safety = config.safety
        # The gate's box, a little wider: an arc the window takes must pass the gate by more
        # than the lidar's noise, or the gate's verdict on it flickers and its latch holds.
        self._box = gate_footprint(config).expanded(_NOISE_MARGIN_M)
        self._lo, self._hi = steering_range
        self._left = config.drive.side is FollowSide.LEFT
        self._arcs = np.linspace(self._lo, self._hi, self._cfg.arcs)
        self._wheelbase_m = config.car.wheelbase_m
        self._lateral_mps2 = config.speed.max_lateral_accel_mps2
        self._crawl_mps = config.speed.min_speed_mps
        self._reaction_s = reaction_time_s(config.safety)
        self._steering: float | None = None  # the steering last asked for
        self._time_s: float | None = None

    def look_m(self, speed_mps: float) -> float:
        """How far the wish's arc must be clear at `speed_mps` to pass as it is: `look_s` of
        travel, or the horizon if that is longer."""
        return max(self.horizon_m(speed_mps), self._cfg.look_s * max(speed_mps, 0.0))

    def stop_m(self, speed_mps: float) -> float:
        """The physical stopping distance from `speed_mps` (whatever the gate's model: the
        window plans with physics, and with the seed's time if that is longer)."""
        v = abs(speed_mps)
        stop_m = self._reaction_s * v + v * v / (2.0 * self._safety.brake_decel_mps2)
        if self._safety.stopping_model is StoppingModel.SEED:
            stop_m = max(stop_m, self._safety.seed_stop_time_s * v)
        return stop_m

    def horizon_m(self, speed_mps: float) -> float:
        """How far an arc must be clear for the car to take it at `speed_mps`: the stopping
        distance, then `horizon_s` at that speed, then `margin_m`."""
        v = max(speed_mps, 0.0)
        return self.stop_m(v) + self._cfg.horizon_s * v + self._cfg.margin_m

    def speeds_for(self, clearance_m: np.ndarray) -> np.ndarray:
        """The highest speeds whose horizon fits in each clearance (`horizon_m` inverted: 0
        where not even the margin fits)."""
        a = self._safety.brake_decel_mps2
        t = self._reaction_s + self._cfg.horizon_s
        if self._safety.stopping_model is StoppingModel.SEED:
            t = max(t, self._safety.seed_stop_time_s + self._cfg.horizon_s)
        room = np.maximum(np.asarray(clearance_m, dtype=np.float64) - self._cfg.margin_m, 0.0)
        speed: np.ndarray = a * (np.sqrt(t * t + 2.0 * room / a) - t)
        return speed

    def shape(self, wish: DriveCommand, points: ScanPoints, time_s: float,
              measured_mps: float | None = None,
              wall: WallEstimate | None = None) -> DriveCommand:
        """The command to ask the gate for in place of `wish` (see the module docstring):
        `measured_mps` the car's speed (None: unknown, the wish's is assumed), `wall` the wall
        the follower fitted (None: none)."""
        if wish.brake or not wish.speed_mps > 0.0 or not math.isfinite(wish.steering_rad):
            # A stop, or not forward: nothing to shape; the wheels stay where they are told.
            self._remember(wish.steering_rad, time_s)
            return wish
        wished = min(max(wish.steering_rad, self._lo), self._hi)
        # The window is around the speed the car has (DWA's dynamic window): from rest it
        # looks as far as the car will soon go, not as far as the wish's cruise.
        speed = wish.speed_mps if measured_mps is None else min(wish.speed_mps, measured_mps)
        look = self.look_m(speed)
        box = self._box
        # Clear as far as the wished speed looks (the common case, one test; for a car at that
        # speed the same as the next test): the wish passes, its steering slewed. A car
        # speeding up, clear only as far as its own speed looks: no faster than the arc's
        # clearance allows.
        wished_look = look if speed == wish.speed_mps else self.look_m(wish.speed_mps)
        clear_far = not swept_mask(points.x, points.y, box, wished, wished_look).any()
        if clear_far or (wished_look > look
                         and not swept_mask(points.x, points.y, box, wished, look).any()):
            steering = self._steer(wished, time_s)
            asked = self._turn_speed(wish.speed_mps, wished, steering)
            if not clear_far:
                asked = self._clearance_speed(points, wished, asked, look)
            return DriveCommand(asked, steering)
        if (self._straightens_clear(points, wished, wish.speed_mps, look)
                or self._clear_but_the_wall(points, wished, self.horizon_m(speed), look, wall)):
            steering = self._steer(wished, time_s)
            return DriveCommand(self._turn_speed(wish.speed_mps, wished, steering), steering)
        target, speed = self._search(points, box, wished, wish.speed_mps, look)
        steering = self._steer(target, time_s)
        if speed <= 0.0:
            # Nothing admissible with the window's margins, even at a crawl: a crawl on it is
            # the gate's to judge (its own box, its stop at that speed); it stops the car if
            # need be, and the recovery takes it from there.
            return DriveCommand(min(wish.speed_mps, self._crawl_mps), steering)
        return DriveCommand(self._turn_speed(speed, target, steering), steering)

    def _clearance_speed(self, points: ScanPoints, steering: float, speed: float,
                         checked_m: float) -> float:
        """`speed`, no faster than the clearance along the arc of `steering` (looked for as
        far as `speed` looks) allows, where its horizon reaches past the `checked_m` already
        found clear (a car speeding up: the window looks as far as the speed the car has
        needs). The follower leaves the free way ahead to the window, which alone knows the arc
        the car will take."""
        if self.horizon_m(speed) <= checked_m:
            return speed
        clear = arc_clearance_m(points.x, points.y, self._box, np.array([steering]),
                                self.look_m(speed))[0]
        return min(speed, float(self.speeds_for(clear)))

    def _turn_speed(self, speed: float, target: float, steering: float) -> float:
        """`speed`, no faster than `[speed] max_lateral_accel_mps2` allows on the arc the car
        is on its way to or on (the more curved of `target` and the slewed `steering`): the
        wall follower leaves its turn limit to the window, which alone knows the arc the car
        will take (at a bend's outer wall the follower's own wish was full lock the wrong way,
        and the car slowed for a turn it never made)."""
        curvature = max(abs(math.tan(target)), abs(math.tan(steering))) / self._wheelbase_m
        if curvature <= 0.0:
            return speed
        return min(speed, math.sqrt(self._lateral_mps2 / curvature))

    def _straightens_clear(self, points: ScanPoints, steering: float, speed: float,
                           look: float) -> bool:
        """Whether the car can take the arc for as long as it takes to react and straighten
        the wheels, then drive straight, clear for `look` in all: a correction, not an arc
        held into something (the gate's straight escape is the same path)."""
        arc_m = min(look, speed * (self._reaction_s + abs(steering)
                                   / self._safety.steering_rate_radps))
        return not swept_path_mask(points.x, points.y, self._box, steering, arc_m,
                                   look - arc_m).any()

    def _clear_but_the_wall(self, points: ScanPoints, steering: float, horizon: float,
                            look: float, wall: WallEstimate | None) -> bool:
        """Whether the arc is clear for the horizon, and for `look` of everything but the
        followed wall's own line: the follower plans its approach to that line and its turn
        out (Table I's starts head at the wall on purpose); what the window looks ahead for is
        what the follower does not model, a step, a wall ahead, a tip."""
        x, y = points.x, points.y
        if wall is None or swept_mask(x, y, self._box, steering, horizon).any():
            return False
        c, s = math.cos(wall.angle_rad), math.sin(wall.angle_rad)
        nx, ny = (s, -c) if self._left else (-s, c)  # from the line toward the lidar
        with np.errstate(invalid="ignore"):
            off = ~(np.abs(nx * x + ny * y + wall.distance_m) < _ON_WALL_M)
        return not swept_mask(x[off], y[off], self._box, steering, look).any()

    @property
    def box(self) -> Footprint:
        """The gate's box and a noise margin: what an arc must keep clear. The window never
        relaxes the cushions (the gate does, for a car with something inside them already):
        where nothing keeps them clear, it leaves the wish to the gate."""
        return self._box

    def _search(self, points: ScanPoints, box: Footprint, wished: float, speed: float,
                look: float) -> tuple[float, float]:
        """Every candidate arc's clearance (up to `look`) and the speed it and its curvature
        allow; then the arc nearest the wish among the open ones (clear for `look`), or, when
        none is, among those nearly as clear as the clearest; and of those, the ones that keep
        `keep_speed_fraction` of the fastest one's speed: (steering, speed).

        An arc counts only as clear as its neighbours on either side: a choice never rides the
        edge of what is open, where the steering's own jitter would cross into what is not.
        The wish's own arc counts as clear as the grid arcs either side of it."""
        grid = arc_clearance_m(points.x, points.y, box, self._arcs, look)
        robust = np.minimum(grid, np.minimum(np.roll(grid, 1), np.roll(grid, -1)))
        robust[0], robust[-1] = min(grid[0], grid[1]), min(grid[-1], grid[-2])
        below = int(np.clip(np.searchsorted(self._arcs, wished), 1, self._arcs.size - 1))
        own = arc_clearance_m(points.x, points.y, box, np.array([wished]), look)[0]
        arcs = np.append(self._arcs, wished)
        clear = np.append(robust, min(own, grid[below - 1], grid[below]))
        curvature = np.abs(np.tan(arcs)) / self._wheelbase_m
        with np.errstate(divide="ignore"):
            turn_limit = np.sqrt(self._lateral_mps2 / curvature)
        speeds = np.minimum(np.minimum(self.speeds_for(clear), turn_limit), speed)
        open_ = clear >= look
        if not open_.any():
            open_ = clear >= float(clear.max()) - _NEARLY_AS_CLEAR_M
        fastest = float(speeds[open_].max())
        good = open_ & (speeds >= self._cfg.keep_speed_fraction * fastest)
        pick = int(np.argmin(np.where(good, np.abs(arcs - wished), np.inf)))
        return float(arcs[pick]), float(speeds[pick])

    def _steer(self, target: float, time_s: float) -> float:
        """`target`, reached from the steering last asked for no faster than the servo slews;
        remembered as the steering asked for now."""
        steering = target
        if self._steering is not None and self._time_s is not None:
            dt = time_s - self._time_s
            if 0.0 <= dt <= _MAX_SLEW_GAP_S:
                step = self._safety.steering_rate_radps * dt
                steering = min(max(target, self._steering - step), self._steering + step)
        self._remember(steering, time_s)
        return steering

    def _remember(self, steering: float, time_s: float) -> None:
        self._steering = steering if math.isfinite(steering) else None
        self._time_s = time_s
