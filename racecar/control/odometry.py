"""Where the car has been, by dead reckoning, and what it saw there: for backing up.

`Odometry` integrates the kinematic bicycle about the rear axle from the speed (the VESC's
measured speed while fresh, else the speed last commanded) and the steering last commanded,
reached no faster than the servo slews, step by step on the scans' timestamps. Over the few
metres a recovery looks back, that is good to a few centimetres: the wheels' slip is what it
leaves out. (Without the slew, a many-point turn, which flips the lock at every leg, drifted:
the servo takes 0.18 s over a flip, and integrated as if the wheels were there at once, two
legs put a wall remembered beside the car 14 cm inside where it was, and every way back was
judged blocked: 6 of 590 progress runs parked for good in pockets.)

`ScanMemory` keeps what the scans saw along the last `memory_m` driven (a snapshot every
10 cm, every other beam, with the odometry's pose then). The lidar sees 270 degrees: the
sector behind the car is never in a scan, but it was in front of the car a moment ago.
`behind()` hands those points back in the current lidar frame, for the gate's test of a
backward command, and `known_free()` says which ground a scan saw through, now or then. What
the memory cannot know is anything that moved into that sector since: a person stepping
behind the car is invisible until the rear sides see them. That is why a recovery backs up
only along the path it just drove, a bounded distance, at walking pace.

Pure numpy; time comes in as the scans' timestamps.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from racecar.control.geometry import Footprint, ScanPoints

# A snapshot at every place this far from the others, of every this many beams: the memory
# is for walls and furniture the car passed, not for detail.
_STEP_M = 0.1
_BEAM_STEP = 2
# What is remembered behind the car is handed back one point per cell this wide.
_CELL_M = 0.02
# The scan's own edge beams see that far: remembered points begin a little outside them.
_FOV_EDGE_RAD = math.radians(1.0)
# A point counts as seen through only this much short of where its beam ended.
_SEEN_MARGIN_M = 0.05
# The longest gap between two steps that is integrated (a restart, lost scans: the car may
# have gone anywhere meanwhile, and the memory is cleared).
_MAX_GAP_S = 0.5


class Odometry:
    """The lidar's pose (x, y, heading) in a frame fixed where the car started (m, rad), and
    the distances driven forward and backward since then."""

    def __init__(self, wheelbase_m: float, rear_axle_m: float,
                 steering_rate_radps: float = math.inf) -> None:
        self._wheelbase_m = wheelbase_m
        self._rear_axle_m = rear_axle_m
        self._rate_radps = steering_rate_radps
        self._wheels: float | None = None  # where the servo has got to (rad)
        self._rear = (0.0, 0.0, 0.0)  # the rear axle's centre and the heading
        self._time_s: float | None = None
        self.forward_m = 0.0
        self.backward_m = 0.0
        self.jumped = False  # the last update spanned a gap too long to integrate

    @property
    def pose(self) -> tuple[float, float, float]:
        """The lidar's pose: ahead of the rear axle by `rear_axle_m`."""
        x, y, heading = self._rear
        a = self._rear_axle_m
        return (x + a * math.cos(heading), y + a * math.sin(heading), heading)

    def update(self, time_s: float, speed_mps: float, steering_rad: float) -> None:
        """Advance to `time_s` at `speed_mps` (negative: backing up), the wheels turning toward
        `steering_rad` no faster than the servo slews (`steering_rate_radps`)."""
        last, self._time_s = self._time_s, time_s
        self.jumped = last is None or not 0.0 <= time_s - last <= _MAX_GAP_S
        wheels = self._wheels
        if self.jumped or last is None or wheels is None:
            self._wheels = steering_rad
            return
        step = self._rate_radps * (time_s - last)
        self._wheels = min(max(steering_rad, wheels - step), wheels + step)
        s = speed_mps * (time_s - last)
        if s == 0.0:
            return
        x, y, heading = self._rear
        # The step's mean steering (the servo slews at a constant rate, if at all).
        turn = s * math.tan(0.5 * (wheels + self._wheels)) / self._wheelbase_m
        if abs(turn) < 1e-9:
            x, y = x + s * math.cos(heading), y + s * math.sin(heading)
        else:  # along the arc: exact for a constant speed and steering over the step
            radius = s / turn
            x += radius * (math.sin(heading + turn) - math.sin(heading))
            y -= radius * (math.cos(heading + turn) - math.cos(heading))
        self._rear = (x, y, heading + turn)
        if s > 0.0:
            self.forward_m += s
        else:
            self.backward_m -= s


