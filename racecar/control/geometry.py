"""Plane geometry shared by the wall follower and the gate.

Owns: a scan's usable beams as Cartesian points and its other beams by class (`ScanPoints`,
refreshed in place each step so the hot path allocates little), the car's rectangle (`Footprint`), and the test of points
against that rectangle swept along a circular arc (`swept_mask`).

Frame: the lidar's, x forward, y left, angles counter-clockwise from straight ahead, metres and
radians. Pure numpy: nothing here reads config files, keeps time or decides anything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.types import Beam, Scan

# Below this curvature (1/m: a radius over 10 km) the arc is treated as a straight strip,
# widened by the arc's deviation so the approximation stays conservative.
_STRAIGHT_CURVATURE = 1e-4
_TWO_PI = 2.0 * math.pi
# The classes as plain ints for the per-scan comparisons: an enum member costs a class
# attribute look-up through the enum's metaclass on every use.
_RANGE, _NO_ECHO, _TOO_NEAR = int(Beam.RANGE), int(Beam.NO_ECHO), int(Beam.TOO_NEAR)


@dataclass(frozen=True, slots=True)
class Footprint:
    """The car's rectangle and rear axle, measured from the lidar (all >= 0, metres)."""

    front_m: float  # front bumper ahead of the lidar
    rear_m: float  # rear bumper behind the lidar
    half_width_m: float  # half the car's width
    rear_axle_m: float  # rear axle behind the lidar: the centre of every turning circle lies on it
    wheelbase_m: float

    def expanded(self, margin_m: float, front_margin_m: float | None = None) -> Footprint:
        """The same car with `margin_m` of cushion at the sides and rear, and `front_margin_m`
        (default: the same) ahead of the bumper."""
        front = margin_m if front_margin_m is None else front_margin_m
        return Footprint(self.front_m + front, self.rear_m + margin_m,
                         self.half_width_m + margin_m, self.rear_axle_m, self.wheelbase_m)

    def curvature(self, steering_rad: float) -> float:
        """Path curvature of the rear axle's centre (1/m, left positive), kinematic bicycle."""
        return math.tan(steering_rad) / self.wheelbase_m


class ScanPoints:
    """A scan's beams as points, with the beams that carry no usable range masked out.

    A beam is usable when the driver classed it RANGE and its range is finite and positive.
    Unusable beams get NaN in `r`, `x` and `y`, so every comparison on them is False and no
    stage can mistake them for an obstacle. The others are kept by class: `no_echo` (nothing
    within the sensor's range: free space as far as `detection_range_m`, the scan's own),
    `too_near` (something at or inside the minimum range) and `error` (everything else,
    a RANGE beam without a finite positive range included): what each means for motion is
    the gate's to decide, and the wall follower uses the usable points alone. `xy` holds `x`
    and `y` as its two rows (and `cos_sin` `cos` and `sin`), so a stage can take both of a set
    of beams with one index. `cos`/`sin` are recomputed only when the angle
    array changes (a new array with other values; an array is taken as immutable once handed
    over, as a frozen `Scan`'s contents are), and `angles` is then that new array: a stage
    caching masks built from the angles keeps the array it built them from and rebuilds when
    `angles` is another object.
    """

    def __init__(self) -> None:
        self.detection_range_m = 0.0
        self._allocate(np.empty(0))

    def _allocate(self, angles: np.ndarray) -> None:
        """Take `angles` as the beams' angles: their cos and sin, and the arrays for their size."""
        self.angles = angles
        # cos and sin (and x and y) are the rows of one array: one multiply makes both.
        self.cos_sin = np.stack((np.cos(angles), np.sin(angles)))
        self.cos, self.sin = self.cos_sin
        n = angles.size
        self.usable = np.empty(n, dtype=bool)
        self.no_echo = np.empty(n, dtype=bool)
        self.too_near = np.empty(n, dtype=bool)
        self.error = np.empty(n, dtype=bool)
        self._positive = np.empty(n, dtype=bool)
        self.r = np.empty(n)
        self.xy = np.empty((2, n))
        self.x, self.y = self.xy

    def update(self, scan: Scan) -> None:
        angles = scan.angles_rad
        # Equal bytes are equal angles; the bytes compare several times faster than the values
        # (and a -0.0 for a 0.0 costs no more than a needless rebuild).
        if angles is not self.angles and angles.tobytes() != self.angles.tobytes():
            self._allocate(angles)
        ranges, beams = scan.ranges_m, scan.beams
        np.isfinite(ranges, out=self.usable)
        self.usable &= beams == _RANGE
        self.usable &= np.greater(ranges, 0.0, out=self._positive)
        np.equal(beams, _NO_ECHO, out=self.no_echo)
        np.equal(beams, _TOO_NEAR, out=self.too_near)
        np.logical_or(self.usable, self.no_echo, out=self.error)
        self.error |= self.too_near
        np.logical_not(self.error, out=self.error)
        self.detection_range_m = scan.detection_range_m
        self.r.fill(np.nan)
        np.copyto(self.r, ranges, where=self.usable)
        np.multiply(self.r, self.cos_sin, out=self.xy)

    @property
    def field_of_view(self) -> tuple[float, float]:
        """Lowest and highest beam angle (rad); (0, 0) for a scan without beams."""
        if self.angles.size == 0:
            return (0.0, 0.0)
        return (float(self.angles.min()), float(self.angles.max()))


