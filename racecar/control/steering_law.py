"""The designed steering law: the fitted wall's distance and angle in, steering toward it out.

Owns the `state` law of `[steering]` (the `pid` law is `racecar.control.wall_follower.Pid`'s). The car
beside a straight wall is a kinematic bicycle: with e the rear axle's distance error (positive
too far) and psi its heading away from the wall, e' = v sin psi and psi' = -v kappa, kappa
the curvature toward the wall (tan(steering) / wheelbase). The law is a cascade:

- the outer loop asks for an approach heading psi_d(e): -e / l near the line (so e decays at
  v / l), at most `approach_max_deg`, and never steeper than the heading from which a turn at
  `turn_out_fraction` of the tightest curvature away from the wall lands parallel on the line
  (1 - cos psi_d = kappa_c |e|): far from the line the car drives at the wall and turns out at
  the last moment, as fast as it can without overshoot. Turning out, the front bumper, n =
  rear_axle_m + front_m ahead of the axle, dips about n^2 kappa_c / 2 past the axle's line, so
  kappa_c is also held to keep that within half the room the gate's corridor leaves beside a
  wall at the desired distance (a wall followed at 0.25 m); parallel to the wall or heading at
  it, within that room of the line, the car turns in no tighter than kappa_c either;
- the inner loop turns the heading onto psi_d at rate v k (k = `heading_rate_ratio` / l), with
  psi_d's own rate fed forward: kappa = k (psi - psi_d) - psi_d'(e) sin psi;
- both act on the state predicted for when the command reaches the wheels, `delay_s` after
  the scan: e and psi moved on along the arc of the last command (a turn out begun at the last
  moment is otherwise begun late, and overshoots).

`can_land` says whether the tightest turn out the landing allows, begun now, still lands on or
short of the line: while it does, the followed wall ahead is no obstacle for the speed.

Near the line the two poles are v / l and v k: real, a damping ratio of about 1.06 for a ratio
of 2, and both scale with v at a fixed l. So l is scheduled on the measured speed,
l = max(`min_lookahead_m`, v / `max_rate_per_s`): the outer pole is `max_rate_per_s` at speed
(the inner one twice that, which the loop's ~60 ms of delay, scan to wheels, still allows) and
v / `min_lookahead_m` at a crawl, where no heading change is worth a tighter turn.

The lidar, where the wall is measured, is `rear_axle_m` ahead of the rear axle: e there is the
lidar's error less rear_axle_m sin psi. The trim (an integral of the lidar's error) runs only
inside `trim_band_m` and `trim_band_deg` of the line, and leaks with `trim_leak_s`: it trims a
steering bias, never the approach.

Pure: the wall estimate, the speed and the scan's time in, the steering toward the wall out
(rad, positive toward it; the caller signs it for the side and applies the turn limit). It
knows nothing about scans, sides or the gate.
"""

from __future__ import annotations

import math

from racecar.config import SteeringConfig


