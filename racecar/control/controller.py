"""Bring your own controller: `[drive] mode = "controller"`, the interface, loading, the budget.

A controller is any class with a `step(scan, telemetry, now_s)` that returns a `DriveCommand`
(its *wish*: speed in m/s, steering in rad, left positive). It takes the wall follower's place
in the pipeline, so everything after the wish applies to it unchanged: the speed cap, the
stages that shape the wish, and the safety gate, which alone produces the command that reaches
the motor. It is built once per `Pipeline` from a `ControllerContext` (the config, the steering
range, its own options table, the scan's points and whether the gate held the car).

    [drive]
    mode = "controller"
    controller = "my_pkg.my_module:MyController"   # or "path/to/file.py:MyController",
                                                   # or an entry point of racecar.controllers
    controller_budget_ms = 5.0
    [drive.controller_options]                     # passed through as context.options
    gain = 0.5

What it owns: the `Controller` protocol, `load_controller` (resolving the name), and
`ControllerStep`, which calls the controller once per scan through a `StepRunner` and turns a
failure into a braking stop whose reason names the controller (`failure_reason`): an
exception, a step over `controller_budget_ms`, or (with the daemon's threaded runner,
`racecar.car.controller_thread`) a step that never returned. A failure holds: every later step
is the same stop, until a new `Pipeline` (a re-arm, or SIGHUP's reload) builds the controller
again. The runner here calls the step in the caller's thread and can only judge the time after
it returns; only a runner with a thread of its own can abandon a step that hangs. No I/O, no
threads, no clock of its own but the runner's.

See docs/controller.md for a walk from an empty file to the car.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import logging
import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Protocol, runtime_checkable

from drivers.types import Scan, Telemetry
from racecar.config import Config, DriveMode
from racecar.control.command import DriveCommand, StopReason
from racecar.control.geometry import ScanPoints
from racecar.control.wall_fit import WallEstimate
from racecar.errors import ConfigError

_LOGGER = logging.getLogger("racecar")

ENTRY_POINT_GROUP = "racecar.controllers"
# The first step after a controller is built may take this long if its budget is shorter: it
# imports, allocates and fills caches (a numpy controller's first step measured 25 ms against
# 0.3 ms after), and the car is at rest then. From the second step on, the budget holds.
FIRST_STEP_BUDGET_S = 0.05


@dataclass(frozen=True)
class ControllerContext:
    """What a controller is built with.

    `config` is the whole validated config (the car's geometry, `drive.speed_mps`, ...);
    `steering_range` the steering the servo can take (rad, right and left limits); `options`
    the controller's own `[drive.controller_options]` table, unchecked; `points` the pipeline's
    `ScanPoints`, updated for the current scan before each step (read only: x, y, ranges and
    beam classes in the lidar's frame); `gate_holding()` whether the gate held the car on the
    previous step.
    """

    config: Config
    steering_range: tuple[float, float]
    options: Mapping[str, Any]
    points: ScanPoints
    gate_holding: Callable[[], bool]
    name: str = ""


@runtime_checkable
class Controller(Protocol):
    """A controller: built as `Class(context)`, then `step` once per scan.

    `step` gets the newest `Scan`, the newest `Telemetry` (None before the first; judge its age
    with `host_time_s` against `now_s`) and the step's monotonic time `now_s` (s), and returns
    its wish: a `DriveCommand(speed_mps, steering_rad)`; `brake=True` and a reason to stop on
    its own. It must return within `controller_budget_ms`.

    Optional: a class attribute `keep_going = True` asks the pipeline to treat the wish as the
    wall follower's (`racecar.control.window` shapes it, `racecar.control.recovery` takes
    over after a stop that does not go away), and a `wall` attribute (a `WallEstimate` or
    None) tells the window which wall the controller follows.
    """

    def step(self, scan: Scan, telemetry: Telemetry | None, now_s: float) -> DriveCommand: ...


class StepTimeout(Exception):
    """A runner's step that ran over its budget (`elapsed_s` None: it never returned)."""

    def __init__(self, elapsed_s: float | None) -> None:
        super().__init__(elapsed_s)
        self.elapsed_s = elapsed_s


class StepRunner(Protocol):
    """Calls one controller step within `budget_s`: its result, or raises `StepTimeout` (or
    whatever the step raised)."""

    def __call__(self, step: Callable[[], DriveCommand], budget_s: float) -> DriveCommand: ...


class InlineRunner:
    """The step in the caller's thread, timed by `clock` after it returns (the simulator's:
    `time.thread_time`, CPU time, so another process on the machine never fails it)."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self._clock = clock

    def __call__(self, step: Callable[[], DriveCommand], budget_s: float) -> DriveCommand:
        started = self._clock()
        wish = step()
        elapsed = self._clock() - started
        if elapsed > budget_s:
            raise StepTimeout(elapsed)
        return wish


def failure_reason(name: str, what: str) -> str:
    """A stop's reason naming the controller: "controller NAME: what happened"."""
    return f"{StopReason.CONTROLLER.value} {name}: {what}"


class ControllerStep:
    """The configured controller, built and called once per scan; a failure is a held stop."""

    def __init__(self, context: ControllerContext, runner: StepRunner | None = None) -> None:
        drive = context.config.drive
        self.name = drive.controller
        self._budget_s = drive.controller_budget_ms / 1000.0
        self._runner = runner or InlineRunner()
        self.failure: str | None = None
        self.steps = 0  # steps the controller answered in time
        try:
            cls = load_controller(self.name)
            self.controller: Controller | None = cls(context)
        except ConfigError:
            raise
        except Exception as err:  # noqa: BLE001 - the user's constructor: anything may go wrong
            self.controller = None
            self._fail(f"could not be built: {type(err).__name__}: {err}")

    def _fail(self, what: str) -> DriveCommand:
        if self.failure is None:
            self.failure = failure_reason(self.name, what)
            _LOGGER.error("%s; the car is braked until a reload (SIGHUP) or a re-arm",
                          self.failure)
        return DriveCommand(0.0, 0.0, brake=True, reason=self.failure)

    @property
    def keep_going(self) -> bool:
        """The controller asks to be shaped and recovered as the follower is."""
        return bool(getattr(self.controller, "keep_going", False))

    @property
    def wall(self) -> WallEstimate | None:
        """The wall the controller says it follows, if it says."""
        wall = getattr(self.controller, "wall", None)
        return wall if isinstance(wall, WallEstimate) else None

    def step(self, scan: Scan, telemetry: Telemetry | None, now_s: float) -> DriveCommand:
        """The controller's wish, or a braking stop naming it when it failed, now or before."""
        controller = self.controller
        if self.failure is not None or controller is None:
            return self._fail("failed")
        budget_s = self._budget_s if self.steps else max(self._budget_s, FIRST_STEP_BUDGET_S)
        try:
            wish = self._runner(lambda: controller.step(scan, telemetry, now_s), budget_s)
        except StepTimeout as late:
            budget_ms = budget_s * 1000.0
            if late.elapsed_s is None:
                return self._fail(f"no answer within its {budget_ms:g} ms budget (abandoned)")
            return self._fail(f"step took {late.elapsed_s * 1000.0:.1f} ms, over its "
                              f"{budget_ms:g} ms budget")
        except Exception as err:  # noqa: BLE001 - the user's step: anything may go wrong
            return self._fail(f"raised {type(err).__name__}: {err}")
        if not isinstance(wish, DriveCommand):
            return self._fail(f"returned {type(wish).__name__}, not a DriveCommand")
        self.steps += 1
        return wish


# --- loading ----------------------------------------------------------------------------------

# Controllers loaded from a file: path -> (modification time, module), so a reload after an
# edit reads the file again and an unchanged file is not executed twice.
_FILE_MODULES: dict[Path, tuple[float, ModuleType]] = {}


def load_controller(name: str) -> type:
    """The class `name` stands for: "pkg.module:Class", "path/file.py:Class" or an entry point
    of `racecar.controllers`. Raises ConfigError naming `drive.controller` if it cannot."""
    where = f"drive.controller = {name!r}"
    if ":" not in name:
        found = [ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
                 if ep.name == name]
        if not found:
            known = sorted(ep.name for ep in importlib.metadata.entry_points(
                group=ENTRY_POINT_GROUP))
            raise ConfigError(f"{where}: no 'module:Class' and no entry point of that name in "
                              f"{ENTRY_POINT_GROUP} (installed: {', '.join(known) or 'none'})")
        name = found[0].value
    module_name, _, attr = name.rpartition(":")
    cls = import_attr(module_name, attr, where)
    if not isinstance(cls, type) or not callable(getattr(cls, "step", None)):
        raise ConfigError(f"{where}: {module_name} has no class {attr!r} with a step() method")
    return cls


def import_attr(module_name: str, attr: str, where: str) -> Any:
    """`attr` of module `module_name` ("pkg.module" or "path/file.py"), None if it has none;
    a module that cannot be imported is a ConfigError starting with `where`."""
    try:
        module = (_file_module(Path(module_name)) if module_name.endswith(".py")
                  else importlib.import_module(module_name))
    except ConfigError:
        raise
    except Exception as err:  # noqa: BLE001 - importing the user's code runs it
        raise ConfigError(f"{where}: cannot import {module_name}: "
                          f"{type(err).__name__}: {err}") from None
    return getattr(module, attr, None)


def _file_module(path: Path) -> ModuleType:
    path = path.expanduser().resolve()
    try:
        mtime = os.stat(path).st_mtime
    except OSError:
        raise ConfigError(f"drive.controller: {path}: no such file") from None
    cached = _FILE_MODULES.get(path)
    if cached is not None and cached[0] == mtime:
        return cached[1]
    spec = importlib.util.spec_from_file_location(f"racecar_user_controller_{path.stem}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses and pickling look their module up here
    spec.loader.exec_module(module)
    _FILE_MODULES[path] = (mtime, module)
    return module


def reload_controller(name: str) -> None:
    """Before SIGHUP's rebuild: read the controller's code again (a module outside the package
    is re-imported, a file re-read), so an edited controller drives after a reload."""
    if ":" not in name:
        return
    module_name = name.rpartition(":")[0]
    if module_name.endswith(".py"):
        _FILE_MODULES.pop(Path(module_name).expanduser().resolve(), None)
    elif module_name in sys.modules and not module_name.startswith("racecar."):
        importlib.reload(sys.modules[module_name])


def controller_step(config: Config, steering_range: tuple[float, float], points: ScanPoints,
                    gate_holding: Callable[[], bool],
                    runner: StepRunner | None = None) -> ControllerStep | None:
    """The pipeline's controller for `config`: None unless `drive.mode` is "controller"."""
    if config.drive.mode is not DriveMode.CONTROLLER:
        return None
    drive = config.drive
    return ControllerStep(ControllerContext(config, steering_range, drive.controller_options,
                                            points, gate_holding, drive.controller), runner)


def read_options(options: Mapping[str, Any], defaults: Mapping[str, float]) -> dict[str, float]:
    """A controller's numeric options: `defaults` updated from `options`, each a number; an
    unknown key or a value that is not a finite number is a ConfigError naming it."""
    out = dict(defaults)
    for key, value in options.items():
        where = f"drive.controller_options.{key}"
        if key not in defaults:
            raise ConfigError(f"{where}: unknown option (known: {', '.join(sorted(defaults))})")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value \
                or value in (float("inf"), float("-inf")):
            raise ConfigError(f"{where} = {value!r}: must be a finite number")
        out[key] = float(value)
    return out
