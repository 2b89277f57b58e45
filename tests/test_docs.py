"""The documentation against the code: the generated references, the README, the docs' scripts.

The configuration page and the command-line page are generated at build time by
`docs/reference.py` (a MkDocs hook). These tests render them as the build does and compare them
with what the loader accepts and what `racecar ... --help` prints, each found independently of
the generator: the loader's keys from its own refusals of an unknown key, the help texts from
the command run as a user runs it.
"""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
import tomllib
import typing
from pathlib import Path
from typing import Any

import pytest
from benchmark_scripts import load

import racecar.config
from racecar.cli import COMMANDS
from racecar.config import REMOVED_KEYS, ConfigError, parse_config, param

REPO = Path(__file__).resolve().parent.parent
reference = load("reference", "docs")


def rendered(page: str) -> str:
    """A docs page as the build renders it (the hook's replacements made)."""
    return reference.on_page_markdown((REPO / "docs" / page).read_text(encoding="utf-8"))


def listed_keys(markdown: str) -> dict[str, str]:
    """Every config key the page's tables list, dotted, with its default as written."""
    keys: dict[str, str] = {}
    section = None
    for line in markdown.splitlines():
        heading = re.match(r"## (?:\[(\w+)\]|Top level)", line)
        if heading:
            section = heading.group(1)
        elif line.startswith("## "):
            section = "(not keys)"
        row = re.match(r"\| `(\w+)` \| `(.*?)` \|", line)
        if row and section != "(not keys)":
            name = row.group(1) if section is None else f"{section}.{row.group(1)}"
            keys[name] = row.group(2).replace("\\|", "|")
    return keys


def known_names(table: dict[str, Any]) -> list[str]:
    """The names the loader accepts where `table` puts an unknown one, from its refusal."""
    with pytest.raises(ConfigError) as refused:
        parse_config(table)
    match = re.search(r"unknown key \(known: (.*)\)$", str(refused.value))
    assert match, str(refused.value)
    return match.group(1).split(", ")


def loader_keys() -> set[str]:
    """Every dotted key the loader accepts, asked of the loader: an unknown name at the top,
    then inside each table the top names."""
    keys = set()
    for name in known_names({"no_such_key": 1}):
        try:
            inner = known_names({name: {"no_such_key": 1}})
        except AssertionError:  # not a table: the refusal is of the value, not of a key
            keys.add(name)
            continue
        keys.update(f"{name}.{key}" for key in inner)
    return keys


def test_the_configuration_page_lists_exactly_the_keys_the_loader_accepts() -> None:
    """Scenario: the configuration page as the build renders it, and the loader asked which
    keys it accepts (by its refusals of an unknown one). Outcome: the same keys both ways."""
    page = listed_keys(rendered("configuration.md"))
    accepted = loader_keys()
    print(f"{len(page)} keys on the page, {len(accepted)} accepted by the loader")
    assert sorted(accepted - set(page)) == [], "accepted by the loader, missing from the page"
    assert sorted(set(page) - accepted) == [], "on the page, refused by the loader"


def test_every_default_on_the_configuration_page_is_the_loaders_default() -> None:
    """Scenario: each key's default as the page writes it. Action: a config setting that key
    to it alone (preset custom, so that no preset replaces it). Outcome: it loads, and gives
    the same config as an empty file."""
    empty = parse_config({"preset": "custom"})
    for key, default in listed_keys(rendered("configuration.md")).items():
        value = tomllib.loads(f"v = {default}")["v"]
        table: dict[str, Any] = {"preset": "custom"}
        if "." in key:
            section, name = key.split(".")
            table[section] = {name: value}
        elif key != "preset":
            table[key] = value
        assert parse_config(table) == empty, key


def test_the_configuration_page_names_each_removed_key() -> None:
    page = rendered("configuration.md")
    removed = page[page.index("## Removed keys"):]
    assert REMOVED_KEYS and all(f"`{key}`" in removed for key in REMOVED_KEYS)


