"""Occupancy-grid maps (ROS `map_server` files) as worlds: reading, validating, outlining.

This module owns reading a map YAML and its image by the `map_server` rules, and turning the
grid into what the rest of the simulator already measures exactly: wall polylines. It does not
cast rays, move the car or measure clearances (`racecar.sim.lidar`, `racecar.sim.world` do,
on the polylines). `save_map` writes a map_server pair (a PGM and its YAML) from a grid, for
the tests and the benchmark that draw their own maps.

The rules (ROS `map_server`, `image_loader`): the YAML names `image` (relative to the YAML),
`resolution` (m per cell), `origin` [x, y, yaw] (the world pose of the image's lower-left
corner), `negate`, `occupied_thresh`, `free_thresh` and `mode`. A pixel's value v (the mean of
its colour channels, alpha ignored) gives p = (255 - v) / 255, or v / 255 with `negate`;
p > occupied_thresh is occupied, p < free_thresh free, anything between unknown. The image's
first row is the map's top (largest y).

Choices of this simulator (docs/simulator.md, "Worlds from maps"):

- Unknown cells, and everything outside the image, count as occupied: the car may not drive
  into them and the lidar sees them as a surface. Conservative: a gap in a map is not a way out.
- `origin`'s yaw must be 0: `map_server` passes it on but most of ROS ignores it, and a map
  rotated under the car's pose would silently disagree with every tool that draws the map.
- `mode` `trinary` (the default) and `scale` read the same here (an unknown or in-between cell
  is occupied either way); `raw` is rejected, its values are not occupancy probabilities.
- The walls are the outline of the occupied cells (their edges, between an occupied and a free
  cell), simplified to within a cell (`_simplify_closed`): a straight wall of any length is
  one segment, a diagonal staircase a line through its middle. Ray casting against these few segments with the
  existing caster measured faster than sphere tracing a distance transform in numpy
  (docs/design/choices.md#maps-as-outlines).
"""

from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from racecar.errors import ConfigError, install_hint

# The YAML keys of a map_server map, and the defaults map_server gives the optional ones.
_REQUIRED = ("image", "resolution", "origin")
_DEFAULTS: dict[str, Any] = {"negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196,
                             "mode": "trinary"}
_MODES = ("trinary", "scale")
# How far the simplified outline may stray from the cells' edges, in cells.
SIMPLIFY_CELLS = 1.0


@dataclass(frozen=True, slots=True)
class GridMap:
    """A loaded map: the occupied cells (unknown included), where they are, and their outline.

    `occupied` is (rows, cols), row 0 the image's top; cell (r, c) spans x from
    origin_x + c * resolution and y from origin_y + (rows - 1 - r) * resolution, one cell wide.
    `walls` are the outline's closed polylines in metres, world frame.
    """

    path: str  # as the scenario gave it
    file: Path  # the YAML, resolved
    sha256: str  # of the YAML's bytes then the image's: which grid the run drove on
    image: Path
    resolution_m: float
    origin: tuple[float, float]
    occupied: np.ndarray
    walls: tuple[tuple[tuple[float, float], ...], ...]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """left, right, bottom, top in metres (for drawing the image)."""
        rows, cols = self.occupied.shape
        x0, y0 = self.origin
        return (x0, x0 + cols * self.resolution_m, y0, y0 + rows * self.resolution_m)

    def is_occupied(self, x_m: float, y_m: float) -> bool:
        """Whether the point lies in an occupied or unknown cell, or outside the image."""
        rows, cols = self.occupied.shape
        c = math.floor((x_m - self.origin[0]) / self.resolution_m)
        r = rows - 1 - math.floor((y_m - self.origin[1]) / self.resolution_m)
        return not (0 <= r < rows and 0 <= c < cols) or bool(self.occupied[r, c])


