"""The car's lock for a command that drives it: one process owns the car and both its devices.

A thin naming layer over `drivers.port_lock.CarLock`: which ports of the config the lock holds.
"""

from __future__ import annotations

from drivers import port_lock
from racecar.config import Config


def car_lock(command: str, config: Config) -> port_lock.CarLock:
    """This process's hold on the car and its two devices (`drivers.port_lock`)."""
    return port_lock.CarLock(command, device_ports(config))


def device_ports(config: Config) -> dict[str, str]:
    """The devices the car lock names, by what they are."""
    return {"lidar": config.lidar.port, "vesc": config.vesc.port}
