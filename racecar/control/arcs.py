"""How far the car can drive along each of a set of arcs before its rectangle touches a point.

`arc_clearance_m` is the swept-footprint test of `racecar.control.geometry.swept_mask` turned
round: instead of "does this box, driven this far along this arc, touch any point?", it answers
"how far can it be driven along each arc before it touches the first one?", for many arcs at
once. It is what the dynamic window (`racecar.control.window`) ranks arcs by, and what the
gate's backward test uses (`reversed_box`): a car backing up along an arc is, about its rear
axle, a car driving forward along the same circle with its rectangle mirrored.

The geometry is `swept_mask`'s: rotation about the turning centre keeps a point's radius, so a
point is first touched when its backwards orbit, relative to the car, crosses an edge of the
rectangle (or at once, when it starts inside). A nearly straight arc is a straight strip.
Pure numpy, no state.
"""

from __future__ import annotations

import math

import numpy as np

from racecar.control.geometry import Footprint

_STRAIGHT_CURVATURE = 1e-4  # 1/m: below this an arc is a straight strip (a radius over 10 km)
_TWO_PI = 2.0 * math.pi


def reversed_box(box: Footprint) -> Footprint:
    """`box` mirrored about its rear axle, for backing up: in the frame this returns (the origin
    at the rear axle, x pointing backwards), backing up along an arc is driving forward along
    the same circle, with the same steering. Pair it with `reversed_points`."""
    return Footprint(max(box.rear_m - box.rear_axle_m, 0.0), box.rear_axle_m + box.front_m,
                     box.half_width_m, 0.0, box.wheelbase_m)


def reversed_points(x: np.ndarray, rear_axle_m: float) -> np.ndarray:
    """The points' x in `reversed_box`'s frame (their y is unchanged)."""
    return -(x + rear_axle_m)


def arc_clearance_m(x: np.ndarray, y: np.ndarray, box: Footprint, steering_rad: np.ndarray,
                    limit_m: float) -> np.ndarray:
    """For each steering angle, the distance the rear axle's centre can travel forward along
    that arc before `box` touches one of the points (0: one is inside it already), at most
    `limit_m`. NaN points are never touched.

    Args:
        x, y: points in the lidar frame (m), any shape; only finite ones count.
        box: the car's rectangle, with any cushion.
        steering_rad: the arcs, as steering angles (rad, left positive), a 1-d array.
        limit_m: how far to look (m, > 0); an arc clear that far reports `limit_m`.

    Returns:
        An array of `steering_rad`'s shape (m).
    """
    steering = np.asarray(steering_rad, dtype=np.float64)
    out = np.full(steering.shape, float(limit_m))
    px, py = np.ravel(x), np.ravel(y)
    keep = np.isfinite(px) & np.isfinite(py)
    # A point farther from the lidar than the box's farthest corner plus the longest path any
    # part of the box runs (a chord is never longer than its arc) can never be touched.
    corner = math.hypot(max(box.front_m, box.rear_m), box.half_width_m)
    far = math.hypot(box.rear_axle_m + max(box.front_m, box.rear_m), box.half_width_m)
    reach = corner + limit_m * (1.0 + far / max(_min_radius(box, steering), 1e-9))
    keep &= px * px + py * py <= reach * reach
    px, py = px[keep], py[keep]
    if px.size == 0:
        return out
    curvature = np.tan(steering) / box.wheelbase_m
    straight = np.abs(curvature) < _STRAIGHT_CURVATURE
    if straight.any():
        out[straight] = _straight_clearance(px, py, box, curvature[straight], limit_m)
    turning = ~straight
    if turning.any():
        out[turning] = _turning_clearance(px, py, box, curvature[turning], limit_m)
    return out


def _min_radius(box: Footprint, steering: np.ndarray) -> float:
    curvature = float(np.abs(np.tan(steering)).max(initial=0.0)) / box.wheelbase_m
    return 1.0 / curvature if curvature > 0.0 else math.inf


