"""What a user installs and sees first: the distribution's name, its install hints, the licence,
and the version the running daemon names."""

from __future__ import annotations

import asyncio
import re
import signal
import subprocess
import tomllib
from pathlib import Path

from bench import Bench

from racecar import __version__
from racecar.errors import DISTRIBUTION, install_hint

REPO = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())


def tracked_text_files() -> list[Path]:
    names = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                           check=True).stdout.split()
    return [REPO / n for n in names if n.endswith((".py", ".md", ".toml", ".cfg", ".txt", ".yml"))]


def test_the_distribution_name_is_the_one_every_hint_uses() -> None:
    """Scenario: the distribution's name in pyproject.toml, and every tracked file. Outcome:
    the code's name for it is that one, it is not "racecar" (a stranger's package on the index),
    and no file tells anyone to pip-install `racecar` with an extra."""
    assert PYPROJECT["project"]["name"] == DISTRIBUTION != "racecar"
    assert install_hint("plot") == f"pip install '{DISTRIBUTION}[plot]'"
    assert "plot" in PYPROJECT["project"]["optional-dependencies"]
    foreign = re.compile(r"pip install ['\"]?racecar\[")
    offenders = [str(p.relative_to(REPO)) for p in tracked_text_files()
                 if foreign.search(p.read_text(encoding="utf-8", errors="replace"))]
    assert offenders == []


def test_the_licence_is_the_one_pyproject_declares() -> None:
    text = (REPO / "LICENSE").read_text()
    assert PYPROJECT["project"]["license"] == {"text": "MIT"}
    assert text.startswith("MIT License") and "the racecar authors" in text


def test_the_daemon_names_its_version_when_it_starts(tmp_path: Path) -> None:
    """Scenario: `racecar run` on the bench's emulated devices. Action: it starts; then
    SIGTERM. Outcome: its `started:` line, the first the journal shows of a run, ends with the
    version that runs."""
    async def scenario() -> str:
        async with Bench(tmp_path) as bench:
            await bench.wait_for(lambda: "started:" in bench.log(), 20, "the started line")
            await bench.signal(signal.SIGTERM)
            assert await bench.exit_code() == 0
            return bench.log()

    log = asyncio.run(asyncio.wait_for(scenario(), 30))
    (started,) = [line for line in log.splitlines() if "started:" in line]
    print(started)
    assert started.endswith(f"; racecar {__version__}"), log
