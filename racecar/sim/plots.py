"""Figures of simulated runs: distance to the wall over time (the report's Fig. 4), end distance
against approach angle, one line per speed (its Fig. 5), and a top view of each run's path.

This module owns drawing only: it reads `RunResult`s and `SuiteRun`s and writes PNG files. It
needs matplotlib (the `plot` extra), which it imports when a figure is drawn, never at import
time, so the simulator runs without it. It changes no result.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from racecar.sim.runner import RunResult
from racecar.sim.suite import APPEAR_M, PRESETS, TABLE_II, TABLE_III, SuiteRun, physics_floor_m

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from racecar.sim.grid_map import GridMap

PRESET_STYLE = {"seed": {"color": "tab:orange", "label": "seed preset"},
                "best": {"color": "tab:blue", "label": "best preset"}}


def available() -> bool:
    """Whether matplotlib can be imported (the `plot` extra is installed)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _figure(rows: int, cols: int, width: float, height: float) -> tuple[Figure, np.ndarray]:
    import matplotlib

    matplotlib.use("Agg")  # files only: no display needed, none assumed
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, figsize=(width, height), squeeze=False)
    return fig, axes


def _save(fig: Figure, path: Path) -> Path:
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def footprint_outline(result: RunResult, pose: tuple[float, float, float]) -> np.ndarray:
    """(5, 2): the footprint rectangle at `pose`, closed, in world coordinates."""
    p = result.scenario.vehicle
    (x0, x1), w = p.footprint_x_m, p.half_width_m
    corners = np.array([[x0, -w], [x1, -w], [x1, w], [x0, w], [x0, -w]])
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return corners @ np.array([[c, s], [-s, c]]) + np.array(pose[:2])


def draw_top_view(ax: Axes, result: RunResult, color: str = "tab:blue", label: str = "",
                  world: bool = True) -> None:
    """The run's path (the lidar's), the footprint at start and end, walls and obstacles."""
    from matplotlib.patches import Circle

    sc, tr = result.scenario, result.trace
    if world and sc.map is not None:
        draw_map(ax, sc.map)
    if world:
        for line in sc.walls:
            xy = np.array(line)
            ax.plot(xy[:, 0], xy[:, 1], color="black", lw=2)
        for spec, center, present in zip(sc.obstacles, result.obstacle_centers,
                                         result.obstacles_present):
            ax.add_patch(Circle(tuple(center), spec.radius_m, color="tab:red",
                                alpha=0.6 if present else 0.15, lw=0))
        start = footprint_outline(result, sc.pose)
        ax.plot(start[:, 0], start[:, 1], color="gray", lw=1)
    ax.plot(np.r_[tr.x_m, result.end_pose[0]], np.r_[tr.y_m, result.end_pose[1]], color=color,
            lw=1.2, label=label)
    end = footprint_outline(result, result.end_pose)
    ax.plot(end[:, 0], end[:, 1], color="tab:red" if result.collided else color, lw=1.5)
    if result.collided:
        ax.plot(*result.end_pose[:2], marker="x", color="tab:red", ms=9, mew=2)
    stops = tr.stop & ~np.r_[False, tr.stop[:-1]]  # where each of the gate's stops began
    if stops.any():
        ax.plot(tr.x_m[stops], tr.y_m[stops], "v", color="tab:red", ms=7, ls="none",
                label="gate stops" if label else None)
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, alpha=0.3)


def draw_map(ax: Axes, grid: GridMap) -> None:
    """The map's occupied (and unknown) cells in grey, under everything else."""
    ax.imshow(np.where(grid.occupied, 0.55, 1.0), cmap="gray", vmin=0.0, vmax=1.0,
              extent=grid.extent, origin="upper", interpolation="nearest", zorder=0)


def _zoom_to_path(ax: Axes, results: Sequence[RunResult], margin: float = 1.0) -> None:
    """Limit a top view to the paths and the obstacles that appeared (a large room would
    shrink the car to a dot), widening the shorter side so that the panel is filled at one
    metre as long both ways."""
    points = [np.column_stack([r.trace.x_m, r.trace.y_m]) for r in results]
    points += [np.array([r.scenario.pose[:2], r.end_pose[:2]]) for r in results]
    points += [r.obstacle_centers[r.obstacles_present] for r in results]  # what stopped the car
    xy = np.concatenate(points)
    (x0, y0), (x1, y1) = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    box = ax.get_position(original=True)  # the panel, not the box shrunk to the old limits
    fig_w, fig_h = ax.figure.get_size_inches()
    panel = (box.height * fig_h) / (box.width * fig_w)  # height over width, in inches
    if (y1 - y0) < panel * (x1 - x0):
        grow = 0.5 * (panel * (x1 - x0) - (y1 - y0))
        y0, y1 = y0 - grow, y1 + grow
    else:
        grow = 0.5 * ((y1 - y0) / panel - (x1 - x0))
        x0, x1 = x0 - grow, x1 + grow
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)


