"""The wall as a line: a least-squares fit to the chosen points, and what it says (`WallEstimate`).

`fit_line` is ordinary least squares (the seed's y-on-x) or total least squares (perpendicular
distances, any orientation); `wall_angle` turns the line's normal into the wall's direction.
Pure numpy, no state: the wall follower chooses the points and keeps the history.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from racecar.config import FitMethod

# A fit whose points spread less than this (m^2 of variance per point, about 0.03 mm) along
# the axis it needs is degenerate: all points at one place, or (OLS) a line along x = const.
_MIN_SPREAD_M2 = 1e-9


@dataclass(frozen=True, slots=True)
class WallEstimate:
    """The fitted wall, in the lidar frame.

    `distance_m` is the perpendicular distance from the lidar to the line; `ahead_m` the signed
    distance to it from the point `lookahead_m` straight ahead (negative: beyond the wall).
    `angle_rad` is the wall's direction relative to the car's heading, in (-pi/2, pi/2]:
    positive when the wall turns to the left ahead.
    """

    distance_m: float
    angle_rad: float
    ahead_m: float
    corner: bool
    points: int


def fit_line(xy: np.ndarray, method: FitMethod) -> tuple[float, float, float] | None:
    """Fit a line to points, the rows of `xy` being their x and y; return (nx, ny, d) with n a
    unit normal and n.p + d = 0 on it.

    The normal points from the line toward the lidar, so d >= 0 is the lidar's distance and
    n.p + d the signed distance of any point p (positive on the lidar's side). None when the
    fit is degenerate: fewer than two points, all points at one place, or (OLS) a vertical line.
    """
    n = xy.shape[1]
    if n < 2:
        return None
    # Central moments from raw sums: five reductions (both sums in one), no temporaries. In
    # metres, over a few metres, the cancellation costs nothing next to the degeneracy threshold.
    x, y = xy
    sum_x, sum_y = xy.sum(axis=1).tolist()
    mx, my = sum_x / n, sum_y / n
    sxx = float(x.dot(x)) - sum_x * mx  # ndarray.dot: the same BLAS sum as @, half the call
    sxy = float(x.dot(y)) - sum_x * my
    syy = float(y.dot(y)) - sum_y * my
    if method is FitMethod.OLS:
        if sxx <= _MIN_SPREAD_M2 * n:
            return None
        slope = sxy / sxx  # y = slope x + intercept, i.e. slope x - y + intercept = 0
        norm = math.hypot(slope, 1.0)
        nx, ny, d = slope / norm, -1.0 / norm, (my - slope * mx) / norm
    else:
        if sxx + syy <= _MIN_SPREAD_M2 * n:
            return None
        theta = 0.5 * math.atan2(2.0 * sxy, sxx - syy)  # direction of largest spread
        nx, ny = -math.sin(theta), math.cos(theta)
        d = -(nx * mx + ny * my)
    if d < 0.0:
        nx, ny, d = -nx, -ny, -d
    return nx, ny, d


def wall_angle(nx: float, ny: float) -> float:
    """The direction along a line of normal (nx, ny), relative to x, in (-pi/2, pi/2]."""
    angle = math.atan2(nx, -ny)
    if angle > 0.5 * math.pi:
        angle -= math.pi
    elif angle <= -0.5 * math.pi:
        angle += math.pi
    return angle
