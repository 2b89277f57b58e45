"""The systemd unit and udev rules: the settings the daemon's safety relies on, and the
hardening figures `systemd-analyze` gives them (where systemd-analyze exists)."""

from __future__ import annotations

import configparser
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SYSTEMD = Path(__file__).resolve().parent.parent / "systemd"
UNIT = SYSTEMD / "racecar.service"
DROP_IN = SYSTEMD / "racecar.service.d" / "ethernet-lidar.conf"
LIVE_VIEW = SYSTEMD / "racecar.service.d" / "live-view.conf"
ANALYZE = shutil.which("systemd-analyze")


def settings(*paths: Path) -> dict[str, list[str]]:
    """[Service] assignments in order, as systemd reads a unit and its drop-ins."""
    out: dict[str, list[str]] = {}
    for path in paths:
        parser = configparser.ConfigParser(strict=False, interpolation=None,
                                           dict_type=dict, allow_no_value=True)
        parser.optionxform = str  # type: ignore[assignment,method-assign]
        section = None
        for line in path.read_text().splitlines():
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            if line.startswith("["):
                section = line
                continue
            if section == "[Service]":
                key, _, value = line.partition("=")
                out.setdefault(key, []).append(value)
    return out


def test_unit_restarts_watches_and_reloads() -> None:
    s = settings(UNIT)
    assert s["Type"] == ["notify"]
    assert s["Restart"] == ["on-failure"]  # a crash (exit 1) or a watchdog kill restarts it
    assert s["WatchdogSec"] and float(s["WatchdogSec"][0].rstrip("s")) <= 2.0
    assert "-HUP" in s["ExecReload"][0]
    assert s["ExecStart"][0].split()[1:3] == ["run", "--config"]


def test_unit_is_confined_to_the_serial_devices() -> None:
    s = settings(UNIT)
    assert s["DynamicUser"] == ["yes"]
    assert s["SupplementaryGroups"] == ["dialout input racecar"]  # serial, joystick, config
    assert s["NoNewPrivileges"] == ["yes"] and s["CapabilityBoundingSet"] == [""]
    assert s["ProtectSystem"] == ["strict"] and s["PrivateNetwork"] == ["yes"]
    assert s["DevicePolicy"] == ["closed"]
    assert sorted(s["DeviceAllow"]) == ["char-input r", "char-ttyACM rw", "char-ttyUSB rw"]
    assert s["RestrictAddressFamilies"] == ["AF_UNIX"]  # sd_notify only
    assert s["UMask"] == ["0077"]


def test_the_run_logs_go_to_the_state_directory_only() -> None:
    """The [log] default folder is inside the one directory the unit may write, mode 0700."""
    from racecar.config import LogConfig

    s = settings(UNIT)
    assert s["StateDirectory"] == ["racecar"] and s["StateDirectoryMode"] == ["0700"]
    assert LogConfig().folder.startswith("/var/lib/racecar/")


def test_the_live_view_drop_in_opens_loopback_only() -> None:
    """The live view listens on 127.0.0.1 by default, and its drop-in allows only loopback."""
    from racecar.config import LiveViewConfig

    s = settings(UNIT, LIVE_VIEW)
    assert s["PrivateNetwork"][-1] == "no"
    assert s["IPAddressDeny"][-1] == "any" and s["IPAddressAllow"] == ["localhost"]
    assert LiveViewConfig().host == "127.0.0.1" and not LiveViewConfig().enabled


def test_ethernet_drop_in_opens_one_peer_only() -> None:
    s = settings(UNIT, DROP_IN)
    assert s["PrivateNetwork"][-1] == "no"
    assert s["RestrictAddressFamilies"][-2:] == ["", "AF_UNIX AF_INET"]
    assert s["IPAddressDeny"][-1] == "any" and s["IPAddressAllow"] == ["192.168.0.10/32"]


def test_udev_rules_name_both_devices() -> None:
    rules = [line for line in (SYSTEMD / "99-racecar.rules").read_text().splitlines()
             if line.strip() and not line.startswith("#")]
    assert len(rules) == 2
    assert re.search(r'ATTRS\{idVendor\}=="15d1".*SYMLINK\+="sensors/hokuyo"', rules[0])
    assert re.search(r'ATTRS\{idVendor\}=="0483".*SYMLINK\+="sensors/vesc"', rules[1])
    assert all('TAG+="systemd"' in rule and 'GROUP="dialout"' in rule for rule in rules)


def exposure(unit_dir: Path) -> float:
    assert ANALYZE is not None
    result = subprocess.run([ANALYZE, "security", "--offline=true", str(unit_dir / "racecar.service")],
                            capture_output=True, text=True, timeout=60)
    match = re.search(r"Overall exposure level for racecar.service: ([0-9.]+)", result.stdout)
    assert match, result.stdout + result.stderr
    return float(match.group(1))


def install(tmp_path: Path, *, drop_in: Path | None) -> Path:
    """A copy of the unit whose ExecStart names an executable that exists here."""
    text = UNIT.read_text().replace("/opt/racecar/.venv/bin/racecar",
                                    str(Path(sys.executable).parent / "racecar"))
    (tmp_path / "racecar.service").write_text(text)
    if drop_in is not None:
        (tmp_path / "racecar.service.d").mkdir()
        shutil.copy(drop_in, tmp_path / "racecar.service.d")
    return tmp_path


@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_rates_the_usb_unit_safe(tmp_path: Path) -> None:
    figure = exposure(install(tmp_path, drop_in=None))
    print(f"USB unit exposure {figure}")
    assert figure <= 1.0


@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_rates_the_ethernet_drop_in(tmp_path: Path) -> None:
    figure = exposure(install(tmp_path, drop_in=DROP_IN))
    print(f"Ethernet-lidar unit exposure {figure}")
    assert figure <= 1.5  # one TCP peer costs 0.8 (PrivateNetwork, AF_INET); docs/car.md quotes it


@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_rates_the_live_view_drop_in(tmp_path: Path) -> None:
    figure = exposure(install(tmp_path, drop_in=LIVE_VIEW))
    print(f"live-view unit exposure {figure}")
    assert figure <= 1.5  # loopback only; docs/car.md quotes it


@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verify_passes(tmp_path: Path) -> None:
    unit_dir = install(tmp_path, drop_in=None)
    result = subprocess.run([ANALYZE, "verify", str(unit_dir / "racecar.service")],
                            capture_output=True, text=True, timeout=60)
    # Only our own unit is judged: the host's other units may have their own complaints.
    ours = [line for line in (result.stdout + result.stderr).splitlines() if "racecar" in line]
    assert ours == [], ours
