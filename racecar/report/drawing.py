"""The figures of `racecar report --plot`: per run, the distance to the wall and the commands
over time, the path from above (with the map under it when the run was on one) and the scan at
each stop, with the car's footprint, the path the gate swept and every beam by class.

Writes PNG files only; matplotlib (the `plot` extra) is imported when a figure is drawn.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from drivers.types import Beam
from racecar.config import parse_config
from racecar.control.footprints import car_footprint, gate_footprint, pose_after_arc
from racecar.control.geometry import Footprint
from racecar.errors import ConfigError
from racecar.report.reading import Run, StopEvent, score, stop_events

# How many stops `--plot` draws the scan of, per run: the first ones, which explain the rest.
MAX_STOP_SCANS = 6
# Half the width of the view around the car in those figures, m.
STOP_VIEW_M = 3.0


def plot_run(run: Run, folder: Path) -> list[Path]:
    """Draw one run's figures into `folder`; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")  # files only: no display needed, none assumed
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    stem = run.path.stem
    start = run.start_s
    stops = stop_events(run)
    written: list[Path] = []

    def save(fig: Any, name: str) -> None:
        path = folder / f"{stem}-{name}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    def shade_stops(ax: Any) -> None:
        end = max([c[0] for c in run.cmd], default=start) - start
        for i, e in enumerate(stops):
            ax.axvspan(e.start_s, e.start_s + (e.duration_s if e.duration_s is not None
                                                else end - e.start_s),
                       color="tab:red", alpha=0.15, label="stop" if i == 0 else None)

    if run.wall or run.truth:
        fig, ax = plt.subplots(figsize=(9, 4))
        if run.truth:
            tr = np.asarray(run.truth)
            ax.plot(tr[:, 0] - start, tr[:, 4], color="tab:blue", label="true distance")
        if run.wall:
            w = np.asarray(run.wall)
            ax.plot(w[:, 0] - start, w[:, 1], ".", ms=2, color="tab:orange", label="wall estimate")
        if run.desired_m is not None:
            ax.axhline(run.desired_m, color="k", ls="--", lw=1, label="desired")
        shade_stops(ax)
        value, _err, source = score(run)
        ax.set_title(f"{stem}: distance to the wall"
                     + (f" (score {value:.4f}, {source})" if value is not None else ""))
        ax.set_xlabel("time (s)")
        ax.set_ylabel("distance (m)")
        ax.legend(loc="best")
        ax.grid(alpha=0.3)
        save(fig, "distance")

    if run.cmd:
        c = np.asarray([(t, v, s) for t, v, s, *_ in run.cmd])
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
        ax1.plot(c[:, 0] - start, c[:, 1], color="tab:green")
        ax1.set_ylabel("speed (m/s)")
        ax2.plot(c[:, 0] - start, np.degrees(c[:, 2]), color="tab:purple")
        ax2.set_ylabel("steering (deg)")
        ax2.set_xlabel("time (s)")
        for ax in (ax1, ax2):
            shade_stops(ax)
            ax.grid(alpha=0.3)
        ax1.set_title(f"{stem}: commands sent (red: stopped)")
        save(fig, "commands")

    if run.truth:
        tr = np.asarray(run.truth)
        fig, ax = plt.subplots(figsize=(7, 7))
        ax.plot(tr[:, 1], tr[:, 2], color="tab:blue", label="lidar path")
        ax.plot(tr[0, 1], tr[0, 2], "o", color="tab:green", label="start")
        for i, e in enumerate(stops):
            if e.position is not None:
                ax.plot(*e.position, "x", color="tab:red", ms=9, mew=2,
                        label="stop" if i == 0 else None)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"{stem}: path from above" + _draw_map(ax, run))
        ax.legend(loc="best")
        ax.grid(alpha=0.3)
        save(fig, "path")

    shown = [e for e in stops if run.scan_time_s][:MAX_STOP_SCANS]
    if shown:
        boxes = _footprints(run)
        scan_t = np.asarray(run.scan_time_s)
        cols = min(3, len(shown))
        rows = math.ceil(len(shown) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows), squeeze=False)
        for ax in axes.flat[len(shown):]:
            ax.set_visible(False)
        for ax, e in zip(axes.flat, shown):
            # The newest scan at or before the stop: what the gate saw when it stopped.
            i = max(int(np.searchsorted(scan_t, e.start_s + start, side="right")) - 1, 0)
            _draw_stop_scan(ax, run, i, e, boxes)
            # What stops the car is near it: the far walls would shrink it to a dot.
            ax.set_xlim(-STOP_VIEW_M, STOP_VIEW_M)
            ax.set_ylim(-0.5 * STOP_VIEW_M, 1.5 * STOP_VIEW_M)
            ax.set_aspect("equal", adjustable="box")
            ax.set_title(f"stop at {e.start_s:.2f} s: {e.reason}", fontsize=9)
            ax.set_xlabel("right (m)")
            ax.set_ylabel("ahead (m)")
            ax.grid(alpha=0.3)
        save(fig, "stops")
    return written