class StateLaw:
    """Steering toward the wall from its distance and angle; keeps only the trim's integral.

    `toward_range` is the (lowest, highest) steering toward the wall (rad), as the servo
    allows it on the followed side; `front_m` the front bumper ahead of the lidar and
    `corridor_m` the gate's half width with its side cushion (m).
    """

    def __init__(self, cfg: SteeringConfig, toward_range: tuple[float, float],
                 wheelbase_m: float, rear_axle_m: float, max_dt_s: float, front_m: float,
                 corridor_m: float) -> None:
        self._cfg = cfg
        self._lo, self._hi = toward_range
        self._wheelbase_m = wheelbase_m
        self._rear_axle_m = rear_axle_m
        self._max_dt_s = max_dt_s
        # The tightest curvature away from the wall, and the one the approach plans with.
        self._tightest_out_per_m = math.tan(-self._lo) / wheelbase_m
        self._turn_out_per_m = cfg.turn_out_fraction * self._tightest_out_per_m
        self._nose_m = rear_axle_m + front_m
        self._corridor_m = corridor_m
        self._approach_max_rad = math.radians(cfg.approach_max_deg)
        self._trim_band_rad = math.radians(cfg.trim_band_deg)
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self._prev_time_s: float | None = None
        self._last_rad = 0.0

    def lookahead_m(self, speed_mps: float) -> float:
        """l: the outer loop's rate is v / l, at most `max_rate_per_s`."""
        return max(self._cfg.min_lookahead_m, abs(speed_mps) / self._cfg.max_rate_per_s)

    def approach_heading(self, error_m: float, lookahead_m: float,
                         turn_out_per_m: float) -> tuple[float, float]:
        """psi_d(e) (rad, away from the wall) and its slope d psi_d / de (rad/m)."""
        size = abs(error_m)
        linear = size / lookahead_m
        turn_out = 1.0 - turn_out_per_m * size  # cos of the landing heading
        landing = math.acos(turn_out) if turn_out > -1.0 else math.pi
        heading, slope = linear, 1.0 / lookahead_m
        if 0.0 < landing < heading:  # near the line acos rounds to 0: the line's part is less
            heading, slope = landing, turn_out_per_m / math.sin(landing)
        if self._approach_max_rad < heading:
            heading, slope = self._approach_max_rad, 0.0
        return -math.copysign(heading, error_m), -slope

    def _room(self, desired_m: float) -> tuple[float, float]:
        """The room beside the line (m) and the most curvature a turn out onto it may have
        (1/m): turning out, the nose dips ~nose^2 kappa / 2 past the rear axle's line; keep
        that within half the room the gate's corridor leaves at the desired distance."""
        room = max(desired_m - self._corridor_m, 0.0)
        return room, room / self._nose_m ** 2

    def can_land(self, distance_m: float, angle_rad: float, desired_m: float) -> bool:
        """Whether the tightest turn out the landing allows, begun now, lands the car parallel
        on or short of the line: 1 - cos psi <= kappa e for a car heading at the wall (psi < 0).
        A car parallel to the wall or heading away from it never reaches the line."""
        if angle_rad >= 0.0:
            return True
        rear_error_m = distance_m - desired_m - self._rear_axle_m * math.sin(angle_rad)
        tightest = min(self._tightest_out_per_m, self._room(desired_m)[1])
        return 1.0 - math.cos(angle_rad) <= tightest * rear_error_m

    def update(self, distance_m: float, angle_rad: float, desired_m: float, speed_mps: float,
               time_s: float) -> float:
        """One step.

        Args:
            distance_m: the lidar's distance to the fitted wall (m).
            angle_rad: the car's heading away from the wall (rad): the wall's angle, signed
                for the side.
            desired_m: the lidar's distance to hold (m).
            speed_mps: the car's speed (m/s), measured where it can be.
            time_s: the scan's timestamp (s), for the trim's integral.

        Returns:
            Steering toward the wall (rad), within `toward_range`.
        """
        cfg = self._cfg
        error_m = distance_m - desired_m
        # The state when this command reaches the wheels, delay_s from the scan: the last
        # command's curvature still acts until then.
        travel_m = abs(speed_mps) * cfg.delay_s
        heading = angle_rad - travel_m * math.tan(self._last_rad) / self._wheelbase_m
        rear_error_m = (error_m - self._rear_axle_m * math.sin(angle_rad)
                        + travel_m * math.sin(0.5 * (angle_rad + heading)))
        lookahead = self.lookahead_m(speed_mps)
        room, nose_bound = self._room(desired_m)
        turn_out = min(self._turn_out_per_m, nose_bound)
        wanted, slope = self.approach_heading(rear_error_m, lookahead, turn_out)
        curvature = (cfg.heading_rate_ratio / lookahead * (heading - wanted)
                     - slope * math.sin(heading))
        if heading <= 0.0 and rear_error_m <= room:
            # Parallel or heading at the wall, and within the room of the line, it turns in no
            # tighter than it plans to turn out: a full-lock turn in to steepen the approach,
            # 0.13 m out and 0.35 m off the wall, was a gate stop (sweep cases 908 and 1859).
            curvature = min(curvature, turn_out)
        self._integrate(error_m, angle_rad, time_s)
        steering = math.atan(self._wheelbase_m * curvature) + cfg.trim_ki * self.integral
        self._last_rad = min(max(steering, self._lo), self._hi)
        return self._last_rad

    def _integrate(self, error_m: float, angle_rad: float, time_s: float) -> None:
        prev, self._prev_time_s = self._prev_time_s, time_s
        if prev is None or not 0.0 < time_s - prev <= self._max_dt_s:
            return
        dt = time_s - prev
        self.integral *= math.exp(-dt / self._cfg.trim_leak_s)
        if abs(error_m) <= self._cfg.trim_band_m and abs(angle_rad) <= self._trim_band_rad:
            limit = self._cfg.trim_limit_m_s
            self.integral = min(max(self.integral + error_m * dt, -limit), limit)
