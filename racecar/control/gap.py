"""Follow-the-gap as a controller: the disparity extender (`drive.controller = "gap"`).

The method is Nathan Otterness's "disparity extender" (UNC Chapel Hill's F1TENTH entry, 2019;
described in the F1TENTH course's follow-the-gap lecture), not the classic bubble and widest
gap of F1TENTH's lab 4 (tests/controllers/gap_user.py is that one, written as a user would):

1. the ranges: a beam with no echo is free to the scan's detection range, a beam too near is
   at 0, an error beam takes its nearest neighbours' range (interpolated);
2. disparities: wherever two neighbouring ranges differ by more than `disparity_m`, the nearer
   range is extended over the beams on the farther side that the car, half its width plus
   `margin_m` wide, would need to pass that edge: atan((half width + margin) / near) worth of
   beams. An opening the car cannot fit through closes;
3. the target: the farthest extended range within `fov_deg` of straight ahead (the middle of
   the run of beams at that range, so a long clear stretch is aimed at its centre);
   With `widen_all` (on by default, our repair), every range is so extended, not only a
   disparity's: a smooth curve has no disparity, and the bare method aims along it;
4. the steering: that beam's angle, clipped to the servo's range; and no turn toward a side
   where something is nearer than the half width plus `margin_m` beside the car (the original
   "don't cut corners" rule);
5. the speed: `speed_per_m` x the free range straight ahead, between `min_speed_mps` and
   `max_speed_mps` (0: drive.speed_mps).

Everything the car must not hit is still the gate's: the controller only wishes. No I/O.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.types import Scan, Telemetry
from racecar.control.command import DriveCommand
from racecar.control.controller import ControllerContext, read_options

DEFAULTS = {
    "disparity_m": 0.3,  # a jump between neighbouring ranges larger than this is an edge, m
    "margin_m": 0.3,  # beyond the car's half width, the clearance an edge is extended by, m
    "fov_deg": 180.0,  # the target is sought within half this either side of straight ahead
    "max_speed_mps": 0.0,  # the fastest it asks for; 0: drive.speed_mps
    "min_speed_mps": 0.5,  # the slowest it asks for while it drives
    "speed_per_m": 0.5,  # speed asked per metre free straight ahead, 1/s
    "ahead_deg": 10.0,  # the free range straight ahead: the least within half this each side
    "widen_all": 1.0,  # 1: every range widened by the car, not only disparities (a repair); 0: off
}


class DisparityExtender:
    """The disparity extender (see the module's docstring); options: `DEFAULTS`."""

    def __init__(self, context: ControllerContext) -> None:
        opts = read_options(context.options, DEFAULTS)
        self._opts = opts
        cfg = context.config
        self._half_width_m = cfg.car.half_width_m + opts["margin_m"]
        self._steer_lo, self._steer_hi = context.steering_range
        self._max_mps = opts["max_speed_mps"] or cfg.drive.speed_mps
        self._points = context.points

    def extended(self, scan: Scan) -> np.ndarray:
        """Steps 1 and 2: the ranges with every disparity extended (m, one per beam)."""
        p = self._points
        r = np.where(p.no_echo, scan.detection_range_m or 30.0, np.where(p.too_near, 0.0, p.r))
        known = ~p.error
        if not known.any():
            return np.zeros_like(r)
        idx = np.arange(r.size)
        r = np.interp(idx, idx[known], r[known])
        out = r.copy()
        step = abs(float(np.median(np.diff(scan.angles_rad)))) if r.size > 1 else 1.0
        jumps = np.flatnonzero(np.abs(np.diff(r)) > self._opts["disparity_m"])
        for i in jumps:
            near_i, rising = (i, True) if r[i] < r[i + 1] else (i + 1, False)
            near = r[near_i]
            n = math.ceil(math.atan2(self._half_width_m, max(near, 1e-3)) / step)
            lo, hi = (near_i + 1, near_i + 1 + n) if rising else (near_i - n, near_i)
            lo, hi = max(lo, 0), min(hi, r.size)
            np.minimum(out[lo:hi], near, out=out[lo:hi])
        if self._opts["widen_all"]:
            out = self._widened(out, step)
        return out

    def _widened(self, r: np.ndarray, step: float) -> np.ndarray:
        """Every range, not only a disparity's, extended over the beams the car would need to
        pass it (on a profile of about 1 degree a beam): a smooth curve (a ring's inner wall)
        has no disparity, and the bare method aims along its tangent and closes in on it."""
        stride = max(1, round(math.radians(1.0) / step))
        n = r.size // stride
        if n < 2:
            return r
        coarse = r[: n * stride].reshape(n, stride).min(axis=1)
        reach = np.ceil(np.arctan2(self._half_width_m, np.maximum(coarse, 0.3))
                        / (step * stride)).astype(int)
        out = coarse.copy()
        for s in range(1, int(reach.max()) + 1):
            far = np.where(reach[:-s] >= s, coarse[:-s], np.inf)
            np.minimum(out[s:], far, out=out[s:])
            far = np.where(reach[s:] >= s, coarse[s:], np.inf)
            np.minimum(out[:-s], far, out=out[:-s])
        fine = np.repeat(out, stride)
        return np.concatenate((fine, np.full(r.size - fine.size, out[-1])))

    def step(self, scan: Scan, telemetry: Telemetry | None, now_s: float) -> DriveCommand:
        p = self._points
        if p.angles.size == 0:
            return DriveCommand(0.0, 0.0, brake=True, reason="gap: empty scan")
        ranges = self.extended(scan)
        angles = p.angles
        half_fov = 0.5 * math.radians(self._opts["fov_deg"])
        window = np.abs(angles) <= half_fov
        if not window.any():
            return DriveCommand(0.0, 0.0, brake=True, reason="gap: no beam in fov_deg")
        masked = np.where(window, ranges, -1.0)
        best = float(masked.max())
        runs = np.flatnonzero(masked >= best - 1e-6)
        # The longest run of beams at the farthest range, and its middle beam.
        splits = np.flatnonzero(np.diff(runs) > 1) + 1
        run = max(np.split(runs, splits), key=len)
        target = float(angles[run[len(run) // 2]])
        steering = min(max(target, self._steer_lo), self._steer_hi)
        # Don't cut corners: nothing beside the car on the side it would turn to.
        side = (np.abs(p.x) < 0.5 * (self._half_width_m + 0.2)) & (np.sign(p.y) == np.sign(steering))
        if steering != 0.0 and np.any(np.abs(p.y[side]) < self._half_width_m):
            steering = 0.0
        ahead = np.abs(angles) <= 0.5 * math.radians(self._opts["ahead_deg"])
        free = float(ranges[ahead].min()) if ahead.any() else best
        speed = min(self._max_mps, max(self._opts["min_speed_mps"],
                                       self._opts["speed_per_m"] * free))
        return DriveCommand(speed, steering)
