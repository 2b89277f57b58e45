"""Where a car can drive on a map: lanes (closed free corridors with a centre line), the
published maps of a folder with theirs, and free-cell tests on an occupancy grid.

A *lane* is a closed centre line and the free width either side of it: a race track's
centre line (f1tenth_racetracks' `NAME_centerline.csv`: x_m, y_m, w_tr_right_m, w_tr_left_m),
or the loop a drawn world is built round (`racecar.sweep.worlds`). A map without a centre line
has no lane; starts on it are drawn on its *corridor cells* instead (`CorridorCells`):

- the clearance of every free cell (the distance to the nearest occupied one, a chamfer
  distance in 3 x 3 steps, within 8 % of the Euclidean one, computed up to `CORRIDOR_HALF_M`);
- a corridor cell is a ridge cell of it (no neighbour clearer: the corridor's middle) whose
  clearance lies in `CORRIDOR_HALF_M` (corridors 1 to 4 m wide);
- its heading is the long axis of the corridor cells within `AXIS_RADIUS` clearances of it
  (the principal axis of their positions: the ridge runs along the corridor), kept only where
  that axis is `ELONGATION` times the short one: along a corridor, not in a room or a
  junction. Ridge cells, not free cells: free space beyond a thin wall (a track drawn as
  lines on white) would make every patch round.

This module reads files and measures grids; it draws no world, no case and runs nothing.
"""

from __future__ import annotations

import glob
import math
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from racecar.errors import ConfigError
from racecar.sim.grid_map import GridMap, load_map
from racecar.sim.vehicle import VehicleParams

# A corridor's half width, m: a lidar at least 0.5 m from every wall (the footprint clear of
# them when it starts), and at most 2 m (a 4 m corridor; wider is a hall, where a wall
# follower started in the middle sees no wall near).
CORRIDOR_HALF_M = (0.5, 2.0)
AXIS_RADIUS = 2.0  # the ridge cells whose long axis is the corridor's: 2 clearances round
ELONGATION = 4.0  # variance along / across: a ridge along a gentle curve gives 10 or more


@dataclass(frozen=True, slots=True)
class Lane:
    """A closed centre line (N, 2), its first point not repeated, and the free width to the
    right and the left of travel along it (N,) each."""

    points: np.ndarray
    right_m: np.ndarray
    left_m: np.ndarray

    @property
    def arc_m(self) -> np.ndarray:
        """(N + 1,) arc length at each point and back at the first."""
        closed = np.vstack([self.points, self.points[:1]])
        return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(closed, axis=0).T))])

    @property
    def length_m(self) -> float:
        return float(self.arc_m[-1])

    def at(self, s_m: float) -> tuple[float, float, float, float, float]:
        """x, y, heading (rad) of travel, and the free width right and left, `s_m` along."""
        arc = self.arc_m
        s = s_m % arc[-1]
        i = min(int(np.searchsorted(arc, s, side="right")) - 1, len(self.points) - 1)
        a, b = self.points[i], self.points[(i + 1) % len(self.points)]
        t = (s - arc[i]) / max(arc[i + 1] - arc[i], 1e-12)
        x, y = a + t * (b - a)
        return (float(x), float(y), math.atan2(b[1] - a[1], b[0] - a[0]),
                float(self.right_m[i]), float(self.left_m[i]))


def read_centerline(path: Path) -> Lane:
    """A centre line file: x_m, y_m, w_tr_right_m, w_tr_left_m a row, `#` comments; a last
    row repeating the first is dropped (the line is closed either way)."""
    try:
        data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    except (OSError, ValueError) as err:
        raise ConfigError(f"{path}: not a centre line (x_m, y_m, w_tr_right_m, w_tr_left_m "
                          f"a row): {str(err).splitlines()[0]}") from None
    if data.shape[1] < 4 or len(data) < 3:
        raise ConfigError(f"{path}: a centre line needs 4 columns (x_m, y_m, w_tr_right_m, "
                          f"w_tr_left_m) and 3 rows or more")
    if np.hypot(*(data[-1, :2] - data[0, :2])) < 1e-6:
        data = data[:-1]
    return Lane(data[:, :2].copy(), data[:, 2].copy(), data[:, 3].copy())


def occupied_at(occupied: np.ndarray, resolution_m: float, origin: tuple[float, float],
                xy: np.ndarray) -> np.ndarray:
    """Whether each point (..., 2) lies in an occupied (or unknown) cell or off the grid, by
    `GridMap`'s convention: row 0 the top."""
    rows, cols = occupied.shape
    c = np.floor((xy[..., 0] - origin[0]) / resolution_m).astype(int)
    r = rows - 1 - np.floor((xy[..., 1] - origin[1]) / resolution_m).astype(int)
    inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
    out = np.ones(xy.shape[:-1], dtype=bool)
    out[inside] = occupied[r[inside], c[inside]]
    return out


def footprint_free(occupied: np.ndarray, resolution_m: float, origin: tuple[float, float],
                   pose: tuple[float, float, float], clear_m: float,
                   car: VehicleParams = VehicleParams()) -> bool:
    """Whether the car's footprint at `pose` (the lidar's x, y, heading), grown by `clear_m`
    on every side, covers free cells only (tested every half cell)."""
    rear, front = car.footprint_x_m
    step = 0.5 * resolution_m
    u = np.arange(rear - clear_m, front + clear_m + step, step)
    v = np.arange(-car.half_width_m - clear_m, car.half_width_m + clear_m + step, step)
    uu, vv = np.meshgrid(u, v)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    xy = np.stack([pose[0] + c * uu - s * vv, pose[1] + s * uu + c * vv], axis=-1)
    return not occupied_at(occupied, resolution_m, origin, xy).any()


