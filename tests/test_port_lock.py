"""One process owns the car: a running daemon's devices cannot be taken by `racecar check`,
a second `racecar run` (or `racecar calibrate`), which refuse with one line naming the holder."""

from __future__ import annotations

import asyncio
import os
import sys
import time
from pathlib import Path

import pytest
import serial
from bench import Bench, walls

from drivers import port_lock
from drivers.emulated.hokuyo import EmulatedHokuyo
from drivers.emulated.ports import PtyPort
from drivers.emulated.vesc import EmulatedVesc

REPO = Path(__file__).resolve().parent.parent


def test_a_second_car_lock_is_refused_naming_the_first(tmp_path: Path) -> None:
    ports = {"lidar": "/dev/sensors/hokuyo", "vesc": "/dev/sensors/vesc"}
    with port_lock.CarLock("racecar run", ports, tmp_path):
        with pytest.raises(port_lock.CarBusyError) as refused:
            port_lock.CarLock("racecar check", {"vesc": "/dev/sensors/vesc"}, tmp_path).acquire()
        other = port_lock.CarLock("racecar check", {"lidar": "socket://10.0.0.1:10940"}, tmp_path)
        with pytest.raises(port_lock.CarBusyError) as elsewhere:
            other.acquire()
    assert str(refused.value) == (f"vesc /dev/sensors/vesc is in use by racecar run, "
                                  f"pid {os.getpid()}: `systemctl stop racecar` first")
    assert str(elsewhere.value).startswith(f"the car {tmp_path / 'car.lock'} is in use by racecar run")
    # Released: the next one gets it, and the file (0644) stays for the next.
    with port_lock.CarLock("racecar check", ports, tmp_path):
        assert (tmp_path / "car.lock").stat().st_mode & 0o777 == 0o644


def test_check_refuses_a_device_another_program_holds(tmp_path: Path) -> None:
    """Scenario: no car lock is held, but a terminal program (here this test, through pyserial)
    has the VESC open exclusively. Outcome: the lidar checks fine, the VESC is refused in one
    line naming the process that holds it (found in /proc)."""

    async def scenario() -> tuple[int, str]:
        async with PtyPort(EmulatedHokuyo("UST-10LX"), link_dir=str(tmp_path), name="hokuyo") as lidar, \
                PtyPort(EmulatedVesc(), link_dir=str(tmp_path), name="vesc") as vesc:
            holder = serial.Serial(vesc.path, exclusive=True)
            try:
                config = tmp_path / "config.toml"
                config.write_text(f'[lidar]\nport = "{lidar.path}"\n[vesc]\nport = "{vesc.path}"\n')
                return await _racecar("check", "--config", str(config))
            finally:
                holder.close()

    code, err = asyncio.run(scenario())
    me = os.getpid()
    assert code == 1 and err == (f"racecar check: vesc {tmp_path / 'vesc'} is in use by "
                                 f"{port_lock.command_name(sys.orig_argv)}, pid {me}: "
                                 f"stop it (pid {me}) first\n")


async def _racecar(*args: str) -> tuple[int, str]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "racecar", *args, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE, cwd=REPO)
    _out, err = await asyncio.wait_for(proc.communicate(), 30)
    assert proc.returncode is not None
    return proc.returncode, err.decode()


def test_a_running_daemon_keeps_its_car(tmp_path: Path) -> None:
    """Scenario: `racecar run` drives at 1 m/s. Action: `racecar check`, a second
    `racecar run` and `racecar calibrate` on the same config. Outcome: each refuses (exit 1) with one line naming the
    daemon; the daemon's VESC frames stay intact and it keeps driving, never losing a port."""

    async def scenario() -> None:
        async with Bench(tmp_path, source=walls(left_m=0.5, ahead_m=8.0),
                         config={"drive": {"mode": "straight", "speed_mps": 1.0}}) as bench:
            await bench.wait_for(bench.driving, 10, "driving")
            assert bench.proc is not None
            pid = bench.proc.pid
            start = time.monotonic()
            expected = (f"lidar {bench.lidar_port.path} is in use by racecar run, pid {pid}: "
                        "`systemctl stop racecar` first")
            code, err = await _racecar("check", "--config", str(bench.config_path))
            assert (code, err) == (1, f"racecar check: {expected}\n")
            code, err = await _racecar("run", "--config", str(bench.config_path))
            assert code == 1 and err.strip().splitlines() == [f"ERROR racecar: {expected}"]
            code, err = await _racecar("calibrate", "--config", str(bench.config_path))
            assert (code, err) == (1, f"racecar calibrate: {expected}\n")
            await bench.wait_for(
                lambda: bench.driving() and len(bench.motor_commands_since(start)) > 20, 5,
                "driving on after the refusals")
            assert bench.vesc.malformed_frames == 0
            assert "lost" not in bench.log(), bench.log()

    asyncio.run(asyncio.wait_for(scenario(), 60))



def test_a_reload_that_moves_the_vesc_renames_it_in_the_lock(tmp_path: Path) -> None:
    """Scenario: `racecar run` holds the car; the config file then names another VESC port.
    Action: SIGHUP (`systemctl reload racecar`). Outcome: the car lock names the new port, so
    a check of it is refused naming the daemon and that port, not the car's lock file."""
    import json
    import signal

    async def scenario() -> None:
        async with Bench(tmp_path, source=walls(left_m=0.5, ahead_m=8.0)) as bench, \
                PtyPort(EmulatedVesc(), link_dir=str(tmp_path), name="vesc2") as moved:
            await bench.wait_for(lambda: "armed" in bench.log(), 10, "armed")
            assert bench.proc is not None
            lock = Path(os.environ[port_lock.LOCK_DIR_ENV]) / port_lock.LOCK_NAME
            assert json.loads(lock.read_text())["ports"]["vesc"] == bench.vesc_port.path
            bench.write_config({"vesc": {"port": moved.path}})
            await bench.signal(signal.SIGHUP)
            await bench.wait_for(lambda: "config reloaded" in bench.log(), 5, "reload")
            holder = json.loads(lock.read_text())
            assert holder["pid"] == bench.proc.pid
            assert holder["ports"] == {"lidar": bench.lidar_port.path, "vesc": moved.path}
            with pytest.raises(port_lock.CarBusyError) as refused:
                port_lock.CarLock("racecar check", {"vesc": moved.path}).acquire()
            assert str(refused.value) == (f"vesc {moved.path} is in use by racecar run, pid "
                                          f"{bench.proc.pid}: `systemctl stop racecar` first")

    asyncio.run(asyncio.wait_for(scenario(), 60))
