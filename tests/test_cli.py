"""The `racecar` entry point and its command modules: the imports go one way only."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
COMMANDS = ("racecar/car/check.py", "racecar/car/cli.py", "racecar/sim/cli.py",
            "racecar/report/cli.py", "racecar/calibrate/cli.py", "racecar/sweep/cli.py",
            "racecar/tune/cli.py")


def _imported(path: Path) -> set[str]:
    """Every module a file imports, at the top or inside a function."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module is not None:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def test_the_command_modules_never_import_the_entry_point() -> None:
    """Scenario: the source of each command module. Outcome: none imports racecar.cli (which
    imports them all), not even inside a function to dodge the cycle; the exit codes and the
    default config path come from racecar.errors and racecar.config."""
    for command in COMMANDS:
        assert "racecar.cli" not in _imported(REPO / command), command
    assert {"racecar.car.check", "racecar.car.cli", "racecar.report.cli"} <= _imported(REPO / "racecar/cli.py")
