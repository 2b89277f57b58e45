"""Config loading and validation, generated from the schema, and the presets."""

from __future__ import annotations

import dataclasses
import enum
import math
import re
import tomllib
import typing
from pathlib import Path

import pytest

from racecar.config import Config, ConfigError, KeySpec, load_config, parse_config, schema
from racecar.config.presets import TABLE, Preset, preset_values

ROOT = Path(__file__).resolve().parent.parent
SPECS = list(schema(Config))


def nest(dotted: str, value: object) -> dict:
    """{"a.b": v} as the TOML table {"a": {"b": v}}."""
    *sections, key = dotted.split(".")
    table: dict = {key: value}
    for section in reversed(sections):
        table = {section: table}
    return table


def wrong_type(spec: KeySpec) -> object:
    if spec.type is bool:
        return 1
    if spec.type is str:
        return 5
    if typing.get_origin(spec.type) is tuple:
        return "not a list"
    if isinstance(spec.type, type) and issubclass(spec.type, enum.Enum):
        return "no-such-choice"
    return "a string"  # int or float


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.key)
def test_every_key_rejects_a_wrong_type_naming_the_key(spec):
    with pytest.raises(ConfigError, match=re.escape(spec.key)):
        parse_config({"preset": "custom", **nest(spec.key, wrong_type(spec))})


@pytest.mark.parametrize("spec", [s for s in SPECS if s.lo is not None or s.hi is not None],
                         ids=lambda s: s.key)
def test_every_bounded_key_rejects_out_of_range_naming_the_key(spec):
    for bad in ([spec.lo - 1.0] if spec.lo is not None else []) + (
            [spec.hi + 1.0] if spec.hi is not None else []):
        value = int(bad) if spec.type is int else bad
        with pytest.raises(ConfigError, match=re.escape(spec.key)):
            parse_config({"preset": "custom", **nest(spec.key, value)})


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.key)
def test_every_key_accepts_its_default(spec):
    default = spec.default.value if isinstance(spec.default, enum.Enum) else spec.default
    assert parse_config(nest(spec.key, default)) == Config()


@pytest.mark.parametrize("where", ["", *sorted({s.key.rsplit(".", 1)[0] for s in SPECS
                                                 if "." in s.key})])
def test_unknown_keys_are_rejected_naming_them(where):
    key = f"{where}.no_such_key" if where else "no_such_key"
    with pytest.raises(ConfigError, match=re.escape(key)):
        parse_config(nest(key, 1))


def test_the_shipped_file_is_valid_and_lists_every_key_with_a_comment():
    assert load_config(ROOT / "config.toml") == Config()
    text = (ROOT / "config.toml").read_text()
    table = tomllib.loads(text)
    for spec in SPECS:
        *sections, key = spec.key.split(".")
        where = table
        for section in sections:
            where = where[section]
        assert key in where, spec.key
    # Every key line follows a comment line, or another key of the same commented group.
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if re.match(r"^\w+ =", line):
            above = lines[i - 1]
            assert above.startswith("#") or re.match(r"^\w+ =", above), line


def test_degree_keys_are_the_only_angles_and_say_so():
    for spec in SPECS:
        assert not spec.key.endswith("_rad"), spec.key
    assert {s.key for s in SPECS if s.key.endswith("_deg")} == {
        "safety.front_cone_deg", "safety.side_cone_inner_deg", "safety.side_cone_outer_deg",
        "car.max_steering_deg", "wall_follow.corner_cone_deg", "joystick.steering_scale_deg",
        "steering.approach_max_deg", "steering.trim_band_deg"}


