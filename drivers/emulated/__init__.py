"""Emulated devices: the device side of the Hokuyo and VESC protocols, shipped in the package.

An emulated device is an `asyncio.Protocol` written against `asyncio.Transport`, so the same
device serves a pseudo-terminal (`ports.PtyPort`, the slave path handed to pyserial exactly as
a USB device would be) or a loopback TCP port (`ports.TcpPort`, reached as `socket://`).
The simulator, the tests and `racecar check --emulated` all drive these.
"""
