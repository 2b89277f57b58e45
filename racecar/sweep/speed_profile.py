"""How far a car could get along a lane in a given time: the physics bound of the progress
figures.

The bound drives the lane's centre line (`racecar.sweep.lanes.Lane`) from rest at a point, in
one direction, lap after lap: at each point no faster than the cruise speed nor than
sqrt(a_lat / |curvature|) (the config's `[speed] max_lateral_accel_mps2`, the limit the wall
follower itself keeps), speeding up at no more than the car's acceleration limit and slowing
down at no more than its braking limit (the simulator's `VehicleParams`), which gives the
fastest speed profile along the line (the forward and backward passes of a point-mass profile,
here as running minima). The distance that profile covers in the duration is the bound.

It is a bound for a car on the centre line: it leaves out the speed's first-order lag and the
actuation delay (both only lower what a car covers), and a car on another line takes its
corners at another radius. The curvature is the heading's change over `CURVATURE_WINDOW_M` of
line, so a centre line given as points (f1tenth_racetracks': every 0.3-0.5 m) or a drawn
world's square corner counts as the turn it makes over a metre, not as a kink.

This module is arithmetic only: it reads no file and runs nothing.
"""

from __future__ import annotations

import math

import numpy as np

from racecar.sweep.lanes import Lane

STEP_M = 0.05  # the profile's spacing along the line
# The curvature's window: the heading's change over this much line. Long enough to smooth a
# polyline's corners (centre lines sampled every 0.5 m), short enough to keep a 1 m hairpin.
CURVATURE_WINDOW_M = 1.0


def _resampled(lane: Lane, start_m: float, forward: bool, length_m: float) -> np.ndarray:
    """(n, 2) points every STEP_M along the lane from `start_m`, forward or backward, for
    `length_m` (laps repeated as needed)."""
    arc = lane.arc_m
    closed = np.vstack([lane.points, lane.points[:1]])
    s = start_m + (1.0 if forward else -1.0) * np.arange(0.0, length_m + STEP_M, STEP_M)
    s = np.mod(s, arc[-1])
    return np.column_stack([np.interp(s, arc, closed[:, 0]), np.interp(s, arc, closed[:, 1])])


def curvature(points: np.ndarray) -> np.ndarray:
    """(n,) |curvature| (1/m) of a line sampled every STEP_M: the change of heading over
    CURVATURE_WINDOW_M about each point (ends: over what there is)."""
    d = np.diff(points, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    heading = np.concatenate([heading, heading[-1:]])
    half = max(1, round(0.5 * CURVATURE_WINDOW_M / STEP_M))
    n = len(heading)
    ahead = heading[np.minimum(np.arange(n) + half, n - 1)]
    behind = heading[np.maximum(np.arange(n) - half, 0)]
    span = STEP_M * (np.minimum(np.arange(n) + half, n - 1) - np.maximum(np.arange(n) - half, 0))
    return np.abs(ahead - behind) / np.maximum(span, STEP_M)


def speed_profile(kappa: np.ndarray, cruise_mps: float, lateral_mps2: float,
                  accel_mps2: float, decel_mps2: float) -> np.ndarray:
    """(n,) the fastest speeds at points STEP_M apart with curvatures `kappa`, from rest at
    the first: v^2 <= v_max^2, v_i^2 <= v_j^2 + 2 a (s_i - s_j) behind, + 2 b (s_j - s_i)
    ahead. Each pass is a running minimum of v_max_j^2 -+ 2 a s_j, so no loop is needed."""
    s = STEP_M * np.arange(len(kappa))
    with np.errstate(divide="ignore"):
        v_max2 = np.minimum(cruise_mps**2, lateral_mps2 / kappa)
    v_max2[0] = 0.0  # at rest at the start
    v2 = 2.0 * accel_mps2 * s + np.minimum.accumulate(v_max2 - 2.0 * accel_mps2 * s)
    back = v2 + 2.0 * decel_mps2 * s
    v2 = np.minimum(v2, np.minimum.accumulate(back[::-1])[::-1] - 2.0 * decel_mps2 * s)
    return np.sqrt(np.maximum(v2, 0.0))


def distance_bound_m(lane: Lane, start_m: float, forward: bool, cruise_mps: float,
                     duration_s: float, lateral_mps2: float, accel_mps2: float,
                     decel_mps2: float) -> float:
    """The most distance a car covers in `duration_s` along `lane` from rest at `start_m`
    (the module docstring's profile)."""
    # No car covers more than cruise x duration; a little more line leaves the braking ahead
    # of that point in the profile.
    length = cruise_mps * duration_s + cruise_mps**2 / (2.0 * decel_mps2) + CURVATURE_WINDOW_M
    points = _resampled(lane, start_m, forward, length)
    v = speed_profile(curvature(points), cruise_mps, lateral_mps2, accel_mps2, decel_mps2)
    dt = 2.0 * STEP_M / np.maximum(v[1:] + v[:-1], 1e-9)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return float(np.interp(duration_s, t, STEP_M * np.arange(len(v))))