def draw_distance(ax: Axes, result: RunResult, color: str = "tab:blue", label: str = "") -> None:
    """True distance from the lidar to the followed wall over time, the desired distance dashed."""
    tr = result.trace
    ax.plot(tr.time_s, np.where(np.isfinite(tr.wall_distance_m), tr.wall_distance_m, np.nan),
            color=color, lw=1.2, label=label)
    if result.desired_distance_m is not None:
        ax.axhline(result.desired_distance_m, color="gray", ls="--", lw=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance to wall (m)")
    ax.grid(True, alpha=0.3)


def plot_run(result: RunResult, path: Path) -> Path:
    """One run: top view, and distance to the wall (wall following) or speed (straight)."""
    fig, axes = _figure(1, 2, 13.0, 4.8)
    draw_top_view(axes[0, 0], result, label="path of the lidar")
    _zoom_to_path(axes[0, 0], [result], margin=1.5)
    axes[0, 0].set_title(result.name)
    ax = axes[0, 1]
    if result.desired_distance_m is not None:
        draw_distance(ax, result, label="true distance")
        ax.set_title(f"score {result.score:.4f}" if result.score is not None else "")
    else:
        tr = result.trace
        ax.plot(tr.time_s, tr.speed_mps, label="true speed")
        ax.plot(tr.time_s, tr.command_speed_mps, ls="--", label="gate's command")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("speed (m/s)")
        ax.grid(True, alpha=0.3)
    stops = result.trace.time_s[result.trace.stop]
    if stops.size:
        ax.axvspan(stops[0], result.trace.time_s[-1], color="tab:red", alpha=0.08,
                   label="gate stopping from here")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def _by_table(runs: Sequence[SuiteRun], table: str) -> list[SuiteRun]:
    return [r for r in runs if r.job.table == table]


def plot_table_i(runs: Sequence[SuiteRun], path: Path) -> Path:
    """Like the report's Fig. 4: distance to the wall over time, one panel per test."""
    rows = _by_table(runs, "I")
    names = list(dict.fromkeys(r.result.name for r in rows))
    fig, axes = _figure(2, 3, 15.0, 7.5)
    for ax, name in zip(axes.flat, names):
        for run in (r for r in rows if r.result.name == name):
            draw_distance(ax, run.result, label=f"{run.job.preset}: {run.result.score:.3f}",
                          color=PRESET_STYLE[run.job.preset]["color"])
        ax.set_title(f"{name} (report {_report(rows, name)})")
        ax.legend(fontsize=8)
    return _save(fig, path)


def _report(rows: Sequence[SuiteRun], name: str) -> str:
    return f"{next(r.job.seed_value for r in rows if r.result.name == name):.4f}"


def _mean_by(rows: Sequence[SuiteRun], preset: str, key: str, speed: float,
             values: Sequence[float]) -> list[float]:
    out = []
    for value in values:
        ends = [r.result.end_distance_m for r in rows if r.job.preset == preset
                and r.job.params["speed_mps"] == speed and r.job.params[key] == value]
        out.append(float(np.mean(ends)) if ends else np.nan)
    return out


def plot_table_ii(runs: Sequence[SuiteRun], path: Path) -> Path:
    """Like the report's Fig. 5: end distance against approach angle, one line per speed."""
    rows = _by_table(runs, "II")
    angles = sorted({r.job.params["angle_deg"] for r in rows})
    speeds = sorted({r.job.params["speed_mps"] for r in rows})
    fig, axes = _figure(1, 3, 16.0, 4.8)
    import matplotlib.pyplot as plt

    colors = plt.get_cmap("viridis")(np.linspace(0.0, 0.9, len(speeds)))
    for ax, preset in zip(axes[0], PRESETS):
        for speed, color in zip(speeds, colors):
            ax.plot(angles, _mean_by(rows, preset, "angle_deg", speed, angles), marker="o",
                    color=color, label=f"{speed:g} m/s")
        ax.set_title(f"{preset} preset (simulated, footprint to wall)")
    report = axes[0, 2]
    for speed, color in zip(speeds, colors):
        report.plot(angles, [TABLE_II[(speed, a)] for a in angles], marker="s", ls=":",
                    color=color, label=f"{speed:g} m/s")
    report.set_title("report (Table II, measured on the car)")
    top = max(0.4, max(r.result.end_distance_m for r in rows) * 1.1)
    for ax in axes[0]:
        ax.axhline(0.10, color="tab:red", ls="--", lw=1)
        ax.set_xlabel("angle to the wall (deg)")
        ax.set_ylabel("end distance (m)")
        ax.set_ylim(-0.02, top)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
    return _save(fig, path)


def plot_table_iii(runs: Sequence[SuiteRun], path: Path) -> Path:
    """End distance from the person against speed, one line per appearing distance."""
    rows = _by_table(runs, "III")
    speeds = sorted({r.job.params["speed_mps"] for r in rows})
    fig, axes = _figure(1, 1, 8.0, 4.8)
    ax = axes[0, 0]
    for preset in PRESETS:
        for appear, marker in zip(APPEAR_M, "os"):
            ends = [_mean_by(rows, preset, "appear_m", v, [appear])[0] for v in speeds]
            ax.plot(speeds, ends, marker=marker, color=PRESET_STYLE[preset]["color"],
                    label=f"{preset}, appears {appear:g} m ahead")
    for appear, marker in zip(APPEAR_M, "os"):
        ax.plot(speeds, [TABLE_III[(v, appear)] for v in speeds], marker=marker, ls=":",
                color="gray", label=f"report, {appear:g} m")
    floor = [physics_floor_m(next(r for r in rows if r.job.params["speed_mps"] == v))
             for v in speeds]
    ax2 = ax.twinx()
    ax2.plot(speeds, floor, color="tab:red", ls="--", lw=1)
    ax2.set_ylabel("least stopping distance (m, red dashes)", color="tab:red")
    ax.axhline(0.10, color="tab:red", ls=":", lw=1)
    ax.set_title("Table III: a person steps in front (0 = collision)")
    ax.set_xlabel("speed (m/s)")
    ax.set_ylabel("end distance from the person (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)


def plot_top_views(runs: Sequence[SuiteRun], table: str, path: Path) -> Path:
    """A top view of each row of `table` (first trial), both presets in each panel."""
    rows = [r for r in _by_table(runs, table) if r.job.trial == 0]
    keys = list(dict.fromkeys(r.result.name for r in rows))
    cols = 6 if table == "III" else 5 if table == "II" else 3
    n_rows = -(-len(keys) // cols)
    fig, axes = _figure(n_rows, cols, 3.2 * cols, 3.0 * n_rows)
    for ax, key in zip(axes.flat, keys):
        pair = [r for r in rows if r.result.name == key]
        for i, run in enumerate(pair):
            style = PRESET_STYLE[run.job.preset]
            draw_top_view(ax, run.result, style["color"], style["label"], world=i == 0)
        _zoom_to_path(ax, [r.result for r in pair], margin=0.6)
        ax.set_title(key, fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(keys):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=7)
    return _save(fig, path)


def plot_suite(runs: Sequence[SuiteRun], folder: Path) -> list[Path]:
    """Every figure of the suite into `folder`; returns the files written."""
    tables = {r.job.table for r in runs}
    written = []
    drawers: dict[str, Callable[[Sequence[SuiteRun], Path], Path]] = {
        "I": plot_table_i, "II": plot_table_ii, "III": plot_table_iii}
    for table, draw in drawers.items():
        if table in tables:
            written.append(draw(runs, folder / f"table_{table.lower()}.png"))
            written.append(plot_top_views(runs, table, folder / f"table_{table.lower()}_paths.png"))
    return written


def plot_step_responses(columns: Sequence[Sequence[tuple[str, RunResult]]], path: Path) -> Path:
    """Step responses side by side: one column per start, each a list of (label, run) drawn
    over each other; the distance to the wall above, |d - desired| in mm on a log scale below
    (where a slow tail or a standing offset shows)."""
    fig, axes = _figure(2, len(columns), 5.0 * len(columns), 7.0)
    colors = ("tab:orange", "tab:green", "tab:blue", "tab:purple")
    for col, runs in enumerate(columns):
        top, bottom = axes[0, col], axes[1, col]
        for (label, result), color in zip(runs, colors):
            draw_distance(top, result, color=color, label=label)
            tr = result.trace
            error_mm = 1000.0 * np.abs(tr.wall_distance_m - (result.desired_distance_m or 0.0))
            bottom.semilogy(tr.time_s, np.maximum(error_mm, 0.01), color=color, lw=1.0,
                            label=label)
        top.set_title(runs[0][1].name, fontsize=9)
        top.legend(fontsize=8)
        for t in (3.0, 6.0):
            bottom.axvline(t, color="gray", ls=":", lw=1)
        bottom.axhline(5.0, color="gray", ls="--", lw=0.8)
        bottom.axhline(3.0, color="gray", ls="--", lw=0.8)
        bottom.set_ylim(0.05, 1000.0)
        bottom.set_xlabel("time (s)")
        bottom.set_ylabel("|d - desired| (mm)")
        bottom.grid(True, alpha=0.3, which="both")
    return _save(fig, path)
