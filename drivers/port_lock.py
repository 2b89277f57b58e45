"""One process owns the car: a lock of the car itself, and who holds a busy device.

Two writers on one motor, or a second reader taking the lidar's stream from the daemon, must
never happen. Two locks make sure of it:

- Each device is opened exclusively (pyserial's `exclusive=True`: an advisory `flock` on the
  tty, which a second pyserial open of the same device fails with EWOULDBLOCK). The drivers
  open their ports so; `is_busy(err)` recognises that failure in a driver's error.
- The car: `CarLock` holds `flock` on `car.lock` in the lock directory for as long as the
  process drives or talks to the car (`racecar run`, `check`, `calibrate`), and writes its
  command, pid and ports into it, so a refusal names the holder in one line (`set_ports`
  rewrites them when a reload moves a device). A `socket://`
  lidar has no tty to lock; the car lock covers it.

The lock directory is `$RACECAR_LOCK_DIR` if set (the tests use a temporary one), else
systemd's `$RUNTIME_DIRECTORY` (the unit's `RuntimeDirectory=racecar`, `/run/racecar`), else
`/run/racecar`, so the service and a person's `sudo racecar check` meet at the same file. The
file is made readable by all (0644): `flock` needs only a read-only descriptor, so another
account can still test the lock and read who holds it.

What it must not do: open or talk to a device. It knows ports only as names.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

LOCK_DIR_ENV = "RACECAR_LOCK_DIR"
DEFAULT_LOCK_DIR = Path("/run/racecar")
LOCK_NAME = "car.lock"
SERVICE_COMMAND = "racecar run"  # what the systemd unit runs: its holder is stopped with systemctl


class CarBusyError(Exception):
    """Another process owns the car or one of its devices; the message names it in one line."""


@dataclass(frozen=True, slots=True)
class Holder:
    """Who holds the car: its command ("racecar run"), pid, and the devices it named."""

    command: str
    pid: int
    ports: Mapping[str, str]

    def refusal(self, device: str, url: str) -> str:
        hint = ("`systemctl stop racecar` first" if self.command == SERVICE_COMMAND
                else f"stop it (pid {self.pid}) first")
        return f"{device} {url} is in use by {self.command}, pid {self.pid}: {hint}"


def lock_dir() -> Path:
    """Where `car.lock` lives (see the module docstring)."""
    explicit = os.environ.get(LOCK_DIR_ENV)
    if explicit:
        return Path(explicit)
    runtime = os.environ.get("RUNTIME_DIRECTORY")  # systemd: a colon-separated list
    return Path(runtime.split(":")[0]) if runtime else DEFAULT_LOCK_DIR


class CarLock:
    """`flock` on the car's lock file; `acquire()` or `CarBusyError`, `release()` at the end.

    Args:
        command: what this process is, as a refusal names it ("racecar calibrate").
        ports: the devices it will open, name to URL ({"lidar": ..., "vesc": ...}).
    """

    def __init__(self, command: str, ports: Mapping[str, str], directory: Path | None = None) -> None:
        self.command = command
        self.ports = dict(ports)
        self.path = (directory or lock_dir()) / LOCK_NAME
        self._fd: int | None = None

    def __enter__(self) -> CarLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def acquire(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = self._open()
        except OSError as err:
            raise CarBusyError(f"cannot lock the car: {self.path}: {err.strerror} (run as the "
                               f"service's user or root, or set {LOCK_DIR_ENV})") from err
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise CarBusyError(self._refusal(holder)) from None
        self._fd = fd
        self._write_holder()

    def set_ports(self, ports: Mapping[str, str]) -> None:
        """The devices changed (a reload moved a port): the holder's line names the new ones."""
        self.ports = dict(ports)
        self._write_holder()

    def release(self) -> None:
        """Let go. The file stays: unlinking it would let two processes lock two inodes."""
        if self._fd is None:
            return
        try:
            os.ftruncate(self._fd, 0)
        except OSError:
            pass  # a read-only descriptor (another account's file): the lock goes anyway
        os.close(self._fd)
        self._fd = None

    def _open(self) -> int:
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except PermissionError:
            # Another account's lock file (0644): a read-only descriptor locks it as well.
            return os.open(self.path, os.O_RDONLY | os.O_CLOEXEC)
        try:
            os.fchmod(fd, 0o644)  # through a service's UMask=0077, others could not test it
        except PermissionError:
            pass
        return fd

    def _write_holder(self) -> None:
        if self._fd is None:
            return
        text = json.dumps({"command": self.command, "pid": os.getpid(), "ports": self.ports})
        try:
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, text.encode() + b"\n", 0)
        except OSError:
            pass  # read-only: the lock holds, only the holder's name is missing

    def _refusal(self, holder: Holder | None) -> str:
        if holder is None:
            return f"the car ({self.path}) is in use by another process: stop it first"
        urls = {url: name for name, url in holder.ports.items()}
        for name, url in self.ports.items():
            if url in urls:
                return holder.refusal(name, url)
        return holder.refusal("the car", str(self.path))


def _read_holder(fd: int) -> Holder | None:
    try:
        data = json.loads(os.pread(fd, 4096, 0).decode())
        return Holder(str(data["command"]), int(data["pid"]), dict(data["ports"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None  # being written, or not ours


def is_busy(error: BaseException) -> bool:
    """Whether a driver's open failed because another process holds the device exclusively."""
    seen: BaseException | None = error
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            return True
        seen = seen.__cause__
    return False


def device_holder(url: str) -> Holder | None:
    """The process (not this one) that has the device `url` open, from /proc; None if none can
    be seen (a socket URL, or another account's process without the rights to look)."""
    try:
        target = os.path.realpath(url)
        pids = [p for p in os.listdir("/proc") if p.isdigit() and int(p) != os.getpid()]
    except OSError:
        return None
    for pid in pids:
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
            if any(os.path.realpath(f"/proc/{pid}/fd/{fd}") == target for fd in fds):
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    argv = [a.decode(errors="replace") for a in f.read().split(b"\0") if a]
                return Holder(command_name(argv), int(pid), {})
        except OSError:
            continue
    return None


def command_name(argv: list[str]) -> str:
    """"racecar run" for any way of starting it (the script, `python -m racecar run`), else the
    program's name."""
    for i, arg in enumerate(argv):
        if os.path.basename(arg) == "racecar" and i + 1 < len(argv):
            return f"racecar {argv[i + 1]}"
    return os.path.basename(argv[0]) if argv else "another process"
