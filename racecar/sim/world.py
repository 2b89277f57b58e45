"""The world the simulated car drives in, and the exact geometry the simulator's truth comes from.

This module owns the walls (polylines, flattened into one array of segments), the obstacles
(circles that stand, walk along a path, or appear when the car's front comes near), the
reflectance of each (what the simulated lidar needs to know how far it sees them) and the
distances between them and the car: the footprint's clearance to everything (segment–rectangle
and circle–rectangle distance, exact) and the lidar's distance to the followed wall. It knows
nothing about the vehicle's dynamics, the lidar's beams or the control pipeline.

All arrays are float64 in metres; the footprint is an axis-aligned rectangle in the car frame
(origin at the lidar, +x forward, +y left), so the footprint measurements first move the world
into that frame, for many poses at once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Liang–Barsky's slabs, left, right, bottom, top: which coordinate of a segment (x0, y0, x1, y1)
# each one clips, and the sign of its direction in the slab's inequality.
_SLAB_START = (0, 0, 1, 1)
_SLAB_END = (2, 2, 3, 3)
_SLAB_SIGNS = np.array([-1.0, 1.0, -1.0, 1.0])

# A world of more segments than this (a map's outline) is searched by tiles (`World.facing`):
# below it, measuring every segment costs less than choosing them. Tiles are 4 m square: the
# tiles of a 1700 x 1300 cell map at 5 cm take 20 ms or so to sort out, once per radius.
TILED_ABOVE = 200
TILE_M = 4.0
# How far the true distance to the followed wall is first looked for (beyond: everywhere);
# the UST-10LX's white range (10 m), so that one set of tiles serves it and that lidar.
WALL_SEARCH_M = 10.0

# A surface's reflectance unless the scenario says otherwise: the datasheets' white reference
# (Kent paper, about 90 %), so that an unmarked wall is seen as far as the datasheet promises.
DEFAULT_REFLECTANCE = 0.9


@dataclass(frozen=True, slots=True)
class ObstacleSpec:
    """A circular obstacle as a scenario describes it.

    It is absent until the middle of the car's front bumper comes within `appear_within_m` of
    its edge at `center` (infinity: present from the start). With a `path`, it walks from the
    path's first point to its last at `speed_mps` from the moment it is present, then stands.
    `reflectance` (0 to 1, diffuse) decides how far the lidar can see it.
    """

    center: tuple[float, float]
    radius_m: float
    appear_within_m: float = math.inf
    path: tuple[tuple[float, float], ...] = ()
    speed_mps: float = 0.0
    reflectance: float = DEFAULT_REFLECTANCE


class World:
    """Walls and obstacles, the obstacles moved through time by `advance`.

    `wall_reflectances` gives each wall's reflectance (one per polyline); empty, every wall has
    `DEFAULT_REFLECTANCE`. `outlines` are one-sided walls at `DEFAULT_REFLECTANCE` after them:
    closed polylines with free space on their right, as a map's outline is
    (`racecar.sim.grid_map`), seen only from that side (`front_faces`).
    """

    def __init__(self, walls: Sequence[Sequence[tuple[float, float]]],
                 obstacles: Sequence[ObstacleSpec],
                 wall_reflectances: Sequence[float] = (),
                 outlines: Sequence[Sequence[tuple[float, float]]] = ()) -> None:
        per_wall = list(wall_reflectances) or [DEFAULT_REFLECTANCE] * len(walls)
        if len(per_wall) != len(walls):
            raise ValueError(f"{len(per_wall)} reflectances for {len(walls)} walls")
        per_wall += [DEFAULT_REFLECTANCE] * len(outlines)
        walls = [*walls, *outlines]
        segs = [(*a, *b) for line in walls for a, b in zip(line[:-1], line[1:])]
        self.segments = np.array(segs, dtype=np.float64).reshape(-1, 4)
        self.segment_reflectances = np.repeat(np.asarray(per_wall, dtype=np.float64),
                                              [max(len(line) - 1, 0) for line in walls])
        self._edges = self.segments[:, 2:] - self.segments[:, :2]
        self._length2 = np.maximum(np.einsum("ij,ij->i", self._edges, self._edges), 1e-300)
        # The outlines' free side (the right of travel); two-sided walls: 0, seen from anywhere.
        self._one_sided = len(outlines) > 0
        self._free_normals = np.column_stack([self._edges[:, 1], -self._edges[:, 0]])
        self._free_normals[: len(self.segments) - sum(len(o) - 1 for o in outlines)] = 0.0
        self._tiles: dict[float, _Tiles] = {}  # by search radius, built when first asked
        # The last `facing` asked and its answer: the lidar and the wall distance ask the same
        # one for every scan (the same pose, both within the lidar's 10 m white range).
        self._last_facing: tuple[float, float, float, np.ndarray | slice] | None = None
        self.obstacles = tuple(obstacles)
        self.radii = np.array([o.radius_m for o in obstacles], dtype=np.float64)
        self.reflectances = np.array([o.reflectance for o in obstacles], dtype=np.float64)
        self.centers = np.array([o.path[0] if o.path else o.center for o in obstacles],
                                dtype=np.float64).reshape(-1, 2)
        # Presence is decided by the first `advance`, which the runner calls at time 0.
        self.present = np.zeros(len(obstacles), dtype=bool)
        self._walk_start_s = [0.0] * len(obstacles)
        self._paths = [_PathWalker(o.path) if o.path else None for o in obstacles]

    @property
    def circles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centres (N, 2), radii (N,) and reflectances (N,) of the obstacles present now."""
        present = self.present
        return self.centers[present], self.radii[present], self.reflectances[present]

    def advance(self, times_s: np.ndarray, fronts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Move the obstacles through the samples `times_s`, the car's front bumper at `fronts`.

        An obstacle appears at the first sample where the front is within its distance; a
        walking one is then placed along its path. Returns the centres (n, C, 2) and presence
        (n, C) at each sample; the world keeps the last.
        """
        n = len(times_s)
        if not self.obstacles:
            return np.empty((n, 0, 2)), np.empty((n, 0), dtype=bool)
        centers = np.repeat(self.centers[None], n, axis=0)
        present = np.repeat(self.present[None], n, axis=0)
        for i, ob in enumerate(self.obstacles):
            if not self.present[i]:
                gaps = np.hypot(*(fronts - ob.center).T) - ob.radius_m
                within = np.flatnonzero(gaps <= ob.appear_within_m)
                if within.size:
                    present[within[0]:, i] = self.present[i] = True
                    self._walk_start_s[i] = float(times_s[within[0]])
            walker = self._paths[i]
            if walker is not None:
                walked = walker.at(ob.speed_mps * (times_s - self._walk_start_s[i]))
                centers[:, i] = np.where(present[:, i, None], walked, centers[:, i])
        if n:
            self.centers = centers[-1].copy()
        return centers, present

    def facing(self, x_m: float, y_m: float, radius_m: float = math.inf) -> np.ndarray | slice:
        """The segments (indices, or a slice) among which lies the nearest surface within
        `radius_m` of the point (x, y) in free space, in any direction, and some farther.

        Two cuts, both exact: a large world keeps only the segments near the point's tile;
        and of a map's outline only the segments whose free side faces the point, since a
        line from the point to an outline segment's back crosses a front face first, nearer.
        """
        last = self._last_facing
        if last is not None and last[:3] == (x_m, y_m, radius_m):
            return last[3]
        near = self._near(x_m, y_m, radius_m)
        if self._one_sided:
            a, n = self.segments[near, :2], self._free_normals[near]
            front = ((x_m - a[:, 0]) * n[:, 0] + (y_m - a[:, 1]) * n[:, 1]) >= 0.0
            near = front.nonzero()[0] if isinstance(near, slice) else near[front]
        self._last_facing = (x_m, y_m, radius_m, near)
        return near

    def _near(self, x_m: float, y_m: float, radius_m: float) -> np.ndarray | slice:
        """The segments (indices, or a slice) of the tile under (x, y): every segment within
        `radius_m` of the point and some farther; all of them in a small world."""
        if len(self.segments) <= TILED_ABOVE or not math.isfinite(radius_m):
            return slice(None)
        tiles = self._tiles.get(radius_m)
        if tiles is None:
            tiles = self._tiles[radius_m] = _Tiles(self.segments, radius_m)
        return tiles.at(x_m, y_m)

    def clearance_m(self, pose: tuple[float, float, float],
                    x_span: tuple[float, float], half_width: float) -> float:
        """Shortest distance from the footprint at `pose` to any wall or present obstacle now."""
        return float(self.clearances(np.array([pose]), x_span, half_width,
                                     self.centers[None], self.present[None])[0])

    def clearances(self, poses: np.ndarray, x_span: tuple[float, float], half_width: float,
                   centers: np.ndarray, present: np.ndarray) -> np.ndarray:
        """`footprint_clearance` of each pose (K, 3) against this world's walls and the
        obstacles at `centers` (K, C, 2) where `present` (K, C).

        A large world's walls are first cut to the tile under the first pose, which holds
        every segment within `WALL_SEARCH_M` of it: exact whenever the broad phase's reach
        from the nearest of them stays inside that radius (always, but in open space).
        """
        segments, broad = self.segments, None
        near = self._near(poses[0, 0], poses[0, 1], WALL_SEARCH_M)
        if not isinstance(near, slice) and near.size:
            cut = segments[near]
            far = point_segment_distance(poses[0, :2], cut[:, :2], cut[:, 2:])
            reach = broad_phase_reach_m(poses, x_span, half_width)
            if far.min() + reach <= WALL_SEARCH_M:
                segments, broad = cut, (far, reach)
        return footprint_clearance(poses, x_span, half_width, segments, centers, self.radii,
                                   present, broad)

    def wall_distance_m(self, pose: tuple[float, float, float], side: float) -> float:
        """True distance from the lidar to the nearest wall point on one side of the car.

        `side` is +1 for the left and -1 for the right: only the part of each wall in that
        half-plane of the car frame counts, so a wall turning ahead of the car (a corner) enters
        the measurement as it comes alongside. Infinity when no wall is on that side.
        """
        if not len(self.segments):
            return math.inf
        x, y, _ = pose
        near = self._side_distance(pose, side, self.facing(x, y, WALL_SEARCH_M))
        return near if near <= WALL_SEARCH_M else self._side_distance(pose, side,
                                                                       self.facing(x, y))

    def _side_distance(self, pose: tuple[float, float, float], side: float,
                       among: np.ndarray | slice) -> float:
        """`wall_distance_m` among the segments `among`."""
        x, y, heading = pose
        normal = np.array([-side * math.sin(heading), side * math.cos(heading)])  # toward that side
        edges, length2 = self._edges[among], self._length2[among]
        a = self.segments[among, :2] - (x, y)
        # Height of each segment's points above the car's centre line: a.n + t e.n for t in
        # [0, 1]. The part on the followed side is an interval of t; the nearest point of that
        # part is the unconstrained nearest point's t, clipped into the interval (the distance
        # along a line is convex in t).
        height, rate = a @ normal, edges @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            crossing = -height / rate
        lo = np.where(rate > 0.0, np.maximum(crossing, 0.0), 0.0)
        hi = np.where(rate < 0.0, np.minimum(crossing, 1.0), 1.0)
        seen = (lo <= hi) & ((rate != 0.0) | (height >= 0.0))
        t = (-np.einsum("ij,ij->i", a, edges) / length2).clip(lo, hi)
        nearest = a + t[:, None] * edges
        distance = np.hypot(nearest[:, 0], nearest[:, 1])
        return float(np.minimum.reduce(distance, where=seen, initial=math.inf))


_TILES_AT_ONCE = 64


class _Tiles:
    """For each `TILE_M` square over the segments' extent, the segments within `radius_m` of
    some point of it: those within radius + half the tile's diagonal of its centre."""

    def __init__(self, segments: np.ndarray, radius_m: float) -> None:
        points = segments.reshape(-1, 2)
        self._lo = points.min(axis=0)
        self._shape = np.maximum(np.ceil((points.max(axis=0) - self._lo) / TILE_M), 1).astype(int)
        reach = radius_m + TILE_M * math.sqrt(0.5)
        a, b = segments[None, :, :2], segments[None, :, 2:]
        i, j = np.indices(self._shape).reshape(2, -1)
        centres = self._lo + (np.column_stack([i, j]) + 0.5) * TILE_M
        # Tile k's segments are self._segs[self._starts[k]:self._starts[k + 1]].
        segs, counts = [], []
        for k in range(0, len(centres), _TILES_AT_ONCE):  # a few MB of distances at a time
            near = point_segment_distance(centres[k: k + _TILES_AT_ONCE, None], a, b) <= reach
            segs.append(near.nonzero()[1])
            counts.append(near.sum(axis=1))
        self._segs = np.concatenate(segs)
        self._starts = np.concatenate([[0], np.cumsum(np.concatenate(counts))])

    def at(self, x_m: float, y_m: float) -> np.ndarray | slice:
        """The list of the tile under (x, y); every segment (a slice) outside the extent."""
        i = math.floor((x_m - self._lo[0]) / TILE_M)
        j = math.floor((y_m - self._lo[1]) / TILE_M)
        if 0 <= i < self._shape[0] and 0 <= j < self._shape[1]:
            k = i * self._shape[1] + j
            return self._segs[self._starts[k]: self._starts[k + 1]]
        return slice(None)


class _PathWalker:
    """Position at an arc length along a polyline, clamped to its end."""

    def __init__(self, path: Sequence[tuple[float, float]]) -> None:
        self._pts = np.array(path, dtype=np.float64)
        self._cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self._pts, axis=0).T))])

    def at(self, s_m: np.ndarray) -> np.ndarray:
        """(n, 2) positions at arc lengths `s_m` (n,); np.interp clamps to the ends."""
        return np.column_stack([np.interp(s_m, self._cum, self._pts[:, 0]),
                                np.interp(s_m, self._cum, self._pts[:, 1])])


