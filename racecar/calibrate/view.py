"""The calibration lane in one scan: the wall ahead's distance and the car's heading.

`lane_view` fits two lines to a scan, the wall across the lane's end (its perpendicular
distance falls at the lane-wise speed whatever the heading) and the wall beside, on the side
`[drive] side` names (its angle is the car's heading in the lane). The procedure
(`racecar.calibrate.procedure`) turns a series of these into runs.

What it must not do: keep state between scans, or know what the car was asked to do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.types import Scan
from racecar.config import FollowSide

FRONT_HALF_WIDTH_M = 0.4  # the wall ahead: points in the car's path this wide either side
SIDE_REACH_M = 2.0  # the wall beside: points this far ahead of and behind the lidar ...
SIDE_MAX_M = 2.5  # ... at most this far out
MIN_LINE_POINTS = 6
LINE_TRIM_M = 0.05  # a wall's second fit leaves out points this far off the first
MAX_LINE_RMS_M = 0.03  # a wall is straight: a worse fit is not one wall


@dataclass(frozen=True, slots=True)
class LaneView:
    """The two walls in one scan: the perpendicular distance to the wall ahead (m, NaN if none
    is seen), the car's heading in the lane (rad, counter-clockwise; from the wall beside,
    else from the wall ahead; NaN if neither), and the distance to the wall beside (m, NaN if
    none is seen)."""

    front_m: float
    heading_rad: float
    side_m: float


def _tls(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float, float]:
    """Total least squares: centre x, y, direction x, y, and the RMS distance from the line."""
    cx, cy = float(x.mean()), float(y.mean())
    u, s, _ = np.linalg.svd(np.vstack([x - cx, y - cy]), full_matrices=False)
    return cx, cy, float(u[0, 0]), float(u[1, 0]), float(s[-1]) / math.sqrt(x.size)


def _line(x: np.ndarray, y: np.ndarray) -> tuple[float, float] | None:
    """One wall's line: (direction angle in (-pi/2, pi/2], distance from the origin); points
    more than LINE_TRIM_M off a first fit (a corner's other wall) are left out of the second."""
    if x.size < MIN_LINE_POINTS:
        return None
    cx, cy, dx, dy, _ = _tls(x, y)
    keep = np.abs((x - cx) * dy - (y - cy) * dx) < LINE_TRIM_M
    if np.count_nonzero(keep) < MIN_LINE_POINTS:
        return None
    cx, cy, dx, dy, rms = _tls(x[keep], y[keep])
    if rms > MAX_LINE_RMS_M:
        return None
    angle = math.atan2(dy, dx)
    if angle > math.pi / 2:
        angle -= math.pi
    elif angle <= -math.pi / 2:
        angle += math.pi
    nx, ny = -math.sin(angle), math.cos(angle)
    return angle, abs(cx * nx + cy * ny)


def lane_view(scan: Scan, side: FollowSide, bumper_m: float) -> LaneView:
    """The lane in one scan. With a wall beside, the heading is its angle and the wall ahead
    is found in the lane's frame (points straight down the lane, FRONT_HALF_WIDTH_M either
    side of the lidar: far ahead, the side walls cross the car's own path when it is turned);
    without one, the wall ahead's own line gives both."""
    valid = scan.valid
    r, a = scan.ranges_m[valid], scan.angles_rad[valid]
    x, y = r * np.cos(a), r * np.sin(a)
    sign = 1.0 if side is FollowSide.LEFT else -1.0
    beside = (np.abs(x) < SIDE_REACH_M) & (sign * y > 0.15) & (sign * y < SIDE_MAX_M)
    wall = _line(x[beside], y[beside])
    if wall is None:
        ahead = (x > bumper_m) & (np.abs(y) < FRONT_HALF_WIDTH_M)
        front = _line(x[ahead], y[ahead])
        if front is None:
            return LaneView(math.nan, math.nan, math.nan)
        # The wall ahead runs across the lane: a quarter turn from the car's heading.
        return LaneView(front[1], -math.remainder(front[0] - math.pi / 2, math.pi), math.nan)
    heading = -wall[0]
    c, s = math.cos(heading), math.sin(heading)
    down, across = x * c - y * s, x * s + y * c  # the points in the lane's frame
    # Never as wide as the wall beside, which is a wall "ahead" too when the car is turned.
    ahead = (down > bumper_m) & (np.abs(across) < min(FRONT_HALF_WIDTH_M, wall[1] - LINE_TRIM_M))
    front = math.nan
    if np.count_nonzero(ahead) >= MIN_LINE_POINTS:
        d = down[ahead]
        near = d[np.abs(d - np.median(d)) < LINE_TRIM_M]
        if near.size >= MIN_LINE_POINTS:
            front = float(near.mean())
    return LaneView(front, heading, wall[1])
