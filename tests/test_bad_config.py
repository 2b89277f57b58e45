"""Bad config and scenario files, every key, through the command line: exit code 2 and ONE line
that names the key (or the file), before anything is started.

Cases are generated from the schemas, not hand-picked: `racecar.config.schema(Config)` for
`racecar run --config FILE`, and for `racecar sim FILE` the scenario's own sections
(`racecar.sim.scenario`'s header, pose, wall and obstacle sections, `VehicleParams`,
`SimParams`) plus every config key, which a scenario may override. For each key: a value of the
wrong type, and for a bounded key a value below and above its range. Plus an unknown key in
every section, a missing file, a file that is not TOML, a file that is not UTF-8.

Each case is a file written to disk and the real entry point called in-process
(`racecar.cli.main`), its log (`run`) or stderr (`sim`) captured; a handful of cases run as
subprocesses to prove the process's exit code and its single line of output.
"""

from __future__ import annotations

import copy
import enum
import logging
import subprocess
import sys
import typing
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from racecar import cli
from racecar.config import Config, KeySpec, schema, to_toml
from racecar.sim import scenario as scenario_module
from racecar.sim.scenario import SimParams
from racecar.sim.vehicle import VehicleParams

REPO = Path(__file__).resolve().parent.parent
EXIT_CONFIG = 2


# --- the files ----------------------------------------------------------------------------------


def set_key(doc: dict[str, Any], key: str, value: Any) -> dict[str, Any]:
    """A copy of `doc` with dotted `key` ("a.b", "walls[0].points") set to `value`."""
    doc = copy.deepcopy(doc)
    *path, last = key.split(".")
    node: Any = doc
    for part in path:
        name, _, index = part.partition("[")
        node = node.setdefault(name, {})
        if index:
            node = node[int(index.rstrip("]"))]
    node[last] = value
    return doc


# --- bad values from a KeySpec ------------------------------------------------------------------


@dataclass(frozen=True)
class Bad:
    """One bad file: what is wrong, the key the error line must name, and the document."""

    id: str
    named: str  # the error line must start with this after "FILE: "
    doc: dict[str, Any]


def wrong_values(spec: KeySpec) -> Iterator[tuple[str, Any]]:
    """Values of the wrong type for `spec` (and, for a choice, a value that is not one)."""
    tp = spec.type
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        yield "not-a-choice", "no-such-choice"
        yield "wrong-type", 3
    elif typing.get_origin(tp) is tuple:
        yield "wrong-type", "not a list"
    elif tp is bool:
        yield "wrong-type", "yes"
    elif tp is str:
        yield "wrong-type", 42
    elif tp is int:
        yield "wrong-type", "many"
        yield "float-for-int", 1.5
    else:
        yield "wrong-type", "fast"
        yield "bool-for-number", True


def out_of_range(spec: KeySpec) -> Iterator[tuple[str, Any, str]]:
    """(id, value, the key the error names) below and above a bounded key's range."""
    tp, suffix = spec.type, ""
    item = tp
    if typing.get_origin(tp) is tuple:  # a list (of lists) of numbers: spoil the first number
        depth = 0
        while typing.get_origin(item) is tuple:
            item = typing.get_args(item)[0]
            depth += 1
        suffix = "[0]" * depth
    for name, bound, step in (("below", spec.lo, -1), ("above", spec.hi, 1)):
        if bound is None:
            continue
        value: Any = int(bound) + step if item is int else float(bound) + step * max(1.0, abs(bound))
        if item is int and not -2**63 <= value < 2**63:
            continue  # TOML integers are 64-bit: such a value cannot be written in the file
        if suffix:
            value = _nested_default(spec, value)
        yield name, value, spec.key + suffix


def _nested_default(spec: KeySpec, first: float) -> Any:
    """A well-shaped list value for a tuple key whose first number is `first`."""
    if spec.key.endswith("pose"):
        return [first, 0.0, 0.0]
    if spec.key.endswith("center"):
        return [first, 0.0]
    return [[first, 0.0], [1.0, 0.0]]  # a polyline


def bad_cases(specs: list[KeySpec], base: dict[str, Any]) -> list[Bad]:
    cases = []
    for spec in specs:
        for what, value in wrong_values(spec):
            cases.append(Bad(f"{spec.key}:{what}", spec.key, set_key(base, spec.key, value)))
        for what, value, named in out_of_range(spec):
            cases.append(Bad(f"{spec.key}:{what}", named, set_key(base, spec.key, value)))
    return cases


def unknown_key_cases(sections: list[str], base: dict[str, Any]) -> list[Bad]:
    """An unknown key in each section (and at the top level: "bogus")."""
    out = []
    for section in sections:
        key = f"{section}.bogus_key" if section else "bogus_key"
        out.append(Bad(f"{key}:unknown", key, set_key(base, key, 1)))
    return out