@dataclass(frozen=True, slots=True)
class CorridorCells:
    """A map's corridor cells (`corridor_cells`): where, and their clearance, in metres."""

    x_m: np.ndarray
    y_m: np.ndarray
    clearance_m: np.ndarray


def clearance_grid(occupied: np.ndarray, resolution_m: float, up_to_m: float) -> np.ndarray:
    """Each cell's chamfer distance (m) to the nearest occupied cell (0 on one), exact to
    within 8 % and computed up to `up_to_m` (farther cells get at least that)."""
    far = up_to_m / resolution_m + 2.0
    d = np.where(occupied, 0.0, far).astype(np.float32)
    steps = [(dr, dc, math.hypot(dr, dc)) for dr in (-1, 0, 1) for dc in (-1, 0, 1)
             if dr or dc]
    for _ in range(math.ceil(far)):
        padded = np.pad(d, 1, constant_values=0.0)  # off the grid is occupied
        new = d
        for dr, dc, cost in steps:
            shifted = padded[1 + dr: 1 + dr + d.shape[0], 1 + dc: 1 + dc + d.shape[1]]
            new = np.minimum(new, shifted + cost)
        if np.array_equal(new, d):
            break
        d = new
    return d * resolution_m


def corridor_cells(grid: GridMap) -> CorridorCells:
    """The ridge cells of the map's clearance whose clearance is a corridor's half width
    (the module docstring's method)."""
    d = clearance_grid(grid.occupied, grid.resolution_m, CORRIDOR_HALF_M[1] + grid.resolution_m)
    padded = np.pad(d, 1, constant_values=0.0)
    rows, cols = d.shape
    neighbours = np.max([padded[1 + dr: 1 + dr + rows, 1 + dc: 1 + dc + cols]
                         for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc], axis=0)
    # Half a cell of slack: on a curved or slanting corridor the chamfer distance's ridge
    # steps between cells, and a cell on a slope always has a neighbour most of a cell higher.
    ridge = ((d >= neighbours - 0.5 * grid.resolution_m) & (d >= CORRIDOR_HALF_M[0])
             & (d <= CORRIDOR_HALF_M[1]))
    r, c = np.nonzero(ridge)
    res = grid.resolution_m
    return CorridorCells(grid.origin[0] + (c + 0.5) * res,
                         grid.origin[1] + (rows - 1 - r + 0.5) * res, d[r, c].astype(float))


def corridor_axis(cells: CorridorCells, i: int) -> float | None:
    """The heading (rad, one of its two directions) of the corridor through corridor cell
    `i`: the long axis of the corridor cells within AXIS_RADIUS clearances of it; None where
    they are not ELONGATION times longer than wide (a room, a junction)."""
    dx, dy = cells.x_m - cells.x_m[i], cells.y_m - cells.y_m[i]
    keep = np.hypot(dx, dy) <= AXIS_RADIUS * cells.clearance_m[i]
    if np.count_nonzero(keep) < 5:
        return None
    values, vectors = np.linalg.eigh(np.cov(np.vstack([dx[keep], dy[keep]])))
    if values[1] < ELONGATION * max(values[0], 1e-12):
        return None
    return math.atan2(vectors[1, 1], vectors[0, 1])


@dataclass(frozen=True, slots=True)
class PublishedMap:
    """A map of a folder the user named: the grid, and its lane (a centre line beside it)
    or else its corridor cells."""

    yaml: Path
    grid: GridMap
    lane: Lane | None
    corridors: CorridorCells | None


def centerline_of(yaml: Path) -> Path:
    """f1tenth_racetracks' centre line beside a map: NAME_map.yaml -> NAME_centerline.csv."""
    return yaml.with_name(f"{map_name(yaml)}_centerline.csv")


def map_name(yaml: Path) -> str:
    """A map's name: NAME of NAME_map.yaml (f1tenth_racetracks'), else the file's stem."""
    return yaml.stem.removesuffix("_map")


def find_maps(folder: Path, need_centerline: bool = False, names: Collection[str] = (),
              limit: int | None = None) -> tuple[list[PublishedMap], list[str]]:
    """Every map YAML under `folder` (sorted by path), read, with its lane or corridor cells;
    and one line for each that could not be used, saying why. `need_centerline`: only the
    maps with a centre line (the others are listed as skipped); `names`: only the maps of
    these names (`map_name`), the others not read; `limit`: the first that many usable ones."""
    if not folder.is_dir():
        raise ConfigError(f"{folder}: no such folder")
    maps: list[PublishedMap] = []
    problems: list[str] = []
    # glob, not Path.rglob: it follows links to folders (a folder of links to some tracks).
    for yaml in sorted(Path(p) for p in glob.glob(str(folder / "**" / "*.yaml"), recursive=True)):
        if (names and map_name(yaml) not in names) or (limit is not None and len(maps) >= limit):
            continue
        line = centerline_of(yaml)
        if need_centerline and not line.is_file():
            problems.append(f"{yaml}: skipped: no {line.name} beside it")
            continue
        try:
            grid = load_map(str(yaml.resolve()), Path("/"))
            lane = read_centerline(line) if line.is_file() else None
        except ConfigError as err:
            problems.append(f"{yaml}: skipped: {err}")
            continue
        cells = None if lane is not None else corridor_cells(grid)
        if cells is not None and not cells.x_m.size:
            problems.append(f"{yaml}: skipped: no corridor 1-4 m wide found")
            continue
        maps.append(PublishedMap(yaml.resolve(), grid, lane, cells))
    return maps, problems
