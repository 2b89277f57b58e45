"""`racecar calibrate --write`'s edit of the config file: only the measured values change, every
comment and line of `config.toml` stays, and a bad write leaves the old file as it was."""

from __future__ import annotations

import difflib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from racecar.config import load_config
from racecar.config.edit import set_values
from racecar.errors import ConfigError

REPO = Path(__file__).resolve().parent.parent
MEASURED = {"actuation.speed_to_erpm_gain": 3920.0, "actuation.duty_per_mps": 0.07506,
            "actuation.steering_to_servo_gain": -1.434, "actuation.steering_to_servo_offset": 0.58346,
            "safety.max_accel_mps2": 3.25, "safety.brake_decel_mps2": 4.29,
            "safety.actuation_delay_s": 0.0462}


def changed_lines(old: str, new: str) -> tuple[list[str], list[str]]:
    diff = list(difflib.unified_diff(old.splitlines(), new.splitlines(), lineterm="", n=0))
    removed = [d[1:] for d in diff if d.startswith("-") and not d.startswith("---")]
    added = [d[1:] for d in diff if d.startswith("+") and not d.startswith("+++")]
    return removed, added


def test_only_the_measured_values_change(tmp_path: Path) -> None:
    config = tmp_path / "config.toml"
    shutil.copy(REPO / "config.toml", config)
    config.chmod(0o640)
    old = config.read_text()
    backup = set_values(config, MEASURED)
    new = config.read_text()
    removed, added = changed_lines(old, new)
    names = [key.split(".")[1] for key in MEASURED]
    assert sorted(line.split(" = ")[0] for line in removed) == sorted(names)
    assert sorted(added) == sorted(f"{key.split('.')[1]} = {value!r}" for key, value in MEASURED.items())
    assert [line for line in old.splitlines() if line.lstrip().startswith("#")] == \
        [line for line in new.splitlines() if line.lstrip().startswith("#")]
    assert backup.read_text() == old and config.stat().st_mode & 0o777 == 0o640
    loaded = load_config(config)
    assert (loaded.actuation.duty_per_mps, loaded.safety.brake_decel_mps2) == (0.07506, 4.29)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.toml", "config.toml.bak"]


@pytest.mark.skipif(os.geteuid() != 0, reason="giving a file another owner needs root")
def test_the_config_keeps_its_owner_and_group(tmp_path: Path) -> None:
    """Scenario: the config as installed on the car, root:racecar 0640 (here another group
    than root's), edited by root (`sudo racecar calibrate --write`). Outcome: the new file has
    the same owner, group and mode, so the service, which reads it through the group, still
    can."""
    config = tmp_path / "config.toml"
    shutil.copy(REPO / "config.toml", config)
    group = 65534 if os.getgid() != 65534 else 1  # nogroup: any group but the process's own
    os.chown(config, 0, group)
    config.chmod(0o640)
    set_values(config, MEASURED)
    st = config.stat()
    assert (st.st_uid, st.st_gid, st.st_mode & 0o777) == (0, group, 0o640)


def test_a_value_out_of_range_leaves_the_file_untouched(tmp_path: Path) -> None:
    config = tmp_path / "config.toml"
    shutil.copy(REPO / "config.toml", config)
    old = config.read_bytes()
    with pytest.raises(ConfigError, match=rf"^{config}: safety.brake_decel_mps2 = 50.0: must be between"):
        set_values(config, {**MEASURED, "safety.brake_decel_mps2": 50.0})
    assert config.read_bytes() == old
    assert [p.name for p in tmp_path.iterdir()] == ["config.toml"]  # no backup, no temporary file


def test_a_full_disk_leaves_the_file_untouched(tmp_path: Path) -> None:
    """The write of the new file fails part way (a file size limit of 4 KiB stands in for a
    full disk: the kernel refuses the rest with EFBIG, as it would with ENOSPC)."""
    config = tmp_path / "config.toml"
    shutil.copy(REPO / "config.toml", config)
    old = config.read_bytes()
    assert len(old) > 4096
    code = ("import resource, signal, sys\n"
            "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))\n"
            "from racecar.config.edit import set_values\n"
            "try:\n"
            "    set_values(sys.argv[1], {'safety.brake_decel_mps2': 4.29})\n"
            "except OSError as err:\n"
            "    print(err.strerror)\n")
    result = subprocess.run([sys.executable, "-c", code, str(config)], capture_output=True,
                            text=True, timeout=60, cwd=REPO)
    assert result.stdout.strip() == "File too large", result.stderr
    assert config.read_bytes() == old
    assert [p.name for p in tmp_path.iterdir()] == ["config.toml"]


def test_a_key_the_file_lacks_is_added_to_its_section(tmp_path: Path) -> None:
    config = tmp_path / "config.toml"
    config.write_text('# my car\n[actuation]\nmode = "erpm"  # the VESC\'s speed loop\n\n[lidar]\nport = "/dev/x"\n')
    set_values(config, {"actuation.speed_to_erpm_gain": 3920.0, "safety.brake_decel_mps2": 4.29})
    text = config.read_text()
    assert text.startswith('# my car\n[actuation]\nmode = "erpm"  # the VESC\'s speed loop\n'
                           'speed_to_erpm_gain = 3920.0\n')
    loaded = load_config(config)
    assert (loaded.actuation.speed_to_erpm_gain, loaded.safety.brake_decel_mps2) == (3920.0, 4.29)