def beams_of(mask: np.ndarray) -> slice | np.ndarray:
    """The beams `mask` selects, as a slice when they are consecutive (a scan's angles in
    order: indexing by it is a view, not a copy), else as their indices."""
    beams = np.flatnonzero(mask)
    if beams.size and beams[-1] - beams[0] + 1 == beams.size:
        return slice(int(beams[0]), int(beams[-1]) + 1)
    return beams


def swept_mask(x: np.ndarray, y: np.ndarray, box: Footprint, steering_rad: float,
               distance_m: float) -> np.ndarray:
    """Which points the rectangle `box` touches while its rear axle travels `distance_m`.

    The car moves forward along the circle its steering angle gives (kinematic bicycle about
    the rear axle), so an obstacle inside a turn is in the swept region and a wall beside a
    straight path is not. The test is exact for the arc: rotation about the turning centre
    keeps a point's radius, so a point is swept when its backwards orbit (the arc it traces
    relative to the car) ends inside the rectangle or crosses one of the rectangle's edges
    within the rotation angle. NaN points are never swept.

    Args:
        x, y: points in the lidar frame (m).
        box: the car's rectangle, already expanded by any margin.
        steering_rad: steering angle, left positive.
        distance_m: arc length travelled by the rear axle's centre (>= 0).

    Returns:
        A bool array of the points' shape.
    """
    curvature = box.curvature(steering_rad)
    if abs(curvature) < _STRAIGHT_CURVATURE:
        # The arc leaves the strip by at most k s^2 / 2, and the box's turn k s moves its far
        # corners by at most k s (front + rear): widen by both.
        widen = abs(curvature) * distance_m * (0.5 * distance_m + box.front_m + box.rear_m)
        strip: np.ndarray = ((x >= -box.rear_m) & (x <= box.front_m + distance_m)
                             & (np.abs(y) <= box.half_width_m + widen))
        return strip
    radius = 1.0 / abs(curvature)
    # Work about the turning centre, mirrored so the turn is always to the left (the box is
    # symmetric about the centre line, so mirroring a right turn changes nothing else).
    px = x + box.rear_axle_m
    py = y - radius if curvature > 0.0 else -radius - y
    x_lo, x_hi = box.rear_axle_m - box.rear_m, box.rear_axle_m + box.front_m
    y_lo, y_hi = -radius - box.half_width_m, -radius + box.half_width_m
    rho2 = px * px + py * py
    near_x = min(max(0.0, x_lo), x_hi)
    near_y = min(max(0.0, y_lo), y_hi)
    far_x, far_y = max(abs(x_lo), abs(x_hi)), max(abs(y_lo), abs(y_hi))
    angle = min(distance_m / radius, _TWO_PI)
    # Two cheap necessary conditions: a point whose radius lies outside the box's radii can
    # never meet it, nor can one farther from the lidar than the box's farthest corner plus
    # the longest arc any point of the box travels (a chord is never longer than its arc).
    reach = math.hypot(max(box.front_m, box.rear_m), box.half_width_m) + angle * math.hypot(
        far_x, far_y)
    hit = np.zeros(x.shape, dtype=bool)
    candidates = ((rho2 >= near_x**2 + near_y**2) & (rho2 <= far_x**2 + far_y**2)
                  & (x * x + y * y <= reach * reach)).nonzero()[0]
    if candidates.size == 0:
        return hit
    cx, cy, r2 = px[candidates], py[candidates], rho2[candidates]
    # Relative to the car, the point turns clockwise by up to `angle`: its orbit starts at the
    # point and ends at the point rotated by -angle.
    c, s = math.cos(angle), math.sin(angle)
    ex, ey = cx * c + cy * s, cy * c - cx * s
    inside = ((cx >= x_lo) & (cx <= x_hi) & (cy >= y_lo) & (cy <= y_hi)) | (
        (ex >= x_lo) & (ex <= x_hi) & (ey >= y_lo) & (ey <= y_hi))
    # Where the orbit's circle crosses each edge: y = y_lo, y_hi and x = x_lo, x_hi; the eight
    # (edge, sign) crossings of all candidates in one (8, m) array, filled block by block (the
    # candidates are few: each numpy call costs more than its arithmetic).
    m = candidates.size
    ys2 = np.array(((y_lo * y_lo,), (y_hi * y_hi,)))
    xs2 = np.array(((x_lo * x_lo,), (x_hi * x_hi,)))
    cross_x, cross_y = np.empty((8, m)), np.empty((8, m))
    np.sqrt(np.maximum(r2 - ys2, 0.0), out=cross_x[0:2])
    np.negative(cross_x[0:2], out=cross_x[2:4])
    np.sqrt(np.maximum(r2 - xs2, 0.0), out=cross_y[4:6])
    np.negative(cross_y[4:6], out=cross_y[6:8])
    cross_y[0:4] = ((y_lo,), (y_hi,), (y_lo,), (y_hi,))
    cross_x[4:8] = ((x_lo,), (x_hi,), (x_lo,), (x_hi,))
    on_edge = np.empty((8, m), dtype=bool)
    np.logical_and(cross_x[0:4] >= x_lo, cross_x[0:4] <= x_hi, out=on_edge[0:4])
    np.logical_and(cross_y[4:8] >= y_lo, cross_y[4:8] <= y_hi, out=on_edge[4:8])
    real_h, real_v = r2 >= ys2, r2 >= xs2
    on_edge[0:2] &= real_h
    on_edge[2:4] &= real_h
    on_edge[4:6] &= real_v
    on_edge[6:8] &= real_v
    behind = np.mod(np.arctan2(cy, cx) - np.arctan2(cross_y, cross_x), _TWO_PI)
    crossed = (on_edge & (behind <= angle)).any(axis=0)
    hit[candidates] = inside | crossed
    return hit


def median(values: np.ndarray) -> float:
    """The median of a non-empty array, by partition (no full sort)."""
    return _median_of_smallest(values, values.size)


def median_of_lowest(values: np.ndarray, fraction: float) -> float:
    """The median of the lowest `fraction` of a non-empty array (at least one value)."""
    return _median_of_smallest(values, max(1, math.ceil(fraction * values.size)))


def _median_of_smallest(values: np.ndarray, count: int) -> float:
    """The median of the `count` smallest values: their middle order statistics are the
    whole array's, so one partition finds them."""
    half = count // 2
    part = values.copy()
    if count % 2:
        part.partition(half)
        return float(part[half])
    part.partition((half - 1, half))
    return 0.5 * float(part[half - 1] + part[half])