def test_load_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[pid]\nkp = "fast"\n')
    with pytest.raises(ConfigError, match=r"bad\.toml: pid\.kp"):
        load_config(bad)
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "missing.toml")
    bad.write_text("[pid\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_cross_key_constraints():
    with pytest.raises(ConfigError, match="side_cone_inner_deg"):
        parse_config({"safety": {"side_cone_inner_deg": 40.0, "side_cone_outer_deg": 20.0}})
    with pytest.raises(ConfigError, match="servo_min"):
        parse_config({"actuation": {"servo_min": 0.9, "servo_max": 0.8}})
    with pytest.raises(ConfigError, match="speed_to_erpm_gain"):
        parse_config({"actuation": {"speed_to_erpm_gain": 0.0}})


# -- presets -------------------------------------------------------------------------------------


def test_seed_preset_is_the_reports_numbers_whatever_the_file_says():
    contrary = {"preset": "seed",
                "pid": {"kp": 5.0, "ki": 0.0, "kd": 1.0, "dt_from_scan": True},
                "wall_follow": {"fit": "tls", "lookahead_m": 2.0},
                "safety": {"method": "footprint", "stopping_model": "physical", "latch": True,
                           "min_valid_fraction": 0.9}}
    contrary["safety"] |= {"front_cone_deg": 60.0, "seed_stop_flat_m": 2.0}
    contrary["wall_follow"] |= {"corner_factor": 9.0}
    c = parse_config(contrary)
    assert (c.pid.kp, c.pid.ki, c.pid.kd) == (0.8, 0.2, 0.03)
    assert not (c.pid.dt_from_scan or c.pid.clamp_integral or c.pid.derivative_on_measurement
                or c.pid.limit_output or c.pid.reset_on_mode_change or c.speed.adaptive)
    assert (c.wall_follow.fit.value, c.wall_follow.lookahead_m) == ("ols", 0.0)
    s = c.safety
    assert (s.method.value, s.stopping_model.value, s.speed_source.value, s.latch) == (
        "cones", "seed", "command", False)
    assert (c.wall_follow.corner_factor, c.wall_follow.keep_fraction) == (2.0, 0.5)
    assert (s.front_cone_deg, s.side_cone_inner_deg, s.side_cone_outer_deg) == (30.0, 20.0, 40.0)
    assert (s.cone_lowest_fraction, s.front_min_distance_m, s.side_min_distance_m) == (
        0.25, 0.25, 0.18)
    assert (s.side_stop_front_below_m, s.seed_stop_time_s, s.seed_stop_speed_mps,
            s.seed_stop_flat_m) == (0.8, 0.33, 1.5, 0.85)
    assert c.drive.desired_distance_m == 0.5


def test_a_preset_still_validates_the_values_it_replaces():
    with pytest.raises(ConfigError, match=r"pid\.kp"):
        parse_config({"preset": "seed", "pid": {"kp": -1.0}})


def test_custom_uses_the_file_and_defaults_are_the_best_column():
    assert parse_config({"preset": "custom", "pid": {"kp": 5.0}}).pid.kp == 5.0
    assert parse_config({"preset": "best", "pid": {"kp": 5.0}}).pid.kp == 1.5
    assert parse_config({"preset": "custom"}) == dataclasses.replace(Config(), preset=Preset.CUSTOM)
    defaults = {s.key: (s.default.value if isinstance(s.default, enum.Enum) else s.default)
                for s in SPECS}
    for row in TABLE:
        assert defaults[row.key] == row.best, row.key


def test_the_table_owns_exactly_the_controller_sections():
    controller = {s.key for s in SPECS if s.key.split(".")[0] in
                  ("wall_follow", "pid", "speed", "safety", "steering",
                                               "window", "recovery")}
    assert sorted(row.key for row in TABLE) == sorted(controller)


def test_the_presets_give_their_column():
    assert preset_values(Preset.CUSTOM) == {}
    for preset in (Preset.SEED, Preset.BEST):
        config = parse_config({"preset": preset.value})
        for dotted, value in preset_values(preset).items():
            section, key = dotted.split(".")
            got = getattr(getattr(config, section), key)
            assert (got.value if isinstance(got, enum.Enum) else got) == value, dotted


def test_no_key_is_nan_or_infinite():
    for spec in SPECS:
        if spec.type is float:
            with pytest.raises(ConfigError, match=re.escape(spec.key)):
                parse_config({"preset": "custom", **nest(spec.key, math.nan)})


# --- a key a release removed ------------------------------------------------------------------


@pytest.fixture
def fresh_warnings(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each test sees the removed keys' warnings as a new process would (one per key)."""
    import racecar.config.loading

    monkeypatch.setattr(racecar.config.loading, "_warned", set())


def test_a_removed_key_is_dropped_with_one_warning_naming_it(fresh_warnings, caplog) -> None:
    """Scenario: a config written for 0.1, with `[daemon] rehearse_lead_s` (the rehearsal, removed
    in 0.2.0), loaded twice (a start and a reload). Outcome: the same config as without the key,
    and one warning that names it as removed and ignored."""
    old = {"preset": "best", "daemon": {"rehearse_lead_s": 0.003, "status_period_s": 2.0}}
    with caplog.at_level("WARNING", logger="racecar.config"):
        first, again = parse_config(old), parse_config(old)
    assert first == again == parse_config({"preset": "best", "daemon": {"status_period_s": 2.0}})
    assert first.daemon.status_period_s == 2.0  # the section's other keys still count
    warnings = [r.getMessage() for r in caplog.records]
    assert len(warnings) == 1
    assert "daemon.rehearse_lead_s is removed and ignored" in warnings[0]


def test_a_removed_key_is_not_checked_and_an_unknown_one_still_fails(fresh_warnings) -> None:
    """Scenario: the removed key with a value it never accepted, beside a misspelt key.
    Outcome: the removed key is still only dropped; the misspelt one is an error naming it."""
    assert parse_config({"daemon": {"rehearse_lead_s": "soon"}}) == parse_config({})
    with pytest.raises(ConfigError, match="daemon.rehearse_lead: unknown key"):
        parse_config({"daemon": {"rehearse_lead": 0.003}})


def test_the_shipped_config_has_no_removed_key() -> None:
    shipped = tomllib.loads((ROOT / "config.toml").read_text())
    from racecar.config import REMOVED_KEYS

    for dotted in REMOVED_KEYS:
        section, key = dotted.split(".")
        assert key not in shipped.get(section, {}), dotted
