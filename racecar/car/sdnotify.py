"""The systemd notify protocol (sd_notify(3)): newline-separated `KEY=value` datagrams sent to
the socket named by `$NOTIFY_SOCKET`. A few lines over a Unix datagram socket; no dependency.

Outside systemd (no `$NOTIFY_SOCKET`) every call does nothing, so the daemon runs the same way
from a shell. Sending never blocks and never raises: a lost notification must not stop the car's
control loop (systemd's watchdog is the one that acts on missing ones).
"""

from __future__ import annotations

import logging
import os
import socket

_LOGGER = logging.getLogger(__name__)


class Notifier:
    """Sends READY, RELOADING, STOPPING, STATUS and WATCHDOG notifications to systemd."""

    def __init__(self, address: str | None = None) -> None:
        address = address if address is not None else os.environ.get("NOTIFY_SOCKET", "")
        # A leading '@' names a socket in the abstract namespace.
        self._address = "\0" + address[1:] if address.startswith("@") else address
        self._sock: socket.socket | None = None
        if self._address:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    @staticmethod
    def watchdog_interval_s() -> float | None:
        """Half of systemd's `WatchdogSec=` for this process, or None when it set none."""
        usec = os.environ.get("WATCHDOG_USEC")
        pid = os.environ.get("WATCHDOG_PID")
        if not usec or (pid and int(pid) != os.getpid()):
            return None
        return int(usec) / 2e6

    def notify(self, **fields: str | int) -> None:
        if self._sock is None:
            return
        message = "\n".join(f"{key.upper()}={value}" for key, value in fields.items())
        try:
            self._sock.sendto(message.encode(), self._address)
        except OSError as err:
            _LOGGER.debug("sd_notify %r failed: %s", message, err)

    def ready(self, status: str) -> None:
        self.notify(ready=1, status=status)

    def reloading(self) -> None:
        self.notify(reloading=1)

    def reloaded(self, status: str) -> None:
        self.notify(ready=1, status=status)

    def stopping(self) -> None:
        self.notify(stopping=1)

    def status(self, text: str) -> None:
        self.notify(status=text)

    def watchdog(self) -> None:
        self.notify(watchdog=1)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
