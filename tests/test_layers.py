"""The layers the project rests on, as import-linter contracts (`[tool.importlinter]` in
pyproject.toml): the drivers import nothing of racecar; the control core does no I/O and knows
no car, simulator or logs; each layer imports only the layers below it; nothing imports the
benchmarks. Scenario: the tree as it is, then a copy with one forbidden import planted.
Outcome: `lint-imports` keeps every contract on the tree, and breaks exactly the planted one,
naming the import, on the copy."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")

DRIVERS = "The drivers import nothing of racecar"
CONTROL = "The control core does no I/O and knows no car, simulator, logs or tool"
LAYERS = "Tools on top, then the simulator and the car, the logs, the control core, the config"
BENCHMARKS = "Nothing in the package imports the benchmarks"
CONTRACTS = (DRIVERS, CONTROL, LAYERS, BENCHMARKS)

# (the module a line is added to, the line, the contracts it breaks)
PLANTED = {
    "a driver importing the config": ("drivers/types.py", "import racecar.config", {DRIVERS}),
    "the pipeline importing asyncio": ("racecar/control/pipeline.py", "import asyncio", {CONTROL}),
    "the gate importing the serial port": ("racecar/control/gate.py", "import serial", {CONTROL}),
    # Upward as well as out of the core: both contracts see it.
    "the wall follower importing the recorder": (
        "racecar/control/wall_follower.py", "import racecar.logs.recorder", {CONTROL, LAYERS}),
    "the motor importing the simulator": ("racecar/car/motor.py", "import racecar.sim.runner",
                                          {LAYERS}),
    "the simulator importing the sweep": ("racecar/sim/runner.py", "import racecar.sweep.judge",
                                          {LAYERS}),
    "the config importing the control core": (
        "racecar/config/loading.py", "import racecar.control.command", {LAYERS}),
    "the recorder importing a benchmark": ("racecar/logs/recorder.py", "import benchmarks.floor",
                                           {BENCHMARKS}),
}


def lint_imports(cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=cwd, capture_output=True,
                          text=True, timeout=120)


def verdicts(output: str) -> dict[str, str]:
    """Each contract's name and KEPT or BROKEN, from lint-imports' report (a long name wraps)."""
    text = " ".join(output.split())
    return {name: word for name in CONTRACTS for word in ("KEPT", "BROKEN")
            if f"{name} {word}" in text}


def test_the_tree_keeps_every_contract() -> None:
    result = lint_imports(REPO)
    assert result.returncode == 0, result.stdout + result.stderr
    assert verdicts(result.stdout) == dict.fromkeys(CONTRACTS, "KEPT")


@pytest.mark.parametrize("case", sorted(PLANTED))
def test_a_forbidden_import_breaks_its_contract(case: str, tmp_path: Path) -> None:
    module, line, broken = PLANTED[case]
    for part in ("racecar", "drivers"):
        shutil.copytree(REPO / part, tmp_path / part,
                        ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO / "pyproject.toml", tmp_path)
    with open(tmp_path / module, "a") as f:
        f.write(f"\n{line}  # planted by tests/test_layers.py\n")
    result = lint_imports(tmp_path)
    assert result.returncode == 1, result.stdout
    assert verdicts(result.stdout) == {name: "BROKEN" if name in broken else "KEPT"
                                       for name in CONTRACTS}, result.stdout
    imported = line.split()[1]
    if not imported.startswith(("racecar.", "drivers.")):  # outside the graph: named by its top
        imported = imported.split(".")[0]
    assert f"{module[:-3].replace('/', '.')} -> {imported}" in " ".join(result.stdout.split())
