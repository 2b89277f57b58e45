"""`racecar tune`: small studies run for real, on three rows of the seed suite and a few sweep runs.

A study is resumed from its SQLite file by a second invocation; a space whose every setting
fails a constraint reports that nothing feasible was found; the best trial's snippet loads
with the normal config loader and gives the searched value; bad space files name the key; and
trial 0's config, best written out key by key, is the best preset exactly.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import optuna
import pytest

from racecar import cli
from racecar.config import REPO_CONFIG, load_config, parse_config
from racecar.config.presets import Preset
from racecar.errors import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK
from racecar.tune.space import best_table, load_space

# One row of each table: 8 s of Table I at 1.5 m/s, a wall at 45 degrees, a person at 1.5 m.
ROWS = ["Left Side Fast", "wall 2.5 m/s +45 deg", "person 1 m/s at 1.5 m"]


def write_space(tmp_path: Path, keys: str, name: str = "space", rows: list[str] = ROWS,
                sweep_count: int = 2) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(f"[trial]\nsweep_count = {sweep_count}\nsuite_rows = {rows!r}\n"
                    f"[keys]\n{keys}".replace("'", '"'))
    return path


def tune(space: Path, db: Path, trials: int, *extra: str) -> int:
    return cli.main(["tune", str(space), "--storage", f"sqlite:///{db}", "--trials", str(trials),
                     "--workers", "1", *extra])


def test_a_study_resumes_from_its_file_and_its_snippet_loads(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    space = write_space(tmp_path, 'steering.max_rate_per_s = { float = [2.0, 4.0] }\n')
    db = tmp_path / "tune.db"
    assert tune(space, db, 2) == EXIT_OK
    first = capsys.readouterr().out
    assert "2 trials measured in all, 1 searched" in first
    assert tune(space, db, 1) == EXIT_OK  # the same study, continued
    out = capsys.readouterr().out
    assert "3 trials measured in all, 2 searched" in out
    study = optuna.load_study(study_name="space", storage=f"sqlite:///{db}")
    trials = study.get_trials()
    assert [t.number for t in trials] == [0, 1, 2]
    # Trial 0 is the best preset, measured: its value is the one in config.toml (3.0).
    assert trials[0].params == {"steering.max_rate_per_s": 3.0}
    assert trials[0].user_attrs["reference"] is True
    assert all(2.0 <= t.params["steering.max_rate_per_s"] <= 4.0 for t in trials[1:])
    assert set(trials[0].constraints) == {"collisions_preventable", "false_stops",
                                          "table_ii_out", "table_iii_out"}
    assert "(the best preset): worst Table I score 0.99" in out
    top = max(trials[1:], key=lambda t: t.value)
    assert f"best feasible trial: {top.number}:" in out
    assert "no worse than best on every constraint: yes" in out
    assert f"steering.max_rate_per_s: 3.0 -> {top.params['steering.max_rate_per_s']!r}" in out
    snippet = out.split("config snippet:\n")[1].split("\n\ndiff against best:")[0]
    (tmp_path / "snippet.toml").write_text(snippet)
    config = load_config(tmp_path / "snippet.toml")
    assert config.steering.max_rate_per_s == top.params["steering.max_rate_per_s"]
    assert config.wall_follow.lookahead_m == 0.9  # the rest is best's


def test_a_space_of_only_unsafe_settings_reports_none_feasible(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # The gate believing the car brakes at 1-1.5 m/s^2 (the simulated car: 6) stops for the wall
    # of Table II metres short of it: every searched trial breaks that row's bound.
    space = write_space(tmp_path, 'safety.brake_decel_mps2 = { float = [1.0, 1.5] }\n', "slow",
                        rows=[ROWS[1]], sweep_count=1)
    assert tune(space, tmp_path / "tune.db", 3) == EXIT_FAILURE
    out = capsys.readouterr().out
    assert "3 trials measured in all, 2 searched, 0 of them feasible" in out
    assert "no feasible setting found in the space" in out and "config snippet" not in out
    study = optuna.load_study(study_name="slow", storage=f"sqlite:///{tmp_path / 'tune.db'}")
    searched = study.get_trials()[1:]
    assert all(t.constraints["table_ii_out"] == 1 for t in searched)
    assert all(t.user_attrs["out_rows"] == ["wall 2.5 m/s +45 deg (trial 0)"] for t in searched)
    assert study.get_trials()[0].constraints["table_ii_out"] == 0  # best keeps the bound


@pytest.mark.parametrize(("keys", "named"), [
    ('steering.max_rate_per_s = { float = [1.0, 50.0] }\n', "steering.max_rate_per_s = 50.0"),
    ('steering.max_rate_pers = { float = [1.0, 5.0] }\n', "keys.steering.max_rate_pers"),
    ('pid.kp = { float = [2.0, 1.0] }\n', "keys.pid.kp: float must be [low, high]"),
    ('wall_follow.fit = { choice = ["ols"] }\n', "keys.wall_follow.fit: choice must include"),
    ('drive.speed_mps = { float = [1.0, 2.0] }\n', "keys.drive.speed_mps"),
])
def test_a_bad_space_is_one_line_naming_the_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], keys: str, named: str) -> None:
    space = write_space(tmp_path, keys)
    assert tune(space, tmp_path / "tune.db", 1) == EXIT_CONFIG
    err = capsys.readouterr().err.strip()
    assert named in err and "\n" not in err and str(space) in err
    assert not (tmp_path / "tune.db").exists()  # refused before any study was made


def test_a_storage_that_cannot_be_opened_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    space = write_space(tmp_path, 'steering.max_rate_per_s = { float = [2.0, 4.0] }\n')
    assert cli.main(["tune", str(space), "--storage", f"sqlite:///{tmp_path}/no/dir/t.db"]) \
        == EXIT_CONFIG
    err = capsys.readouterr().err.strip()
    assert err.startswith("racecar tune: --storage sqlite:///") and "\n" not in err


def test_the_shipped_space_loads() -> None:
    space = load_space(Path(cli.__file__).parent / "sim" / "tune_spaces" / "steering.toml")
    assert [d.key.split(".")[0] for d in space.dimensions] == ["steering"] * 5
    assert space.sweep_count == 100 and space.suite_rows == ()


def test_trial_zero_is_the_best_preset_key_for_key() -> None:
    base = tomllib.loads(REPO_CONFIG.read_text())
    written_out = parse_config(best_table(base))
    preset = parse_config({**base, "preset": "best"})
    assert written_out.preset is Preset.CUSTOM
    assert dataclasses.replace(written_out, preset=Preset.BEST) == preset
    # Written out over a file whose controller keys are the seed's, it is still best.
    seed_file = {**base, **{s: dict(base.get(s, {})) for s in ("pid", "wall_follow")}}
    seed_file["pid"]["kp"], seed_file["wall_follow"]["fit"] = 0.8, "ols"
    assert dataclasses.replace(parse_config(best_table(seed_file)), preset=Preset.BEST) == preset


def test_a_controllers_own_options_are_searched_from_the_configs_values() -> None:
    """Scenario: a space naming an option of the controller that drives (`--controller`).
    Outcome: with the option's value in the base config's [drive.controller_options], it is a
    dimension, trial 0 takes the config's value and a trial's table sets it where the
    controller reads it; without the value, one line naming the key says what to add."""
    from racecar.config import ConfigError
    from racecar.tune.space import parse_space, reference_values, trial_table

    keys = {"keys": {"drive": {"controller_options": {"bubble_m": {"float": [0.3, 0.8]}}}}}
    base = {"drive": {"mode": "controller", "controller": "gap",
                      "controller_options": {"bubble_m": 0.5}}}
    space = parse_space(keys, base)
    assert [d.key for d in space.dimensions] == ["drive.controller_options.bubble_m"]
    assert reference_values(space.dimensions, base) == {"drive.controller_options.bubble_m": 0.5}
    table = trial_table(base, {"drive.controller_options.bubble_m": 0.7})
    assert table["drive"]["controller_options"] == {"bubble_m": 0.7}
    with pytest.raises(ConfigError, match=r"drive\.controller_options\.bubble_m.*trial 0"):
        parse_space(keys, {"drive": {"mode": "controller", "controller": "gap"}})
    with pytest.raises(ConfigError, match=r"drive\.speed_mps.*not searched"):
        parse_space({"keys": {"drive": {"speed_mps": {"float": [1.0, 2.0]}}}}, base)
