"""The drivers' exception tree. Every error a driver or codec raises on purpose is one of these.

    DriverError
     ├── DeviceError              the device, its port or its link misbehaved
     │    ├── DeviceInitError     it answered the start-up sequence wrongly, or not at all
     │    ├── DeviceTimeoutError  no answer in time (also a builtin TimeoutError)
     │    └── DeviceLostError     the port closed, the peer reset, the device vanished
     └── ProtocolError            bytes that do not follow the protocol
          ├── ChecksumError       a SCIP line sum or a VESC CRC did not match
          ├── FramingError        a frame or reply that cannot be split or decoded
          ├── StatusError         a SCIP reply with a status code other than success
          └── BufferOverflowError input without a frame end grew past the codec's cap

Pyserial and OS errors are translated into these at the driver boundary (`raise ... from err`).
Bad argument values from our own code stay `ValueError`.
"""


class DriverError(Exception):
    """Base of every error the drivers raise on purpose."""


class DeviceError(DriverError):
    """The device, its port or its link misbehaved."""


class DeviceInitError(DeviceError):
    """The device did not answer its start-up sequence as it should (wrong reply, no reply)."""


class DeviceTimeoutError(DeviceError, TimeoutError):
    """The device did not answer in time."""


class DeviceLostError(DeviceError):
    """The port closed, the TCP peer reset, or the device vanished mid-frame."""


class ProtocolError(DriverError):
    """Bytes that do not follow the protocol."""


class ChecksumError(ProtocolError):
    """A SCIP line checksum or a VESC CRC16 did not match."""


class FramingError(ProtocolError):
    """A frame or reply that cannot be split or decoded (bad length, bad end byte, bad field)."""


class StatusError(ProtocolError):
    """A SCIP reply whose status is not a success code; `status` holds the raw two characters."""

    def __init__(self, message: str, status: str) -> None:
        super().__init__(message)
        self.status = status


class BufferOverflowError(ProtocolError):
    """Input with no frame end grew past the codec's buffer cap; the buffer was discarded."""
