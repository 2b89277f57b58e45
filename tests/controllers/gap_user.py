"""A user's follow-the-gap controller, written outside the package against its interface only.

The classic method of F1TENTH's follow-the-gap lab (lab 4): clip the ranges, find the nearest
point, clear a "safety bubble" of `bubble_m` around it, take the widest gap of the ranges
left free (longer than `free_m`), and steer toward the middle of that gap. The speed falls
with the steering. Only `Scan`, `Telemetry`, `DriveCommand` and the context are used; the
project's safety gate stands between this wish and the motor.

    [drive]
    mode = "controller"
    controller = "tests/controllers/gap_user.py:WidestGap"
    [drive.controller_options]
    bubble_m = 0.5
"""

from __future__ import annotations

import math

import numpy as np

from drivers.types import Beam, Scan, Telemetry
from racecar.control.command import DriveCommand


class WidestGap:
    def __init__(self, context) -> None:  # type: ignore[no-untyped-def]
        opts = dict(context.options)
        self.bubble_m = float(opts.pop("bubble_m", 0.5))
        self.free_m = float(opts.pop("free_m", 1.5))
        self.max_range_m = float(opts.pop("max_range_m", 6.0))
        self.speed_mps = float(opts.pop("speed_mps", context.config.drive.speed_mps))
        if opts:
            raise ValueError(f"unknown options: {sorted(opts)}")
        self.steer_lo, self.steer_hi = context.steering_range

    def step(self, scan: Scan, telemetry: Telemetry | None, now_s: float) -> DriveCommand:
        angles = scan.angles_rad
        ahead = np.abs(angles) <= math.radians(90.0)
        r = np.where(scan.beams == Beam.RANGE, scan.ranges_m, np.nan).astype(float)
        r = np.where(scan.beams == Beam.NO_ECHO, self.max_range_m, r)
        r = np.where(scan.beams == Beam.TOO_NEAR, 0.0, r)
        idx = np.arange(r.size)
        known = np.isfinite(r)
        r = np.interp(idx, idx[known], r[known])  # error beams: their neighbours' range
        r = np.minimum(np.convolve(r, np.ones(5) / 5, mode="same"), self.max_range_m)
        r[~ahead] = 0.0
        nearest = int(np.argmin(np.where(ahead, r, np.inf)))
        # The bubble: every beam whose point lies within bubble_m of the nearest point.
        x, y = r * np.cos(angles), r * np.sin(angles)
        near_x, near_y = x[nearest], y[nearest]
        r[np.hypot(x - near_x, y - near_y) < self.bubble_m] = 0.0
        free = r > self.free_m
        if not free.any():
            return DriveCommand(0.0, 0.0, brake=True, reason="gap_user: no gap")
        edges = np.flatnonzero(np.diff(np.concatenate(([0], free.astype(int), [0]))))
        starts, ends = edges[::2], edges[1::2]
        widest = int(np.argmax(ends - starts))
        middle = (starts[widest] + ends[widest] - 1) // 2
        steering = min(max(float(angles[middle]), self.steer_lo), self.steer_hi)
        speed = self.speed_mps * max(0.4, 1.0 - abs(steering) / max(self.steer_hi, 1e-3))
        return DriveCommand(speed, steering)