def load_map(path: str, base: Path) -> GridMap:
    """Read the map YAML `path` (relative to `base`, or absolute) and its image.

    Every failure is a ConfigError naming `map`, the file and the key.
    """
    file = (base / path).resolve()
    where = f"map: {path}"
    try:
        import yaml
        from PIL import Image
    except ImportError:
        raise ConfigError(f"{where}: maps need Pillow and PyYAML "
                          f"({install_hint('maps')})") from None
    try:
        text = file.read_bytes()
        doc = yaml.safe_load(text.decode("utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{where}: no such file") from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise ConfigError(f"{where}: not a readable YAML file: "
                          f"{str(err).splitlines()[0]}") from None
    keys = _check_keys(doc, where)
    image = file.parent / keys["image"]
    try:
        data = image.read_bytes()
        with Image.open(image) as img:
            values = _pixel_values(img, where)
    except FileNotFoundError:
        raise ConfigError(f"{where}: image: {keys['image']}: no such file") from None
    except OSError as err:
        raise ConfigError(f"{where}: image: {keys['image']}: not a readable image: {err}") from None
    p = values / 255.0 if keys["negate"] else (255.0 - values) / 255.0
    occupied = ~(p < keys["free_thresh"])  # occupied and unknown alike
    res = keys["resolution"]
    origin = (keys["origin"][0], keys["origin"][1])
    return GridMap(path=path, file=file, sha256=hashlib.sha256(text + data).hexdigest(), image=image,
                   resolution_m=res, origin=origin, occupied=occupied,
                   walls=outline(occupied, res, origin))


def save_map(yaml_path: Path, occupied: np.ndarray, resolution_m: float,
             origin: tuple[float, float], image_suffix: str = ".pgm") -> Path:
    """Write `occupied` (rows, cols; row 0 the top) as a trinary image (0 occupied, 254 free)
    beside `yaml_path`, and the YAML naming it. Returns `yaml_path`. The image is a PGM, as
    map_server's own maps are, or with `image_suffix` ".png" a PNG: a tenth of the bytes or
    less, for the sweep's hundreds of drawn worlds."""
    from PIL import Image

    image = yaml_path.with_suffix(image_suffix)
    Image.fromarray(np.where(occupied, 0, 254).astype(np.uint8), mode="L").save(image)
    yaml_path.write_text(f"image: {image.name}\nresolution: {resolution_m!r}\n"
                         f"origin: [{origin[0]!r}, {origin[1]!r}, 0.0]\nnegate: 0\n"
                         "occupied_thresh: 0.65\nfree_thresh: 0.196\n", encoding="utf-8")
    return yaml_path


def _check_keys(doc: Any, where: str) -> dict[str, Any]:
    """The YAML's keys, validated, with map_server's defaults filled in."""
    if not isinstance(doc, dict):
        raise ConfigError(f"{where}: must be a YAML mapping of map_server keys")
    known = (*_REQUIRED, *_DEFAULTS)
    for key in doc:
        if key not in known:
            raise ConfigError(f"{where}: {key}: unknown key (known: {', '.join(sorted(known))})")
    for key in _REQUIRED:
        if key not in doc:
            raise ConfigError(f"{where}: {key}: required")
    keys = {**_DEFAULTS, **doc}
    if not isinstance(keys["image"], str) or not keys["image"]:
        raise ConfigError(f"{where}: image: must be a file name")
    if not _number(keys["resolution"]) or not keys["resolution"] > 0.0:
        raise ConfigError(f"{where}: resolution = {keys['resolution']!r}: must be a number > 0 "
                          "(m per cell)")
    origin = keys["origin"]
    if not isinstance(origin, list) or len(origin) != 3 or not all(map(_number, origin)):
        raise ConfigError(f"{where}: origin = {origin!r}: must be [x m, y m, yaw rad]")
    if origin[2] != 0:
        raise ConfigError(f"{where}: origin: yaw = {origin[2]!r}: only 0 is supported "
                          "(map_server passes it on, most of ROS ignores it)")
    if keys["negate"] not in (0, 1) or isinstance(keys["negate"], float):
        raise ConfigError(f"{where}: negate = {keys['negate']!r}: must be 0 or 1")
    for key in ("occupied_thresh", "free_thresh"):
        if not _number(keys[key]) or not 0.0 <= keys[key] <= 1.0:
            raise ConfigError(f"{where}: {key} = {keys[key]!r}: must be a number from 0 to 1")
    if keys["free_thresh"] > keys["occupied_thresh"]:
        raise ConfigError(f"{where}: free_thresh = {keys['free_thresh']!r}: must not exceed "
                          f"occupied_thresh = {keys['occupied_thresh']!r}")
    if keys["mode"] not in _MODES:
        raise ConfigError(f"{where}: mode = {keys['mode']!r}: must be one of {', '.join(_MODES)}")
    return keys


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _pixel_values(img: Any, where: str) -> np.ndarray:
    """(rows, cols) float values 0-255: the mean of the colour channels, as map_server takes."""
    if img.mode in ("L", "P", "1", "LA", "RGB", "RGBA"):
        rgb = img.convert("L" if img.mode in ("L", "1", "LA") else "RGB")
        values = np.asarray(rgb, dtype=np.float64)
        return values.mean(axis=2) if values.ndim == 3 else values
    raise ConfigError(f"{where}: image: mode {img.mode} (16-bit or float) is not an 8-bit map")


def outline(occupied: np.ndarray, resolution_m: float,
            origin: tuple[float, float]) -> tuple[tuple[tuple[float, float], ...], ...]:
    """The outline of the occupied cells as closed polylines in metres, simplified.

    The grid is first ringed with occupied cells (outside the image counts as occupied), so
    every outline is a closed loop between an occupied and a free cell.
    """
    grid = np.pad(np.asarray(occupied, dtype=bool)[::-1], 1, constant_values=True)  # row k = +y
    loops = _edge_loops(grid)
    # Corner k of the padded grid lies at origin + (k - 1) * resolution.
    out = []
    for loop in loops:
        pts = _simplify_closed(_drop_collinear(loop), SIMPLIFY_CELLS)
        world = (pts - 1.0) * resolution_m + origin
        out.append(tuple((float(x), float(y)) for x, y in world))
    return tuple(out)


def _edge_loops(grid: np.ndarray) -> list[np.ndarray]:
    """The boundary edges between occupied and free cells of `grid` (row k spans y in [k, k+1])
    chained into closed loops of corner points (x, y), occupied on the left of travel."""
    ky, kx = np.nonzero(grid[1:] != grid[:-1])  # horizontal edges at y = ky + 1
    up = grid[ky + 1, kx]  # the cell above is occupied: travel +x
    h_from = np.column_stack([np.where(up, kx, kx + 1), ky + 1])
    h_to = np.column_stack([np.where(up, kx + 1, kx), ky + 1])
    vy, vx = np.nonzero(grid[:, 1:] != grid[:, :-1])  # vertical edges at x = vx + 1
    left = grid[vy, vx]  # the cell to the left is occupied: travel +y
    v_from = np.column_stack([vx + 1, np.where(left, vy, vy + 1)])
    v_to = np.column_stack([vx + 1, np.where(left, vy + 1, vy)])
    starts = np.concatenate([h_from, v_from]).tolist()
    ends = np.concatenate([h_to, v_to]).tolist()
    # A corner where two occupied cells touch diagonally has two edges leaving it; taking the
    # left turn keeps the two cells' outlines apart (each loop stays simple).
    leaving: dict[tuple[int, int], list[int]] = {}
    for i, s in enumerate(starts):
        leaving.setdefault((s[0], s[1]), []).append(i)
    used = [False] * len(starts)
    loops = []
    for first in range(len(starts)):
        if used[first]:
            continue
        points, edge = [], first
        while not used[edge]:
            used[edge] = True
            points.append(starts[edge])
            here = (ends[edge][0], ends[edge][1])
            choices = [e for e in leaving[here] if not used[e]]
            if not choices:
                break
            heading = (ends[edge][0] - starts[edge][0], ends[edge][1] - starts[edge][1])
            edge = max(choices, key=lambda e: _turn(heading, starts[e], ends[e]))
        points.append(points[0])
        loops.append(np.array(points, dtype=np.float64))
    return loops


def _turn(heading: tuple[int, int], start: list[int], end: list[int]) -> int:
    """+1 for a left turn from `heading` onto the edge start-end, -1 for a right, 0 straight."""
    dx, dy = end[0] - start[0], end[1] - start[1]
    return heading[0] * dy - heading[1] * dx


def _drop_collinear(loop: np.ndarray) -> np.ndarray:
    """The closed loop (first point repeated last) without its points on a straight run, the
    first point included: the loop then starts at a corner, which simplifying keeps."""
    d = np.diff(loop, axis=0)
    turn = np.any(d != np.roll(d, 1, axis=0), axis=1)  # point i: edge i-1 to edge i
    corners = loop[:-1][turn]
    return np.concatenate([corners, corners[:1]])


def _simplify_closed(loop: np.ndarray, tolerance: float) -> np.ndarray:
    """A closed loop (first point repeated last) simplified: Douglas-Peucker picks the corners
    (on each half, split at the point farthest from the first), then each stretch between two
    corners is replaced by the straight line fitted through its points, and the corners moved
    to where neighbouring lines cross. Douglas-Peucker alone keeps points of the staircase,
    whose chords all lie on one side of a curved wall (0.2 to 0.5 cells out on a ring track);
    the fitted lines run through the middle of the staircase instead. Points exactly on a
    line (any axis-aligned wall) are fitted exactly, so a rectangle's outline is unchanged."""
    if len(loop) <= 4:
        return loop
    far = int(np.argmax(np.hypot(*(loop - loop[0]).T)))
    corners = np.concatenate([_simplify(loop[: far + 1], tolerance)[:-1],
                              far + _simplify(loop[far:], tolerance)])
    lines = []
    for a, b in itertools.pairwise(corners):
        stretch = loop[a: b + 1]
        centre = stretch.mean(axis=0)
        lines.append((centre, np.linalg.svd(stretch - centre)[2][0]))
    out = loop[corners].copy()
    for k in range(len(lines)):
        (c1, d1), (c2, d2) = lines[k - 1], lines[k]
        cross = d1[0] * d2[1] - d1[1] * d2[0]
        if abs(cross) > 1e-3:  # not parallel: the crossing, unless it lies off the corner
            s1 = ((c2[0] - c1[0]) * d2[1] - (c2[1] - c1[1]) * d2[0]) / cross
            crossing = c1 + s1 * d1
            if math.hypot(*(crossing - out[k])) <= 2.0 * tolerance:
                out[k] = crossing
    out[-1] = out[0]
    return out


def _simplify(line: np.ndarray, tolerance: float) -> np.ndarray:
    """Douglas-Peucker: the indices of the fewest points whose polyline stays within
    `tolerance` of all of them."""
    keep = np.zeros(len(line), dtype=bool)
    keep[[0, -1]] = True
    stack = [(0, len(line) - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        a, b = line[i], line[j]
        ab = b - a
        rel = line[i + 1: j] - a
        length = math.hypot(*ab)
        dist = (np.abs(rel[:, 0] * ab[1] - rel[:, 1] * ab[0]) / length if length > 0.0
                else np.hypot(*rel.T))
        k = int(np.argmax(dist))
        if dist[k] > tolerance:
            keep[i + 1 + k] = True
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return np.flatnonzero(keep)
