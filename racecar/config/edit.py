"""Edit values in a config file in place, keeping everything else of it as a person wrote it.

`set_values(path, {"actuation.duty_per_mps": 0.072, ...})` changes exactly those values:
comments, key order, blank lines and formatting stay (tomlkit, the `calibrate` extra), and a
key the file lacks is added at the end of its section (the section at the end of the file if it
lacks that too). The order of operations keeps the old file whole whatever fails:

1. the new text is made and validated with the normal loader (`racecar.config.load_config`),
   from a temporary file beside the config, so a value out of range is refused naming the key
   and the config is not touched;
2. the old file is copied to `PATH.bak` (its mode kept);
3. the temporary file, written and fsynced in full (a full disk fails here, before anything
   is replaced), takes the config's mode, owner and group, and replaces it with one `rename`,
   which is atomic. The owner matters on the car: `sudo racecar calibrate --write` makes the
   temporary file as root, and the config is root:racecar 0640, read by the service through
   the `racecar` group; a file left root:root would lock the service out of its own config.

What it must not do: decide values (the caller measured them) or know what a section means.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

from racecar.config.loading import load_config
from racecar.errors import ConfigError, install_hint


def tomlkit_module() -> ModuleType:
    """tomlkit, or a ConfigError saying how to install it: a caller about to spend minutes on
    values it will write (`racecar calibrate --write`) asks first."""
    try:
        import tomlkit
    except ImportError:
        raise ConfigError(f"writing the config needs tomlkit: {install_hint('calibrate')}") \
            from None
    return tomlkit


def edited_text(text: str, values: Mapping[str, Any]) -> str:
    """`text` (a TOML document) with each dotted `section.key` set to its value."""
    tomlkit = tomlkit_module()
    doc = tomlkit.parse(text)
    for dotted, value in values.items():
        section, key = dotted.split(".")
        if section not in doc:
            doc[section] = tomlkit.table()
        table = doc[section]
        if key in table:
            table[key] = value  # tomlkit keeps the item's trailing comment and position
        else:
            table.add(key, value)
    return tomlkit.dumps(doc)


def set_values(path: str | Path, values: Mapping[str, Any]) -> Path:
    """Write `values` into the config file at `path` (see the module docstring). Returns the
    backup's path. Raises ConfigError (the new file would not load) or OSError (it could not be
    written); in both cases the file at `path` is as it was."""
    path = Path(path)
    new = edited_text(path.read_text(encoding="utf-8"), values)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".new", dir=path.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            out.write(new)
            out.flush()
            os.fsync(out.fileno())
        try:
            load_config(tmp)
        except ConfigError as err:
            raise ConfigError(str(err).replace(str(tmp), str(path))) from None
        backup = path.with_name(path.name + ".bak")
        shutil.copy2(path, backup)
        shutil.copymode(path, tmp)
        _copy_owner(path, tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return backup


def _copy_owner(source: Path, target: Path) -> None:
    """`target` owned as `source` is; an OSError if this process may not give it so (the
    caller then leaves the config as it was)."""
    want, have = source.stat(), target.stat()
    if (have.st_uid, have.st_gid) != (want.st_uid, want.st_gid):
        os.chown(target, want.st_uid, want.st_gid)


def _fsync_dir(folder: Path) -> None:
    """Make the rename itself durable (a power loss must not bring the old name back empty)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
