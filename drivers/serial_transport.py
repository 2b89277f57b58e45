"""The one way both drivers write to a port (a port that takes no bytes is lost, not a hang),
and the one way their transports read it.

serial_asyncio_fast makes the port non-blocking, and pyserial's write then retries EAGAIN in a
busy loop without end: a port that stops taking bytes (a device that no longer drains its USB
endpoint, a UART adapter flow-stopped by XOFF) froze the whole event loop inside one write,
with no scan read and no brake sent. So a write to an empty transport goes to the port's file
descriptor itself, once, non-blocking: a port that takes none of the bytes (EAGAIN), or only
part of them (its buffer is full: it is not being drained), is aborted (the driver's
`connection_lost` follows, and it reopens the port as after an unplug) and `DeviceLostError` is
raised. A healthy port never comes near it: its kernel buffer holds seconds of this project's
traffic. The same write is also the cheaper one: a poll() here used to ask the kernel first,
then pyserial wrote; one os.write is all a frame needs. A write that fails otherwise (EIO: the
device went away before its hang-up was read) is handed to the transport, whose own write fails
the same way and reports it as a lost port (`racecar.car.daemon`). A pyserial write timeout would
not do: pyserial checks it after a write that succeeded too, so a stall of this VM longer than
the timeout fails a good write.

Reads: pyserial's read, which serial_asyncio_fast calls when the port is readable, runs a
select() before its read(2); `read_directly` gives the port the read(2) alone, with pyserial's
outcomes (b"" when nothing waits, SerialException when the device is gone), so the transport
and the drivers see the same results for half the system calls.

Data behind already-buffered bytes is only appended (the transport writes it when the port is
writable), and TCP (an Ethernet Hokuyo) runs on asyncio's own socket transport, which buffers
instead of spinning: neither takes the direct write.
"""

from __future__ import annotations

import asyncio
import logging
import os
from typing import Any

import serial

from drivers.errors import DeviceLostError

_LOGGER = logging.getLogger(__name__)


def write(transport: asyncio.WriteTransport, data: bytes) -> None:
    """Write `data`; DeviceLostError (the transport aborted) if the port does not take it all."""
    port, fd = _serial_port(transport)
    if fd is None or transport.is_closing() or transport.get_write_buffer_size():
        transport.write(data)  # a closing transport drops it, as before
        return
    try:
        sent = os.write(fd, data)
    except BlockingIOError:
        sent = 0
    except OSError:
        transport.write(data)  # fails again in the transport, which reports the lost port
        return
    if sent == len(data):
        return
    _LOGGER.warning("%s takes no bytes (flow-stopped, or the device no longer drains it; "
                    "%d of %d written): closing it", port.port, sent, len(data))
    transport.abort()
    raise DeviceLostError(f"{port.port} takes no bytes")


def read_directly(transport: asyncio.BaseTransport) -> None:
    """Make the transport's serial port read with one non-blocking read(2) a call (see the
    module docstring); a transport without a pyserial port (TCP) is left as it is."""
    port, fd = _serial_port(transport)
    if fd is None:
        return

    def read(size: int = 1) -> bytes:
        if not port.is_open:
            raise serial.PortNotOpenError()
        try:
            data = os.read(fd, size)
        except BlockingIOError:
            return b""
        except OSError as err:
            raise serial.SerialException(f"read failed: {err}") from err
        if not data:  # readable but empty: on Linux, a device that went away
            raise serial.SerialException("device reports readiness to read but returned no data")
        return data

    port.read = read


def _serial_port(transport: asyncio.BaseTransport) -> tuple[Any, int | None]:
    """The transport's pyserial port and its file descriptor (None: no open pyserial port)."""
    port = transport.get_extra_info("serial")
    return port, getattr(port, "fd", None) if port is not None and port.is_open else None