class ScanMemory:
    """What the car saw along the last `memory_m` it drove: a snapshot at every place
    `_STEP_M` from the others, each the lidar's pose then (in the odometry frame), its usable
    points as the lidar saw them and how far each beam reached (every other beam)."""

    def __init__(self, memory_m: float) -> None:
        self._memory_m = memory_m
        size = max(1, math.ceil(memory_m / _STEP_M)) if memory_m > 0.0 else 1
        # (the lidar's pose, its points in its own frame then, each beam's reach); by travel,
        # not time: a car that waited before backing up still knows its way back. Kept as the
        # scan saw them: only a step backwards asks for them in the odometry frame.
        self._snapshots: deque[tuple[tuple[float, float, float], np.ndarray, np.ndarray,
                                     np.ndarray]] = deque(maxlen=size)
        self._angles: np.ndarray | None = None  # the remembered beams' angles (every other)

    def clear(self) -> None:
        self._snapshots.clear()
        self._angles = None

    def remember(self, points: ScanPoints, pose: tuple[float, float, float]) -> None:
        """Keep this scan if the car has moved on from the last snapshot."""
        if self._memory_m <= 0.0:
            return
        # A place already remembered is not remembered again: backing and turning to and fro
        # in a recovery must not push the way the car came out of the memory.
        snaps = self._snapshots
        if snaps and math.dist(snaps[-1][0][:2], pose[:2]) < _STEP_M:
            return  # the common case, checked first: still near the last snapshot
        if any(math.dist(snap[0][:2], pose[:2]) < _STEP_M for snap in snaps):
            return
        angles = points.angles[::_BEAM_STEP]
        if self._angles is None or self._angles.shape != angles.shape:
            self._snapshots.clear()  # another lidar's beams (a reconfigured sensor)
            self._angles = angles
        x, y = points.x[::_BEAM_STEP], points.y[::_BEAM_STEP]
        keep = np.isfinite(x)
        self._snapshots.append((pose, x[keep], y[keep], _reach(points, _BEAM_STEP)))

    def behind(self, pose: tuple[float, float, float], field_of_view: tuple[float, float],
               car: Footprint) -> tuple[np.ndarray, np.ndarray]:
        """The remembered points the scan cannot see, in the lidar frame at `pose`: those
        outside its `field_of_view` (lowest, highest angle) whose place the car does not
        occupy now. Within the field of view the scan itself says what is there; a point
        inside the bare `car` is dead reckoning's error, not an obstacle (the car is there)."""
        if not self._snapshots:
            return np.empty(0), np.empty(0)
        world = [_out_of(*snap[:3]) for snap in self._snapshots]
        x, y = _into(pose, np.concatenate([w[0] for w in world]),
                     np.concatenate([w[1] for w in world]))
        bearing = np.arctan2(y, x)
        lo, hi = field_of_view
        unseen = (bearing < lo - _FOV_EDGE_RAD) | (bearing > hi + _FOV_EDGE_RAD)
        unseen &= ~_inside(car, x, y)
        # The snapshots overlap: one point per cell of a fine grid is as good and far fewer.
        x, y = x[unseen], y[unseen]
        cells = np.round(x / _CELL_M).astype(np.int64) * (1 << 32) + np.round(y / _CELL_M).astype(np.int64)
        _, first = np.unique(cells, return_index=True)
        return x[first], y[first]

    def known_free(self, x: np.ndarray, y: np.ndarray, pose: tuple[float, float, float],
                   points: ScanPoints, car: Footprint) -> np.ndarray:
        """Which of the points (the lidar frame at `pose`) are known to be free: seen through
        by the scan now or by a remembered one (nearer than the beams about them reached:
        their range, or the detection range for no echo), or inside the bare `car` at one of
        the snapshots' poses (the car was there). Everything else is unknown, which a
        recovery treats as blocked."""
        known = _seen_through(x, y, points.angles, _reach(points))
        if not self._snapshots or self._angles is None:
            return known
        wx, wy = _out_of(pose, x, y)
        for snap_pose, _, _, reach in self._snapshots:
            lx, ly = _into(snap_pose, wx, wy)
            known |= _inside(car, lx, ly) | _seen_through(lx, ly, self._angles, reach)
        return known


def _into(pose: tuple[float, float, float], wx: np.ndarray,
          wy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Odometry-frame points in the frame of the lidar at `pose`."""
    px, py, heading = pose
    c, s = math.cos(heading), math.sin(heading)
    dx, dy = wx - px, wy - py
    return c * dx + s * dy, c * dy - s * dx


def _out_of(pose: tuple[float, float, float], x: np.ndarray,
            y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points in the frame of the lidar at `pose`, in the odometry frame (`_into` undone)."""
    px, py, heading = pose
    c, s = math.cos(heading), math.sin(heading)
    return px + c * x - s * y, py + s * x + c * y


def _inside(car: Footprint, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    inside: np.ndarray = (x >= -car.rear_m) & (x <= car.front_m) & (np.abs(y) <= car.half_width_m)
    return inside


def _reach(points: ScanPoints, every: int = 1) -> np.ndarray:
    """How far each beam (of `every`) saw free: its range, the detection range for no echo,
    else 0."""
    reach: np.ndarray = np.where(points.usable[::every], points.r[::every],
                                 np.where(points.no_echo[::every], points.detection_range_m, 0.0))
    return reach


def _seen_through(x: np.ndarray, y: np.ndarray, angles: np.ndarray,
                  reach: np.ndarray) -> np.ndarray:
    """The points a beam passed beyond: within the beams' angles, nearer than the least reach
    of the beam nearest their bearing and its two neighbours (less a few cm)."""
    if angles.size < 2:
        return np.zeros(np.shape(x), dtype=bool)
    reach = np.minimum(np.minimum(reach, np.roll(reach, 1)), np.roll(reach, -1))
    bearing = np.arctan2(y, x)
    beam = np.clip(np.searchsorted(angles, bearing), 0, angles.size - 1)
    inside = (bearing >= angles[0]) & (bearing <= angles[-1])
    seen: np.ndarray = inside & (np.hypot(x, y) < reach[beam] - _SEEN_MARGIN_M)
    return seen
