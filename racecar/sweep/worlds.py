"""The progress family's worlds, drawn by code: occupancy grids of buildings and race tracks
with what makes a wall follower park in real ones.

Three kinds, each drawn from a generator (`draw_world`), every one a closed loop, so that a
way on always exists (at worst backwards, out of a pocket):

- **corridor**: a rectangular loop of corridor 1.5-3 m wide round a block; along its sides,
  on either wall: doors (0.9-1.6 m) into rooms (3-5 m by 3-4 m, behind a 0.2 m wall),
  recesses (0.6-2 m long, 0.2-0.5 m deep), pillars (one to three columns 0.2-0.5 m wide
  standing 0.15-0.4 m out of the wall) and steps (the wall stepping in or out by 0.3-0.8 m for
  2-5 m, the corridor never narrower than 1.2 m).
- **pocket**: the same loop with one to three dead-end pockets off its walls, 1-1.8 m wide and
  1.5-3 m deep: narrower than the car needs to turn round (`u_turn_width_m`: 2.22 m for the
  simulated car), so from a pocket's end the way on is backwards.
- **track**: a closed race track 1.8-3 m wide: a stadium (two hairpins), or a serpentine of
  three hairpins with a return round its end; each hairpin of 1-3 m centre-line radius, the
  legs on either side of one at least 0.2 m of wall apart (a thin dividing wall, as on
  F1TENTH's Berlin track, when the radius is the least the width allows).

Each world knows its lane (the closed centre line of its loop and the free width either side,
`racecar.sweep.lanes.Lane`) and its features (what, where, how big), so that starts can be
drawn along the lane and the place a car parked named. Cells are 5 cm (the F1TENTH tracks').
This module draws grids and writes them (`racecar.sim.grid_map.save_map`); it draws no case
and runs nothing (`racecar.sweep.progress`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from racecar.sim.grid_map import save_map
from racecar.sim.vehicle import VehicleParams
from racecar.sweep.lanes import Lane

RES_M = 0.05
WORLD_KINDS = ("corridor", "pocket", "track")
WALL_M = 0.2  # a wall between a corridor and a room
MIN_CORRIDOR_M = 1.2  # a step or a pillar never leaves less: the car (0.28 m) and 0.46 m a side
CORNER_CLEAR_M = 1.2  # features keep this far from a loop's corner (and rooms from each other)
POCKET_WIDTH_M = (1.0, 1.8)  # below u_turn_width_m of the simulated car (2.22 m)
TRACK_WIDTH_M = (1.8, 3.0)
HAIRPIN_RADIUS_M = (1.0, 3.0)
DIVIDER_M = 0.2  # the least wall between the legs of a hairpin: 4 cells


@dataclass(frozen=True, slots=True)
class Feature:
    """Something a world has, for naming where a car parked: what, where, how big (a door's
    or pocket's width, a recess's or step's depth, a pillar's protrusion, a hairpin's or
    corner's centre-line radius, 0 for a square corner) and which way it lies: from the
    corridor into a wall's feature (a pillar: out of the wall), from a hairpin's centre to its
    apex (NaN for a square corner)."""

    name: str
    x_m: float
    y_m: float
    size_m: float
    toward_rad: float = math.nan


@dataclass(frozen=True, slots=True)
class DrawnWorld:
    """A drawn world: the grid (rows, cols; row 0 the top, as `GridMap.occupied`), where it
    lies, its lane and its features."""

    kind: str
    occupied: np.ndarray
    resolution_m: float
    origin: tuple[float, float]
    lane: Lane
    features: tuple[Feature, ...]

    def save(self, yaml_path: Path) -> Path:
        """Write it as a map_server map (a PNG and its YAML)."""
        return save_map(yaml_path, self.occupied, self.resolution_m, self.origin, ".png")


def u_turn_width_m(car: VehicleParams = VehicleParams()) -> float:
    """The narrowest strip the car turns round in at full lock, in one sweep: from its inner
    side at the start to the farthest reach of its outer front corner, the turning radius of
    the rear axle plus that corner's radius plus half the car."""
    radius = car.wheelbase_m / math.tan(car.max_steering_rad)
    front = car.lidar_ahead_of_rear_axle_m + car.bumper_ahead_of_lidar_m
    return radius + math.hypot(radius + car.half_width_m, front) + car.half_width_m


class _Canvas:
    """An occupancy raster over a box, all occupied to begin with; row 0 at the bottom while
    drawing (`grid` turns it the map's way up)."""

    def __init__(self, x0: float, x1: float, y0: float, y1: float) -> None:
        self.x0, self.y0 = float(x0), float(y0)
        self.cells = np.ones((math.ceil((y1 - y0) / RES_M), math.ceil((x1 - x0) / RES_M)),
                             dtype=bool)

    def _span(self, lo: float, hi: float, start: float, n: int) -> slice:
        """The cells whose centres lie in [lo, hi]."""
        return slice(max(0, math.ceil((lo - start) / RES_M - 0.5)),
                     min(n, math.floor((hi - start) / RES_M - 0.5) + 1))

    def box(self, box: tuple[float, float, float, float], occupied: bool) -> None:
        x0, x1, y0, y1 = box
        rows, cols = self.cells.shape
        self.cells[self._span(y0, y1, self.y0, rows), self._span(x0, x1, self.x0, cols)] = occupied

    def free_within(self, points: np.ndarray, radius: float) -> None:
        """Free every cell whose centre lies within `radius` of one of `points` (n, 2)."""
        rows, cols = self.cells.shape
        for x, y in points:
            r, c = self._span(y - radius, y + radius, self.y0, rows), \
                self._span(x - radius, x + radius, self.x0, cols)
            cy = self.y0 + (np.arange(r.start, r.stop) + 0.5) * RES_M
            cx = self.x0 + (np.arange(c.start, c.stop) + 0.5) * RES_M
            near = np.hypot(cx[None, :] - x, cy[:, None] - y) <= radius
            self.cells[r, c] &= ~near

    def grid(self) -> tuple[np.ndarray, tuple[float, float]]:
        return self.cells[::-1].copy(), (self.x0, self.y0)


def _uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


# --- the corridor loop and what its walls have ------------------------------------------

@dataclass(frozen=True, slots=True)
class _Side:
    """One side of the loop, in its own frame: u along the side (the loop's direction of
    travel, counter-clockwise), v across it, outward; the corridor spans |v| <= w / 2, the
    outer wall's face at v = w / 2, the inner one's at -w / 2."""

    centre: tuple[float, float]
    along: tuple[float, float]
    out: tuple[float, float]
    half_m: float  # half the side's centre-line length
    rooms_inside: bool  # the block is deep enough behind this side's inner wall for rooms

    def point(self, u: float, v: float) -> tuple[float, float]:
        return (self.centre[0] + u * self.along[0] + v * self.out[0],
                self.centre[1] + u * self.along[1] + v * self.out[1])

    def box(self, u0: float, u1: float, v0: float, v1: float) -> tuple[float, float, float, float]:
        corners = [self.point(u, v) for u in (u0, u1) for v in (v0, v1)]
        xs, ys = [c[0] for c in corners], [c[1] for c in corners]
        return (min(xs), max(xs), min(ys), max(ys))


class _Loop:
    """A rectangular corridor loop being drawn: its canvas, sides, width and features."""

    ROOM_REACH_M = 5.0  # the canvas reaches this far beyond the outer wall: rooms fit in it

    def __init__(self, rng: np.random.Generator) -> None:
        self.width = w = _uniform(rng, 1.5, 3.0)
        self.lx, self.ly = lx, ly = _uniform(rng, 16.0, 26.0), _uniform(rng, 10.0, 16.0)
        ax, ay = lx / 2 + w / 2, ly / 2 + w / 2  # the outer walls' faces
        reach = self.ROOM_REACH_M + 1.0
        self.canvas = _Canvas(-ax - reach, ax + reach, -ay - reach, ay + reach)
        self.canvas.box((-ax, ax, -ay, ay), False)
        bx, by = lx / 2 - w / 2, ly / 2 - w / 2  # the block's half sizes
        self.canvas.box((-bx, bx, -by, by), True)
        # The deepest room behind an inner wall of a long side, rooms from both long sides
        # and three walls in the block's depth.
        self.inner_room_m = (ly - w - 3.0 * WALL_M) / 2.0
        self.sides = (_Side((0.0, -ly / 2), (1.0, 0.0), (0.0, -1.0), lx / 2, True),
                      _Side((lx / 2, 0.0), (0.0, 1.0), (1.0, 0.0), ly / 2, False),
                      _Side((0.0, ly / 2), (-1.0, 0.0), (0.0, 1.0), lx / 2, True),
                      _Side((-lx / 2, 0.0), (0.0, -1.0), (-1.0, 0.0), ly / 2, False))
        self.features = [Feature("corner", sx * lx / 2, sy * ly / 2, 0.0)
                         for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]

    def usable(self, side: _Side) -> tuple[float, float]:
        """The stretch of a side's u that features may use."""
        edge = side.half_m - self.width / 2 - CORNER_CLEAR_M
        return (-edge, edge)

    def lane(self) -> Lane:
        """The loop's centre line, counter-clockwise from the bottom-left corner."""
        hx, hy = self.lx / 2, self.ly / 2
        corners = np.array([(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy)])
        points = np.concatenate([
            np.linspace(a, b, max(2, math.ceil(np.hypot(*(b - a)) / 0.1)), endpoint=False)
            for a, b in zip(corners[:-1], corners[1:], strict=True)])
        half = np.full(len(points), self.width / 2)
        return Lane(points, half, half.copy())

    def mark(self, name: str, side: _Side, u: float, v: float, size: float, s: float) -> None:
        """A feature of wall `s` (+1 outer, -1 inner) at (u, v), lying into that wall."""
        x, y = side.point(u, v)
        toward = math.atan2(s * side.out[1], s * side.out[0])
        self.features.append(Feature(name, round(x, 3), round(y, 3), round(size, 3),
                                     round(toward, 4)))

    def world(self, kind: str) -> DrawnWorld:
        occupied, origin = self.canvas.grid()
        return DrawnWorld(kind, occupied, RES_M, origin, self.lane(), tuple(self.features))


def _wall(side: _Side, w: float, s: float, depth_lo: float, depth_hi: float
          ) -> tuple[float, float]:
    """The v range from `depth_lo` to `depth_hi` behind the face of wall `s` (+1 outer, -1
    inner; negative depths: in front of it, in the corridor)."""
    a, b = s * (w / 2 + depth_lo), s * (w / 2 + depth_hi)
    return (min(a, b), max(a, b))


def _door(loop: _Loop, rng: np.random.Generator, side: _Side, s: float, u: float) -> float:
    """A door in wall `s` at `u` into a room behind it; returns the u the room ends at."""
    w = loop.width
    depth = _uniform(rng, 3.0, 4.0) if s > 0 else min(_uniform(rng, 3.0, 4.0), loop.inner_room_m)
    length, door = _uniform(rng, 3.0, 5.0), _uniform(rng, 0.9, 1.6)
    at = u + _uniform(rng, 0.3, length - door - 0.3)
    loop.canvas.box(side.box(at, at + door, *_wall(side, w, s, -0.01, WALL_M + 0.01)), False)
    loop.canvas.box(side.box(u, u + length, *_wall(side, w, s, WALL_M, WALL_M + depth)), False)
    loop.mark("door", side, at + door / 2, s * w / 2, door, s)
    return u + length


def _recess(loop: _Loop, rng: np.random.Generator, side: _Side, s: float, u: float) -> float:
    length, depth = _uniform(rng, 0.6, 2.0), _uniform(rng, 0.2, 0.5)
    loop.canvas.box(side.box(u, u + length, *_wall(side, loop.width, s, -0.01, depth)), False)
    loop.mark("recess", side, u + length / 2, s * loop.width / 2, depth, s)
    return u + length


def _pillars(loop: _Loop, rng: np.random.Generator, side: _Side, s: float, u: float) -> float:
    """One to three columns standing out of wall `s`, 1.5-3 m apart."""
    w = loop.width
    width = _uniform(rng, 0.2, 0.5)
    out = _uniform(rng, 0.15, min(0.4, w - MIN_CORRIDOR_M))
    for k in range(int(rng.integers(1, 4))):
        if k:
            u += _uniform(rng, 1.5, 3.0)
        loop.canvas.box(side.box(u, u + width, *_wall(side, w, s, -out, 0.01)), True)
        loop.mark("pillar", side, u + width / 2, s * (w / 2 - out), out, -s)
        u += width
    return u


def _step(loop: _Loop, rng: np.random.Generator, side: _Side, s: float, u: float) -> float:
    """The wall stepping in (into the corridor, never below MIN_CORRIDOR_M) or out by 0.3-0.8 m
    for 2-5 m."""
    w = loop.width
    length = _uniform(rng, 2.0, 5.0)
    inward = w - MIN_CORRIDOR_M >= 0.3 and rng.random() < 0.5
    depth = _uniform(rng, 0.3, min(0.8, w - MIN_CORRIDOR_M) if inward else 0.8)
    if inward:
        loop.canvas.box(side.box(u, u + length, *_wall(side, w, s, -depth, 0.01)), True)
    else:
        loop.canvas.box(side.box(u, u + length, *_wall(side, w, s, -0.01, depth)), False)
    for end in (u, u + length):  # a car going either way meets one end first
        loop.mark("step_in" if inward else "step_out", side, end, s * w / 2, depth, s)
    return u + length


def _pocket(loop: _Loop, rng: np.random.Generator, side: _Side, s: float, u: float) -> float:
    """A dead-end pocket off wall `s`: too narrow to turn round in."""
    width = _uniform(rng, *POCKET_WIDTH_M)
    deepest = 3.0 if s > 0 else min(3.0, loop.inner_room_m)
    depth = _uniform(rng, 1.5, deepest)
    loop.canvas.box(side.box(u, u + width, *_wall(side, loop.width, s, -0.01, depth)), False)
    loop.mark("pocket", side, u + width / 2, s * loop.width / 2, width, s)
    return u + width


Drawer = Callable[[_Loop, np.random.Generator, _Side, float, float], float]
_WALL_FEATURES: tuple[Drawer, ...] = (_door, _recess, _pillars, _step)
_LONGEST_M = {_door: 5.0, _recess: 2.0, _pillars: 7.5, _step: 5.0}  # along the side, at most


def _furnish(loop: _Loop, rng: np.random.Generator, side: _Side,
             drawers: tuple[Drawer, ...], gap_m: tuple[float, float]) -> None:
    """Features along a side, one after another over both walls, `gap_m` apart; a room only
    behind an inner wall with room for it."""
    u, end = loop.usable(side)
    u += _uniform(rng, 0.0, gap_m[1])
    while True:
        fits = [d for d in drawers if u + _LONGEST_M[d] <= end]
        if not fits:
            return
        draw = fits[int(rng.integers(len(fits)))]
        s = 1.0 if rng.random() < 0.5 else -1.0
        if draw is _door and s < 0 and not (side.rooms_inside and loop.inner_room_m >= 3.0):
            s = 1.0
        u = draw(loop, rng, side, s, u) + _uniform(rng, *gap_m)


def corridor_world(rng: np.random.Generator) -> DrawnWorld:
    loop = _Loop(rng)
    for side in loop.sides:
        _furnish(loop, rng, side, _WALL_FEATURES, (1.0, 4.0))
    return loop.world("corridor")


def pocket_world(rng: np.random.Generator) -> DrawnWorld:
    loop = _Loop(rng)
    count = int(rng.integers(1, 4))
    for k in rng.permutation(len(loop.sides))[:count]:
        side = loop.sides[int(k)]
        lo, hi = loop.usable(side)
        s = 1.0 if rng.random() < 0.5 else -1.0
        _pocket(loop, rng, side, s, _uniform(rng, lo, hi - POCKET_WIDTH_M[1]))
    return loop.world("pocket")


# --- the track --------------------------------------------------------------------------

class _Pen:
    """A centre line drawn as straights and arcs from (0, 0) heading +x, a point every
    quarter cell."""

    STEP_M = RES_M / 4

    def __init__(self) -> None:
        self.x = self.y = self.heading = 0.0
        self.points: list[tuple[float, float]] = [(0.0, 0.0)]

    def straight(self, length: float) -> None:
        n = max(1, math.ceil(length / self.STEP_M))
        for k in range(1, n + 1):
            self.points.append((self.x + length * k / n * math.cos(self.heading),
                                self.y + length * k / n * math.sin(self.heading)))
        self.x, self.y = self.points[-1]

    def arc(self, radius: float, turn: float) -> tuple[float, float, float]:
        """A turn by `turn` rad (positive left) on `radius`; returns its centre and the
        direction from there to the arc's middle."""
        side = 1.0 if turn > 0 else -1.0
        cx = self.x - side * radius * math.sin(self.heading)
        cy = self.y + side * radius * math.cos(self.heading)
        start = math.atan2(self.y - cy, self.x - cx)
        n = max(1, math.ceil(abs(turn) * radius / self.STEP_M))
        for k in range(1, n + 1):
            a = start + turn * k / n
            self.points.append((cx + radius * math.cos(a), cy + radius * math.sin(a)))
        self.x, self.y = self.points[-1]
        self.heading += turn
        return cx, cy, math.remainder(start + turn / 2, 2 * math.pi)


def track_world(rng: np.random.Generator) -> DrawnWorld:
    w = _uniform(rng, *TRACK_WIDTH_M)
    least = max(HAIRPIN_RADIUS_M[0], (w + DIVIDER_M) / 2)

    def radius() -> float:
        return _uniform(rng, least, HAIRPIN_RADIUS_M[1])

    length = _uniform(rng, 6.0, 14.0)
    pen, features = _Pen(), []
    if rng.random() < 1.0 / 3.0:  # a stadium: both ends the same hairpin
        r = radius()
        for _ in range(2):
            pen.straight(length)
            features.append(("hairpin", pen.arc(r, math.pi), r))
    else:  # a serpentine: left, right and left hairpins, then back round the far end
        r = [radius() for _ in range(3)]
        for k in range(3):
            pen.straight(length)
            features.append(("hairpin", pen.arc(r[k], math.pi if k != 1 else -math.pi), r[k]))
        pen.straight(length)
        # The return's corners clear the right-hand hairpin's outside by a divider.
        corner = r[1] + w + DIVIDER_M
        features.append(("corner", pen.arc(corner, math.pi / 2), corner))
        pen.straight(pen.y - corner)
        features.append(("corner", pen.arc(corner, math.pi / 2), corner))
    points = np.array(pen.points[:-1])  # the last point is the first again
    margin = w / 2 + 1.0
    canvas = _Canvas(points[:, 0].min() - margin, points[:, 0].max() + margin,
                     points[:, 1].min() - margin, points[:, 1].max() + margin)
    canvas.free_within(points[:: 2], w / 2)  # every half cell: the edge true to a tenth of one
    occupied, origin = canvas.grid()
    every = points[:: round(0.1 / _Pen.STEP_M)]
    half = np.full(len(every), w / 2)
    return DrawnWorld("track", occupied, RES_M, origin, Lane(every, half, half.copy()),
                      tuple(Feature(name, round(c[0], 3), round(c[1], 3), round(size, 3),
                                    round(c[2], 4)) for name, c, size in features))


DRAWERS: dict[str, Callable[[np.random.Generator], DrawnWorld]] = {
    "corridor": corridor_world, "pocket": pocket_world, "track": track_world}


def draw_world(kind: str, rng: np.random.Generator) -> DrawnWorld:
    """A world of `kind` (one of WORLD_KINDS) drawn from `rng`."""
    return DRAWERS[kind](rng)