def _draw_map(ax: Any, run: Run) -> str:
    """Draw the run's map under its path when the file is there and unchanged; the title's
    note when it is not."""
    if run.map is None:
        return ""
    from racecar.sim.grid_map import load_map
    from racecar.sim.plots import draw_map

    file = Path(run.map["path"])
    try:
        grid = load_map(file.name, file.parent)
    except ConfigError:
        return f" (map {file.name} not readable here)"
    if grid.sha256 != run.map["sha256"]:
        return f" (map {file.name} changed since the run: not drawn)"
    limits = ax.get_xlim(), ax.get_ylim()
    draw_map(ax, grid)
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
    return f" on {file.name}"


def _footprints(run: Run) -> tuple[Footprint, Footprint] | None:
    """The car's bare rectangle and the gate's box, from the run's config (None without one)."""
    if run.config is None:
        return None
    try:
        config = parse_config(run.config)
    except ConfigError:  # a file from a version with other keys: no footprint, the beams still
        return None
    return car_footprint(config), gate_footprint(config)


def _outline(box: Footprint, pose: tuple[float, float, float]) -> np.ndarray:
    """The rectangle's corners (5, 2), closed, with the lidar at `pose` (x, y, heading)."""
    x = np.array([box.front_m, box.front_m, -box.rear_m, -box.rear_m, box.front_m])
    y = np.array([box.half_width_m, -box.half_width_m, -box.half_width_m, box.half_width_m,
                  box.half_width_m])
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.stack([pose[0] + c * x - s * y, pose[1] + s * x + c * y], axis=1)


def _draw_stop_scan(ax: Any, run: Run, i: int, event: StopEvent,
                    boxes: tuple[Footprint, Footprint] | None) -> None:
    """Scan `i` around the car, ahead pointing up: the beams by class, the car, and the path
    the gate swept for `event`."""
    lo, hi, n = run.scan_angles[i]
    r, beams = run.scan_ranges[i], run.scan_beams[i]
    a = np.linspace(lo, hi, n)
    detection = run.scan_detection_m[i]

    def up(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return -y, x  # x ahead, y to the left: drawn with ahead pointing up

    no_echo = beams == Beam.NO_ECHO
    if no_echo.any() and detection > 0.0:
        ends = up(detection * np.cos(a[no_echo]), detection * np.sin(a[no_echo]))
        ax.plot(np.stack([np.zeros(ends[0].size), ends[0]]),
                np.stack([np.zeros(ends[1].size), ends[1]]), color="0.8", lw=0.3, zorder=0)
        ax.plot([], [], color="0.8", label=f"no echo (to {detection:g} m)")
    elif no_echo.any():
        ax.plot(*up(0.5 * np.cos(a[no_echo]), 0.5 * np.sin(a[no_echo])), ".", ms=2,
                color="0.6", label="no echo (proves nothing)")
    if boxes is not None:
        car, box = boxes
        if event.tested is not None:
            steering, distance = event.tested
            for step in np.linspace(0.0, distance, 12):
                ax.fill(*up(*_outline(box, pose_after_arc(box, steering, step)).T),
                        color="tab:orange", alpha=0.08, lw=0)
            ax.fill([], [], color="tab:orange", alpha=0.3, label="swept path tested")
        ax.plot(*up(*_outline(box, (0.0, 0.0, 0.0)).T), color="tab:orange", lw=0.8)
        ax.plot(*up(*_outline(car, (0.0, 0.0, 0.0)).T), color="k", lw=1.2, label="car")
    ok = beams == Beam.RANGE
    ax.plot(*up(r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])), ".", ms=2, color="tab:blue",
            label="range")
    # Beams without a distance are drawn on small rings about the lidar, by direction.
    for beam, ring_m, color, label in ((Beam.TOO_NEAR, 0.1, "tab:red", "too near"),
                                       (Beam.ERROR, 0.4, "tab:purple", "error")):
        on = beams == beam
        if on.any():
            ax.plot(*up(ring_m * np.cos(a[on]), ring_m * np.sin(a[on])), ".", ms=3,
                    color=color, label=f"{label} ({np.count_nonzero(on)})")
    ax.plot(0.0, 0.0, "^", color="k", ms=6)
    ax.legend(loc="lower right", fontsize=6)


