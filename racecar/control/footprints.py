"""The car's rectangles as the gate and the follower use them, from the config.

`car_footprint` is the bare car; `gate_footprint` adds the gate's cushions (the side one never
wider than a fraction of the gap the task asks for); `cushion_depth` says how deep points lie in
the cushions, and `relaxed_box` shrinks them to what is already inside; `pose_after_arc` is
where the lidar is after a distance along an arc, and `swept_path_mask` what a box touches
along an arc then straight ahead. Pure numpy.
"""

from __future__ import annotations

import math

import numpy as np

from racecar.config import Config
from racecar.control.geometry import Footprint, swept_mask


def car_footprint(config: Config) -> Footprint:
    """The car's bare rectangle, with no cushion."""
    car = config.car
    return Footprint(car.front_m, car.rear_m, car.half_width_m, car.rear_axle_m, car.wheelbase_m)


def cushion_depth(x: np.ndarray, y: np.ndarray, car: Footprint, side_m: float,
                  front_m: float) -> np.ndarray:
    """Each point's depth in the cushions: the least fraction f for which `car` expanded by
    f x `side_m` at the sides and rear and f x `front_m` ahead contains it (< 1: inside the
    cushions, <= 0: inside the car itself; NaN for NaN points)."""
    side, front = max(side_m, 1e-9), max(front_m, 1e-9)
    depth: np.ndarray = np.maximum(np.maximum((x - car.front_m) / front, (-car.rear_m - x) / side),
                                   (np.abs(y) - car.half_width_m) / side)
    return depth


def pose_after_arc(box: Footprint, steering_rad: float,
                   distance_m: float) -> tuple[float, float, float]:
    """The lidar's pose (x, y, heading) in the current lidar frame once the rear axle's centre
    has travelled `distance_m` along the arc of `steering_rad` (kinematic bicycle)."""
    k = box.curvature(steering_rad)
    turn = k * distance_m
    if abs(turn) < 1e-9:
        return distance_m, 0.0, turn
    rear_x = -box.rear_axle_m + math.sin(turn) / k
    rear_y = (1.0 - math.cos(turn)) / k
    return (rear_x + box.rear_axle_m * math.cos(turn), rear_y + box.rear_axle_m * math.sin(turn),
            turn)


def gate_footprint(config: Config) -> Footprint:
    """The car's rectangle with the gate's cushions.

    The side cushion is at most `side_margin_gap_fraction` of the gap the task itself asks for
    between the car's side and the wall it follows (desired distance - half width): a cushion
    wider than that gap would make the gate refuse the very path the task sets.
    """
    car, cfg = config.car, config.safety
    gap = max(config.drive.desired_distance_m - car.half_width_m, 0.0)
    side = min(cfg.footprint_margin_m, cfg.side_margin_gap_fraction * gap)
    return car_footprint(config).expanded(side, cfg.footprint_front_margin_m)


def relaxed_box(x: np.ndarray, y: np.ndarray, car: Footprint, box: Footprint,
                tolerance_m: float) -> Footprint:
    """`box` (the bare `car` with its cushions), or, when points are already inside the
    cushions, the car with cushions shrunk to end `tolerance_m` short of the deepest one: the
    box a car may move with and get no closer to what is beside it than it already is (the
    gate's `cushion_no_closer` at rest). A point inside the bare car leaves no cushion."""
    side = box.half_width_m - car.half_width_m
    front = box.front_m - car.front_m
    depth = cushion_depth(x, y, car, side, front)
    deepest = float(np.nanmin(depth, initial=np.inf))
    if not deepest < 1.0:
        return box
    return car.expanded(min(side, max(deepest * side - tolerance_m, 0.0)),
                        min(front, max(deepest * front - tolerance_m, 0.0)))


def swept_path_mask(x: np.ndarray, y: np.ndarray, box: Footprint, steering_rad: float,
                    arc_m: float, then_m: float | None = None,
                    then_steering_rad: float = 0.0) -> np.ndarray:
    """The points `box` touches along the arc of `steering_rad` for `arc_m`, then (unless
    `then_m` is None) along the arc of `then_steering_rad` (straight ahead by default) for
    `then_m` more: a car that steers, then straightens or turns away."""
    mask = swept_mask(x, y, box, steering_rad, arc_m)
    if then_m is not None:
        lx, ly, turn = pose_after_arc(box, steering_rad, arc_m)
        c, s = math.cos(turn), math.sin(turn)
        dx, dy = x - lx, y - ly
        mask |= swept_mask(c * dx + s * dy, c * dy - s * dx, box, then_steering_rad, then_m)
    return mask