# --- racecar run --config FILE ------------------------------------------------------------------

CONFIG_SPECS = list(schema(Config))
CONFIG_SECTIONS = [""] + sorted({s.key.rsplit(".", 1)[0] for s in CONFIG_SPECS if "." in s.key})
CONFIG_CASES = bad_cases(CONFIG_SPECS, {}) + unknown_key_cases(CONFIG_SECTIONS, {})


def run_in_process(argv: list[str], caplog: pytest.LogCaptureFixture,
                   capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    """`racecar.cli.main(argv)`: its exit code and every line it logged or printed."""
    caplog.clear()
    with caplog.at_level(logging.DEBUG):
        code = cli.main(argv)
    out = capsys.readouterr()
    lines = [r.getMessage() for r in caplog.records]
    lines += [line for line in (out.out + out.err).splitlines() if line.strip()]
    return code, lines


def assert_one_line_naming(lines: list[str], prefix: str, named: str) -> None:
    assert len(lines) == 1, lines
    assert "\n" not in lines[0], lines[0]
    assert lines[0].startswith(f"{prefix}{named}"), (lines[0], named)


def test_every_config_key_is_covered() -> None:
    """The generator covers the whole schema: a wrong type for every key, two out-of-range
    values for every key bounded on both sides, an unknown key in every section."""
    ids = {c.id for c in CONFIG_CASES}
    for spec in CONFIG_SPECS:
        assert f"{spec.key}:wrong-type" in ids
        assert (spec.lo is None) == (f"{spec.key}:below" not in ids)
        assert (spec.hi is None) == (f"{spec.key}:above" not in ids)
    assert len(CONFIG_SPECS) > 80 and len(CONFIG_CASES) > 2 * len(CONFIG_SPECS)


@pytest.mark.parametrize("case", CONFIG_CASES, ids=lambda c: c.id)
def test_run_rejects_a_bad_config_key_with_one_line(case: Bad, tmp_path: Path,
                                                    caplog: pytest.LogCaptureFixture,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "config.toml"
    path.write_text(to_toml(case.doc))
    code, lines = run_in_process(["run", "--config", str(path)], caplog, capsys)
    assert code == EXIT_CONFIG, lines
    assert_one_line_naming(lines, f"config: {path}: ", case.named)


def _file_cases(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """Broken files and what their error line must say after "FILE: "."""
    missing = tmp_path / "missing.toml"
    not_toml = tmp_path / "not_toml.toml"
    not_toml.write_text("[lidar\nport = /dev/ttyACM0\n")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage\x80")
    folder = tmp_path / "a_directory.toml"
    folder.mkdir()
    return {"missing": (missing, "no such file"), "not-toml": (not_toml, "not valid TOML"),
            "not-utf8": (binary, "not valid TOML"), "directory": (folder, "cannot read")}


@pytest.mark.parametrize("kind", ["missing", "not-toml", "not-utf8", "directory"])
def test_run_rejects_a_broken_file_with_one_line_naming_it(
        kind: str, tmp_path: Path, caplog: pytest.LogCaptureFixture,
        capsys: pytest.CaptureFixture[str]) -> None:
    path, says = _file_cases(tmp_path)[kind]
    code, lines = run_in_process(["run", "--config", str(path)], caplog, capsys)
    assert code == EXIT_CONFIG, lines
    assert_one_line_naming(lines, f"config: {path}: ", says)


# --- racecar sim FILE ---------------------------------------------------------------------------

VALID_SCENARIO: dict[str, Any] = {
    "name": "bad-input base", "duration_s": 1.0, "lidar": "UST-10LX", "seed": 1,
    "car": {"pose": [0.0, 0.0, 0.0]},
    "walls": [{"points": [[-1.0, 1.0], [10.0, 1.0]]}],
    "obstacles": [{"center": [5.0, 0.0], "radius_m": 0.2, "appear_within_m": 1.0,
                   "path": [[5.0, 1.0], [5.0, 0.0]], "speed_mps": 0.5}],
}
# The scenario's own sections (private dataclasses of racecar.sim.scenario: the schema there is)
# and every config key a scenario may set over config.toml: all but [lidar], whose name is the
# scenario's lidar model (the lock-step simulator has no port to configure).
SCENARIO_SPECS = [
    *schema(scenario_module._Header),
    *schema(scenario_module._Pose, "car"),
    *schema(scenario_module._Wall, "walls[0]"),
    *schema(scenario_module._Obstacle, "obstacles[0]"),
    *schema(VehicleParams, "vehicle"),
    *schema(SimParams, "sim"),
    *(s for s in CONFIG_SPECS if not s.key.startswith("lidar.")),
]
SCENARIO_SECTIONS = ["walls[0]", "obstacles[0]", "vehicle", "sim",
                     *(s for s in CONFIG_SECTIONS if s != "lidar")]
SCENARIO_CASES = (bad_cases(SCENARIO_SPECS, VALID_SCENARIO)
                  + unknown_key_cases(SCENARIO_SECTIONS, VALID_SCENARIO))


def test_every_scenario_key_is_covered() -> None:
    ids = {c.id for c in SCENARIO_CASES}
    for spec in SCENARIO_SPECS:
        assert f"{spec.key}:wrong-type" in ids
    own = {s.key for s in SCENARIO_SPECS} - {s.key for s in CONFIG_SPECS}
    assert {s.key for s in CONFIG_SPECS if not s.key.startswith("lidar.")} <= {
        s.key for s in SCENARIO_SPECS}
    assert {"name", "duration_s", "lidar", "seed", "car.pose", "walls[0].points",
            "obstacles[0].center", "sim.range_noise_m", "vehicle.max_decel_mps2"} <= own


@pytest.mark.parametrize("case", SCENARIO_CASES, ids=lambda c: c.id)
def test_sim_rejects_a_bad_scenario_key_with_one_line(case: Bad, tmp_path: Path,
                                                     caplog: pytest.LogCaptureFixture,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "scenario.toml"
    path.write_text(to_toml(case.doc))
    code, lines = run_in_process(["sim", str(path), "--config", str(REPO / "config.toml")],
                                 caplog, capsys)
    assert code == EXIT_CONFIG, lines
    assert_one_line_naming(lines, f"racecar sim: {path}: ", case.named)


def test_the_valid_scenario_base_is_valid() -> None:
    """The base the bad cases spoil one key at a time must itself load (else every case above
    would pass for the wrong reason)."""
    scenario_module.parse_scenario(copy.deepcopy(VALID_SCENARIO))


@pytest.mark.parametrize("missing", ["name", "obstacles[0].center"])
def test_sim_names_a_missing_required_key(missing: str, tmp_path: Path,
                                          caplog: pytest.LogCaptureFixture,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    doc = copy.deepcopy(VALID_SCENARIO)
    if missing == "name":
        del doc["name"]
    else:
        del doc["obstacles"][0]["center"]
    path = tmp_path / "scenario.toml"
    path.write_text(to_toml(doc))
    code, lines = run_in_process(["sim", str(path)], caplog, capsys)
    assert code == EXIT_CONFIG
    assert_one_line_naming(lines, f"racecar sim: {path}: ", f"{missing}: required")


@pytest.mark.parametrize("kind", ["missing", "not-toml", "not-utf8", "directory"])
def test_sim_rejects_a_broken_file_with_one_line_naming_it(
        kind: str, tmp_path: Path, caplog: pytest.LogCaptureFixture,
        capsys: pytest.CaptureFixture[str]) -> None:
    path, says = _file_cases(tmp_path)[kind]
    code, lines = run_in_process(["sim", str(path)], caplog, capsys)
    assert code == EXIT_CONFIG, lines
    assert_one_line_naming(lines, f"racecar sim: {path}: ", says)


# --- the real processes -------------------------------------------------------------------------


def test_the_processes_exit_2_with_one_line(tmp_path: Path) -> None:
    """A few of the cases above as real `racecar` processes, started together: exit status 2
    and exactly one line of output (stdout and stderr together), naming the key or the file."""
    files = _file_cases(tmp_path)
    picks = {
        "lidar.baudrate:wrong-type": ("run", "lidar.baudrate"),
        "safety.brake_decel_mps2:above": ("run", "safety.brake_decel_mps2"),
        "drive.bogus_key:unknown": ("run", "drive.bogus_key"),
    }
    jobs: list[tuple[list[str], str]] = []
    by_id = {c.id: c for c in CONFIG_CASES}
    for case_id, (_, named) in picks.items():
        path = tmp_path / f"{case_id.replace(':', '_')}.toml"
        path.write_text(to_toml(by_id[case_id].doc))
        jobs.append((["run", "--config", str(path)], f"{path}: {named}"))
    jobs.append((["run", "--config", str(files["missing"][0])], f"{files['missing'][0]}: no such"))
    jobs.append((["run", "--config", str(files["not-toml"][0])],
                 f"{files['not-toml'][0]}: not valid TOML"))
    scen = {c.id: c for c in SCENARIO_CASES}["sim.range_noise_m:above"]
    path = tmp_path / "scenario.toml"
    path.write_text(to_toml(scen.doc))
    jobs.append((["sim", str(path)], f"{path}: sim.range_noise_m"))
    procs = [(subprocess.Popen([sys.executable, "-m", "racecar", *argv], cwd=REPO,
                               stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True), named)
             for argv, named in jobs]
    for proc, named in procs:
        out, _ = proc.communicate(timeout=30)
        lines = [line for line in out.splitlines() if line.strip()]
        assert proc.returncode == EXIT_CONFIG, (proc.args, out)
        assert len(lines) == 1 and named in lines[0], (proc.args, out)
