"""Open the lidar and the VESC named in the config, print what each says, and exit.

`--emulated` starts an emulated Hokuyo and an emulated VESC on pseudo-terminals first and checks
against them: what a newcomer without a car runs. Exit 0 when both answer; 1 with a one-line
reason naming the device when either cannot be reached or answers wrongly, or is in use by
another process (the car's lock, `drivers.port_lock`: a running daemon is named); 2 on a bad
config.

This module only reads from the devices: it never sends a drive or servo command.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import sys
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import numpy as np

from drivers import port_lock
from drivers.errors import DriverError
from drivers.hokuyo import HokuyoSession, StreamSettings
from drivers.types import Beam, LidarParams, Scan, Telemetry
from drivers.vesc_link import VescSession
from racecar.config import Config, default_config_path, load_config
from racecar.errors import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK, ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None,
                        help="config file (default /etc/racecar/config.toml, else the repo's)")
    parser.add_argument("--emulated", action="store_true",
                        help="start an emulated Hokuyo and VESC on pseudo-terminals and check those")
    parser.add_argument("--lidar-model", default="UST-10LX",
                        help="model the emulated Hokuyo pretends to be (with --emulated)")


def run(args: argparse.Namespace) -> int:

    try:
        path = args.config or default_config_path()
        config = load_config(path) if path is not None else Config()
    except ConfigError as err:
        print(f"racecar check: config: {err}", file=sys.stderr)
        return EXIT_CONFIG
    try:
        with contextlib.ExitStack() as stack:
            if not args.emulated:  # emulated devices are this process's own, not the car
                stack.enter_context(port_lock.CarLock(
                    "racecar check", {"lidar": config.lidar.port, "vesc": config.vesc.port}))
            asyncio.run(_check(config, args.emulated, args.lidar_model))
    except (_DeviceFailed, port_lock.CarBusyError) as err:
        print(f"racecar check: {err}", file=sys.stderr)
        return EXIT_FAILURE
    print("ok: both devices answered")
    return EXIT_OK


class _DeviceFailed(Exception):
    """One device could not be reached or answered wrongly; the message names it."""


async def _check(config: Config, emulated: bool, lidar_model: str) -> None:
    async with _devices(config, emulated, lidar_model) as (lidar_url, vesc_url):
        await _check_lidar(lidar_url, config)
        await _check_vesc(vesc_url, config)


@contextlib.asynccontextmanager
async def _devices(config: Config, emulated: bool, lidar_model: str) -> AsyncIterator[tuple[str, str]]:
    """The two URLs to check: the config's, or those of freshly started emulated devices."""
    if not emulated:
        yield config.lidar.port, config.vesc.port
        return
    from drivers.emulated.hokuyo import EmulatedHokuyo
    from drivers.emulated.ports import PtyPort
    from drivers.emulated.vesc import EmulatedVesc

    async with PtyPort(EmulatedHokuyo(lidar_model), name="hokuyo") as lidar, \
            PtyPort(EmulatedVesc(), name="vesc") as vesc:
        print(f"emulated {lidar_model} on {lidar.path}, emulated VESC on {vesc.path}")
        yield lidar.path, vesc.path


@contextlib.contextmanager
def _blamed_on(device: str, url: str) -> Iterator[None]:
    """Turn a driver's error into the one-line reason that names the device."""
    try:
        yield
    except (DriverError, OSError) as err:
        if port_lock.is_busy(err):
            raise _DeviceFailed(busy_refusal(device, url)) from err
        raise _DeviceFailed(f"{device} {url}: {err}") from err


def busy_refusal(device: str, url: str) -> str:
    """The one line for a device another process holds open exclusively (no car lock of ours
    named it: a program of its own, or a daemon with another lock directory)."""
    holder = port_lock.device_holder(url)
    if holder is None:
        return f"{device} {url} is in use by another process: stop it first"
    return holder.refusal(device, url)


async def _check_lidar(url: str, config: Config) -> None:
    with _blamed_on("lidar", url):
        settings = StreamSettings(detection_range_m=config.lidar.detection_range_m)
        async with await HokuyoSession.open(url, answer_timeout_s=config.lidar.answer_timeout_s,
                                            baudrate=config.lidar.baudrate,
                                            settings=settings) as lidar:
            scan = await lidar.next_scan()
            print(f"lidar {url}")
            for key, value in lidar.version.items():
                print(f"  {key:<5} {value}")
            print(f"  {_describe_params(lidar.params)}")
            print(f"  {_describe_scan(scan)}")


async def _check_vesc(url: str, config: Config) -> None:
    with _blamed_on("vesc", url):
        async with await VescSession.open(url, answer_timeout_s=config.vesc.answer_timeout_s,
                                          baudrate=config.vesc.baudrate) as vesc:
            telemetry = await vesc.get_values()
            print(f"vesc {url}")
            print(f"  firmware {vesc.firmware}")
            print(f"  {_describe_telemetry(telemetry)}")


def _describe_params(p: LidarParams) -> str:
    return (f"PP    {p.model}: {p.step_count} steps over {math.degrees(p.field_of_view_rad):.1f} deg, "
            f"front step {p.front_step}, {p.range_min_m:.3f} to {p.range_max_m:.1f} m, "
            f"{1.0 / p.scan_period_s:.1f} Hz")


def _describe_scan(scan: Scan) -> str:
    counts = np.bincount(scan.beams, minlength=len(Beam))
    n_valid = int(counts[Beam.RANGE])
    text = (f"scan  {scan.ranges_m.size} beams: {n_valid} range "
            f"({100.0 * n_valid / max(1, scan.beams.size):.1f} %), {counts[Beam.NO_ECHO]} no echo "
            f"(free to {scan.detection_range_m:.1f} m), {counts[Beam.TOO_NEAR]} too near, "
            f"{counts[Beam.ERROR]} error")
    if n_valid:
        ranges = np.where(scan.valid, scan.ranges_m, np.inf)
        i = int(np.argmin(ranges))
        text += f", nearest {ranges[i]:.3f} m at {math.degrees(scan.angles_rad[i]):+.1f} deg"
    return text + f", sensor time {scan.sensor_time_s:.3f} s"


def _describe_telemetry(t: Telemetry) -> str:
    return (f"values erpm {t.erpm:.0f}, duty {t.duty:.3f}, input {t.input_voltage_v:.1f} V, "
            f"motor {t.motor_current_a:.2f} A, FET {t.fet_temp_c:.1f} C, "
            f"motor {t.motor_temp_c:.1f} C, fault {t.fault_code}, tachometer {t.tachometer}")