def in_car_frames(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points moved into the car frame of each pose.

    `poses` is (K, 3): x, y, heading. `points` is (M, 2), the same for every pose, or
    (K, M, 2), one set per pose. Returns (K, M, 2).
    """
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    # Row vectors times [[c, -s], [s, c]]: x' = x c + y s, y' = y c - x s, for each pose
    # (filled in place: np.stack costs more than the product itself).
    rotation = np.empty((len(poses), 2, 2))
    rotation[:, 0, 0] = rotation[:, 1, 1] = c
    rotation[:, 0, 1] = -s
    rotation[:, 1, 0] = s
    return (points - poses[:, None, :2]) @ rotation


def footprint_clearance(poses: np.ndarray, x_span: tuple[float, float], half_width: float,
                        segments: np.ndarray, centers: np.ndarray, radii: np.ndarray,
                        present: np.ndarray,
                        broad: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """Clearance (K,) of the footprint at each of K poses to the walls and present circles.

    `segments` (S, 4) are fixed; `centers` (K, C, 2) and `present` (K, C) give the obstacles at
    each pose's time. 0 means touching or overlapping; infinity, nothing in the world.
    `broad`: the broad phase's inputs when the caller has them, each segment's distance (S,)
    from the first pose's lidar and `broad_phase_reach_m`.
    """
    best = np.full(len(poses), np.inf)
    if len(segments):
        # Broad phase, about the first pose's lidar position c: every pose's lidar lies within
        # `path` of c and within `outside` of its footprint (0: inside, as on any car), and no
        # point of a footprint lies farther than `body` from its lidar. A footprint is then
        # within dist(c, s) + path + outside of each segment s, and no nearer than
        # dist(c, s) - path - body: only the segments within 2 path + body + outside of the
        # nearest one's distance can be nearest to any footprint, and only they are measured
        # exactly, pose by pose.
        far, reach = broad if broad is not None else (
            point_segment_distance(poses[0, :2], segments[:, :2], segments[:, 2:]),
            broad_phase_reach_m(poses, x_span, half_width))
        segments = segments[far <= far.min() + reach]
        segs = in_car_frames(poses, segments.reshape(-1, 2)).reshape(len(poses), -1, 4)
        best = segments_box_distance(segs, x_span, half_width).min(axis=1)
    if radii.size:
        gaps = points_box_distance(in_car_frames(poses, centers), x_span, half_width) - radii
        gaps = np.where(present, np.maximum(gaps, 0.0), np.inf)
        best = np.minimum(best, gaps.min(axis=1))
    return best


def broad_phase_reach_m(poses: np.ndarray, x_span: tuple[float, float],
                        half_width: float) -> float:
    """How much farther than the nearest segment to the first pose's lidar a segment may be
    and still be nearest to some pose's footprint (`footprint_clearance`): 2 path + body +
    outside."""
    path = float(np.hypot(*(poses[:, :2] - poses[0, :2]).T).max())
    body = math.hypot(max(-x_span[0], x_span[1]), half_width)
    outside = max(x_span[0], -x_span[1], 0.0)
    return 2.0 * path + body + outside


def points_box_distance(points: np.ndarray, x_span: tuple[float, float],
                        half_width: float) -> np.ndarray:
    """Distance from points (..., 2) to the box x in x_span, |y| <= half_width (0 inside)."""
    dx = np.maximum(np.maximum(x_span[0] - points[..., 0], points[..., 0] - x_span[1]), 0.0)
    dy = np.maximum(np.abs(points[..., 1]) - half_width, 0.0)
    return np.hypot(dx, dy)


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p to segments a-b, all (..., 2) and broadcast together."""
    # Coordinate by coordinate: a sum over an axis of two costs several times the two products.
    abx, aby = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    apx, apy = p[..., 0] - a[..., 0], p[..., 1] - a[..., 1]
    length2 = np.maximum(abx * abx + aby * aby, 1e-300)
    t = ((apx * abx + apy * aby) / length2).clip(0.0, 1.0)
    return np.hypot(apx - t * abx, apy - t * aby)


def segments_box_distance(segments: np.ndarray, x_span: tuple[float, float],
                          half_width: float) -> np.ndarray:
    """Exact distance from each segment (..., 4) to the box (0 where they touch or cross).

    Two disjoint convex shapes are closest at a vertex of one of them, so the distance is the
    least of: the segment's end points to the box, and the box's corners to the segment. A
    segment can only enter the box if it passes within half the box's diagonal of a corner
    (no point of the box is farther from all four), and only then is it clipped against the
    box (Liang–Barsky) to find out.
    """
    x0, x1 = x_span
    corners = np.array([[x0, -half_width], [x0, half_width], [x1, -half_width], [x1, half_width]])
    a, b = segments[..., :2], segments[..., 2:]
    corner_shape = (4,) + (1,) * (segments.ndim - 1) + (2,)
    to_corners = point_segment_distance(corners.reshape(corner_shape), a, b).min(axis=0)
    ends = segments.reshape(segments.shape[:-1] + (2, 2))
    dist = np.minimum(to_corners, points_box_distance(ends, x_span, half_width).min(axis=-1))
    if to_corners.min() > 0.5 * math.hypot(x1 - x0, 2.0 * half_width):
        return dist
    return np.where(_segments_cross_box(segments, x_span, half_width), 0.0, dist)


def _segments_cross_box(segments: np.ndarray, x_span: tuple[float, float],
                        half_width: float) -> np.ndarray:
    """Liang–Barsky: does any part of each segment (..., 4) lie inside the box?"""
    # The four slabs as p * t <= q along the last axis: left, right, bottom, top, that is
    # p = (-dx, dx, -dy, dy) and q = (x - x0, x1 - x, y + w, w - y) from the start (x, y).
    start = segments[..., _SLAB_START]
    p = (segments[..., _SLAB_END] - start) * _SLAB_SIGNS
    q = (start - (x_span[0], x_span[1], -half_width, half_width)) * -_SLAB_SIGNS
    with np.errstate(divide="ignore", invalid="ignore"):
        r = q / p
    parallel_outside = ((p == 0.0) & (q < 0.0)).any(axis=-1)
    t_enter = np.where(p < 0.0, r, 0.0).max(axis=-1)
    t_leave = np.where(p > 0.0, r, 1.0).min(axis=-1)
    return ~parallel_outside & (t_enter <= t_leave)