def _straight_clearance(x: np.ndarray, y: np.ndarray, box: Footprint, curvature: np.ndarray,
                        limit_m: float) -> np.ndarray:
    """Nearly straight arcs: the strip ahead, widened as `swept_mask` widens it (the arc leaves
    the strip by at most k s^2 / 2, and the box's turn k s moves its far corners by k s times
    the box's length), so the distance is never overstated."""
    k = float(np.abs(curvature).max())
    widen = k * limit_m * (0.5 * limit_m + box.front_m + box.rear_m)
    in_strip = (np.abs(y) <= box.half_width_m + widen) & (x >= -box.rear_m)
    if not in_strip.any():
        return np.full(curvature.shape, limit_m)
    nearest = float(np.maximum(x[in_strip] - box.front_m, 0.0).min())
    return np.full(curvature.shape, min(nearest, limit_m))


def _turning_clearance(x: np.ndarray, y: np.ndarray, box: Footprint, curvature: np.ndarray,
                       limit_m: float) -> np.ndarray:
    """Arcs that turn: per arc, about its turning centre, mirrored so each turns left (the box
    is symmetric about the centre line), the least rotation that brings an edge of the box to
    a point, times the radius. Only the (arc, point) pairs whose radius lies within the box's
    radii, and whose angle the box can reach within `limit_m`, are worked out."""
    radius = 1.0 / np.abs(curvature)  # (arcs,)
    px = x + box.rear_axle_m
    x_lo, x_hi = box.rear_axle_m - box.rear_m, box.rear_axle_m + box.front_m
    w = box.half_width_m
    # Each arc's pairs: a point's radius about the centre must lie between the box's nearest
    # and farthest radii (the box lies below the centre, x in [x_lo, x_hi]).
    py_all = np.where((curvature > 0.0)[:, None], y[None, :] - radius[:, None],
                      -radius[:, None] - y[None, :])
    rho2_all = px[None, :] ** 2 + py_all ** 2
    near_x = min(max(0.0, x_lo), x_hi)
    near_y = np.minimum(np.maximum(0.0, -radius - w), -radius + w)
    lo2 = near_x * near_x + near_y * near_y
    hi2 = max(x_lo * x_lo, x_hi * x_hi) + (radius + w) ** 2
    arc_i, pt_i = ((rho2_all >= lo2[:, None]) & (rho2_all <= hi2[:, None])).nonzero()
    out = np.full(curvature.shape, float(limit_m))
    if arc_i.size == 0:
        return out
    r = radius[arc_i]
    cx, cy, rho2 = px[pt_i], py_all[arc_i, pt_i], rho2_all[arc_i, pt_i]
    y_lo, y_hi = -r - w, -r + w
    inside = (cx >= x_lo) & (cx <= x_hi) & (cy >= y_lo) & (cy <= y_hi)
    phi = np.arctan2(cy, cx)
    best = np.where(inside, 0.0, np.inf)
    # Horizontal edges y = y_e cross the point's circle at x = +-sqrt(rho^2 - y_e^2), at the
    # angles a and pi - a (a = atan2(y_e, root)); vertical edges x = x_e at y = +-sqrt(rho^2 -
    # x_e^2), at the angles b and -b. Each crossing on its edge is a candidate contact.
    for y_e in (y_lo, y_hi):
        real = rho2 >= y_e * y_e
        root = np.sqrt(np.maximum(rho2 - y_e * y_e, 0.0))
        a = np.arctan2(y_e, root)
        for cross_x, angle in ((root, a), (-root, np.pi - a)):
            on = real & (cross_x >= x_lo) & (cross_x <= x_hi)
            best = np.where(on, np.minimum(best, np.mod(phi - angle, _TWO_PI)), best)
    for x_e in (x_lo, x_hi):
        real = rho2 >= x_e * x_e
        root = np.sqrt(np.maximum(rho2 - x_e * x_e, 0.0))
        b = np.arctan2(root, x_e)
        for cross_y, angle in ((root, b), (-root, -b)):
            on = real & (cross_y >= y_lo) & (cross_y <= y_hi)
            best = np.where(on, np.minimum(best, np.mod(phi - angle, _TWO_PI)), best)
    distance = best * r
    np.minimum.at(out, arc_i, distance)
    return np.minimum(out, limit_m)
