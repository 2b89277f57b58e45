"""`racecar check`: both devices answer, or one line names the one that does not."""

from __future__ import annotations

import asyncio
import subprocess
import sys
from pathlib import Path

from drivers.emulated.hokuyo import EmulatedHokuyo
from drivers.emulated.ports import PtyPort, TcpPort
from drivers.emulated.vesc import EmulatedVesc

REPO = Path(__file__).resolve().parent.parent


async def check(config: Path) -> tuple[int, str, str]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "racecar", "check", "--config", str(config),
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, cwd=str(REPO))
    out, err = await asyncio.wait_for(proc.communicate(), 30)
    assert proc.returncode is not None
    return proc.returncode, out.decode(), err.decode()


def write(path: Path, lidar: str, vesc: str) -> Path:
    path.write_text(f'[lidar]\nport = "{lidar}"\nanswer_timeout_s = 0.3\n\n'
                    f'[vesc]\nport = "{vesc}"\nanswer_timeout_s = 0.3\n')
    return path


def test_emulated_devices_answer() -> None:
    result = subprocess.run([sys.executable, "-m", "racecar", "check", "--emulated"],
                            capture_output=True, text=True, timeout=60, cwd=REPO)
    assert result.returncode == 0, result.stderr
    assert "PP    UST-10LX: 1081 steps over 270.0 deg" in result.stdout
    assert "scan  1081 beams" in result.stdout and "firmware 5.03" in result.stdout


def test_ethernet_lidar_over_tcp_and_usb_vesc(tmp_path: Path) -> None:
    async def scenario() -> tuple[int, str, str]:
        async with TcpPort(EmulatedHokuyo("UTM-30LX")) as lidar, \
                PtyPort(EmulatedVesc(firmware=(3, 40)), link_dir=str(tmp_path), name="vesc") as vesc:
            return await check(write(tmp_path / "c.toml", lidar.url, vesc.path))

    code, out, err = asyncio.run(scenario())
    assert code == 0, err
    assert "UTM-30LX-EW: 1081 steps" in out and "firmware 3.40" in out


def test_missing_vesc_is_named(tmp_path: Path) -> None:
    async def scenario() -> tuple[int, str, str]:
        async with PtyPort(EmulatedHokuyo("URG-04LX"), link_dir=str(tmp_path), name="hokuyo") as lidar:
            return await check(write(tmp_path / "c.toml", lidar.path, str(tmp_path / "no-vesc")))

    code, out, err = asyncio.run(scenario())
    assert code == 1
    assert "URG-04LX" in out  # the lidar was checked first, and answered
    assert err.startswith("racecar check: vesc ") and "no-vesc" in err and err.count("\n") == 1


def test_silent_lidar_is_named(tmp_path: Path) -> None:
    class Silent(EmulatedHokuyo):
        def data_received(self, data: bytes) -> None:
            pass  # a device that never answers

    async def scenario() -> tuple[int, str, str]:
        async with PtyPort(Silent(), link_dir=str(tmp_path), name="hokuyo") as lidar, \
                PtyPort(EmulatedVesc(), link_dir=str(tmp_path), name="vesc") as vesc:
            return await check(write(tmp_path / "c.toml", lidar.path, vesc.path))

    code, _, err = asyncio.run(scenario())
    assert code == 1 and err.startswith("racecar check: lidar ")


def test_bad_config_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[vesc]\ntelemetry_rate_hz = 0\n")
    result = subprocess.run([sys.executable, "-m", "racecar", "check", "--config", str(bad)],
                            capture_output=True, text=True, timeout=30, cwd=REPO)
    assert result.returncode == 2 and "vesc.telemetry_rate_hz" in result.stderr
