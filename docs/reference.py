"""The generated parts of the documentation: every config key, and every command's `--help`.

MkDocs runs this file as a hook (`hooks:` in mkdocs.yml). A page holding one of the marker lines
of `MARKERS` (and, up to the `END` line, a note for whoever reads the file as it is) gets the
generated text in their place at every build, so the reference cannot drift from the code:

- `config_reference()`: every key the loader accepts, section by section, from the schema
  (`racecar.config.schema(Config)`: type, default, bounds, description; each section's
  docstring), with the values the `seed` and `best` presets set, and the removed keys the loader
  still tolerates. A section added to `racecar.config.sections.Config` appears with no edit here.
- `cli_reference()`: `racecar --help` and each subcommand's, exactly as argparse prints them at
  `HELP_COLUMNS` columns (`racecar.cli._build_parser()`).

tests/test_docs.py checks the first against the loader both ways and the second against the
`racecar` command itself.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import io
import os
import typing
from collections.abc import Iterator, Mapping
from typing import Any

HELP_COLUMNS = 80
MARKERS = {
    "<!-- generated: config reference -->": "config_reference",
    "<!-- generated: command line -->": "cli_reference",
}
END = "<!-- end generated -->"


def on_page_markdown(markdown: str, **_: Any) -> str:
    """MkDocs hook: from each marker line to the next END line (a note for whoever reads the
    file as it is), replaced by the text the marker names."""
    for marker, name in MARKERS.items():
        start = markdown.find(marker)
        if start >= 0:
            end = markdown.index(END, start) + len(END)
            markdown = markdown[:start] + globals()[name]() + markdown[end:]
    return markdown


# -- the configuration ------------------------------------------------------------------------


def _sections() -> Iterator[tuple[str, type]]:
    """The config file's tables: (name, the dataclass that declares its keys), in file order."""
    from racecar.config import Config

    hints = typing.get_type_hints(Config)
    for f in dataclasses.fields(Config):
        if dataclasses.is_dataclass(hints[f.name]):
            yield f.name, hints[f.name]


def _value(value: Any) -> str:
    """A value as it is written in config.toml."""
    from racecar.config import to_toml

    if isinstance(value, Mapping):  # a table passed through (a controller's options)
        return "{" + ", ".join(f"{k} = {_value(v)}" for k, v in value.items()) + "}"
    return to_toml({"v": value}).split(" = ", 1)[1].strip()


def _allowed(spec: Any) -> str:
    if isinstance(spec.type, type) and issubclass(spec.type, enum.Enum):
        return ", ".join(f"`{_value(m)}`" for m in spec.type)
    if spec.type is bool:
        return "`true`, `false`"
    if spec.type is str:
        return "text"
    bounds = (f"{_number(spec.lo)} to {_number(spec.hi)}"
              if spec.lo is not None and spec.hi is not None else "")
    if typing.get_origin(spec.type) is tuple:
        return "a list of numbers" + (f", each {bounds}" if bounds else "")
    kind = "an integer" if spec.type is int else "a number"
    return f"{kind}, {bounds}" if bounds else kind


def _number(x: float) -> str:
    return f"{x:,.0f}" if abs(x) >= 1e5 else f"{x:g}"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _key_rows(specs: list[Any], prefix: str) -> list[str]:
    from racecar.config.presets import Preset, preset_values

    seed, best = preset_values(Preset.SEED), preset_values(Preset.BEST)
    rows = ["| key | default | allowed | what it is |", "| --- | --- | --- | --- |"]
    for spec in specs:
        doc = spec.doc
        if spec.key in seed:
            doc += f"; *set by the preset: seed `{_value(seed[spec.key])}`, best " \
                   f"`{_value(best[spec.key])}`*"
        name = spec.key[len(prefix):]
        rows.append(f"| `{name}` | `{_cell(_value(spec.default))}` | {_cell(_allowed(spec))} "
                    f"| {_cell(doc)} |")
    return rows


def config_reference() -> str:
    """Markdown: every key of config.toml, by section (see the module docstring)."""
    from racecar.config import REMOVED_KEYS, Config, schema

    specs = list(schema(Config))
    out = ["## Top level", "", *_key_rows([s for s in specs if "." not in s.key], ""), ""]
    for name, section in _sections():
        doc = " ".join((section.__doc__ or "").split())
        out += [f"## [{name}] {{#{name}}}", "", doc, "",
                *_key_rows([s for s in specs if s.key.startswith(name + ".")], name + "."), ""]
    out += ["## Removed keys", "",
            "The loader still accepts these for one release, with one warning naming each; "
            "after that they are unknown keys, which are an error like any other.", "",
            "| key | why |", "| --- | --- |",
            *(f"| `{key}` | {_cell(why)} |" for key, why in REMOVED_KEYS.items()), ""]
    return "\n".join(out)


# -- the command line -------------------------------------------------------------------------


def help_text(*argv: str) -> str:
    """What `racecar ARGV --help` prints, at HELP_COLUMNS columns."""
    from racecar.cli import _build_parser

    out = io.StringIO()
    saved = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(HELP_COLUMNS)  # argparse wraps to the terminal's width
    try:
        with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
            _build_parser().parse_args([*argv, "--help"])
    finally:
        if saved is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = saved
    return out.getvalue().rstrip("\n")


def cli_reference() -> str:
    """Markdown: `racecar --help`, then one section a subcommand with its `--help`."""
    from racecar.cli import COMMANDS

    out = ["## racecar", "", "```text", help_text(), "```", ""]
    for command in COMMANDS:
        out += [f"## racecar {command.name}", "", "```text", help_text(command.name), "```", ""]
    return "\n".join(out)
