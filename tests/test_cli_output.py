"""What the commands print for their user: values as they are, and where files went."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
import pytest

from racecar.cli import main
from racecar.sim.grid_map import save_map

REPO = Path(__file__).resolve().parent.parent


def run(argv: list[str]) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue()


def test_the_sim_result_table_keeps_each_values_case(tmp_path: Path) -> None:
    """Scenario: a scenario on a map whose path has capitals, `Spielberg/Spielberg_map.yaml`
    (a corridor, written here). Action: `racecar sim SCENARIO.toml`. Outcome: the table's
    `map` row prints the path as given, capitals kept, and a flag prints as JSON spells it."""
    occupied = np.zeros((60, 200), dtype=bool)  # 3 m x 10 m at 5 cm, walls along both sides
    occupied[:2, :] = occupied[-2:, :] = True
    (tmp_path / "Spielberg").mkdir()
    save_map(tmp_path / "Spielberg" / "Spielberg_map.yaml", occupied, 0.05, (0.0, 0.0))
    scenario = tmp_path / "corridor.toml"
    scenario.write_text('name = "corridor"\nduration_s = 1.0\nmap = "Spielberg/Spielberg_map.yaml"\n'
                        '[car]\npose = [1.0, 1.5, 0.0]\n[drive]\nmode = "straight"\nspeed_mps = 0.5\n')
    code, out = run(["sim", str(scenario), "--config", str(REPO / "config.toml")])
    print(out)
    rows = dict(line.split(None, 1) for line in out.splitlines()[3:] if line.strip())
    assert code == 0
    assert rows["map"] == "Spielberg/Spielberg_map.yaml" and rows["collided"] == "false"


def test_sweep_replay_says_where_it_wrote(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Scenario: a user in an empty folder. Action: `racecar sweep --replay 3 --count 20`.
    Outcome: the first line names the folder it wrote (./sweep-out/), which holds the run's
    scenario and the config, and the replay command names the same files."""
    monkeypatch.chdir(tmp_path)
    code, out = run(["sweep", "--replay", "3", "--count", "20"])
    first, command = out.splitlines()
    assert code == 0 and first == "wrote 1 scenario and config.toml into sweep-out/"
    assert sorted(p.name for p in (tmp_path / "sweep-out").iterdir()) == ["config.toml", "run-3.toml"]
    assert command == "racecar sim sweep-out/run-3.toml --config sweep-out/config.toml"