def test_a_new_config_section_appears_on_the_page_with_no_edit(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Scenario: another section added to the config's schema, as engineers do (`[parking]`).
    Action: render the page. Outcome: the section, its docstring and its key are there, and the
    sections already there still are."""

    @dataclasses.dataclass(frozen=True)
    class ParkingConfig:
        """`[parking]`: where the car waits when it is done."""

        spot_m: float = param(0.3, lo=0.0, hi=2.0, doc="distance from the wall to park at, m")

    hints = typing.get_type_hints(racecar.config.Config)
    fields = [(f.name, hints[f.name], f) for f in dataclasses.fields(racecar.config.Config)]
    grown = dataclasses.make_dataclass(
        "Config", [*fields, ("parking", ParkingConfig,
                             dataclasses.field(default_factory=ParkingConfig))], frozen=True)
    monkeypatch.setattr(racecar.config, "Config", grown)
    page = rendered("configuration.md")
    assert "## [parking] {#parking}" in page and "where the car waits when it is done" in page
    assert listed_keys(page)["parking.spot_m"] == "0.3"
    assert "## [safety] {#safety}" in page


def help_of(*argv: str) -> str:
    """What `racecar ARGV --help` prints, run as a user runs it, at the page's width."""
    env = {**os.environ, "COLUMNS": str(reference.HELP_COLUMNS)}
    done = subprocess.run([sys.executable, "-m", "racecar", *argv, "--help"], cwd=REPO,
                          capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode == 0, done.stderr
    return done.stdout.rstrip("\n")


def test_the_command_line_page_is_what_help_prints() -> None:
    """Scenario: the command-line page as the build renders it. Action: `racecar --help` and
    `racecar COMMAND --help` for every command, run in a process of their own. Outcome: each
    text is on the page, whole, as a block of its own under the command's heading."""
    page = rendered("cli.md")
    for argv in [(), *((c.name,) for c in COMMANDS)]:
        heading = "## " + " ".join(("racecar", *argv))
        assert f"{heading}\n\n```text\n{help_of(*argv)}\n```" in page, heading


def test_no_help_text_is_a_module_docstring() -> None:
    """Each command's help describes it for its user: none is its module's docstring, which is
    written for developers ("This module owns ...")."""
    for command in COMMANDS:
        text = help_of(command.name)
        assert "This module" not in text, command.name
        doc = (command.module.__doc__ or "").strip().splitlines()[0]
        assert doc not in text, command.name


def test_step_response_help_prints_help_and_computes_nothing(tmp_path: Path) -> None:
    """`docs/step_response.py --help` prints its usage and exits, without running the starts
    or drawing the figure."""
    figure = REPO / "docs" / "results" / "figures" / "step_response.png"
    before = figure.stat().st_mtime_ns
    done = subprocess.run([sys.executable, str(REPO / "docs" / "step_response.py"), "--help"],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.startswith("usage: step_response.py")
    assert "| start |" not in done.stdout and figure.stat().st_mtime_ns == before


def test_the_readme_is_a_front_door() -> None:
    """The README: at most 200 lines, no UTC times, no issue numbers, and every link into the
    repository names a file that exists."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    assert not re.search(r"\bUTC\b|\bissues? \d+|#\d+\b", text)
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text)
    local = [link for link in links if "://" not in link]
    assert local and [link for link in local if not (REPO / link).exists()] == []


def test_ci_runs_the_readmes_test_command_as_it_is_written() -> None:
    """The README's quick-start command that runs the suite is a line of `.ci/run`, to the
    letter, and `.ci/run` also checks the layers and builds the site strictly."""
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```sh\n(.*?)```", readme, flags=re.S)
    (command,) = [line for block in blocks for line in block.splitlines() if "pytest" in line]
    ci = (REPO / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert command in ci
    assert ".venv/bin/lint-imports" in ci
    assert any("mkdocs build --strict" in line for line in ci)
