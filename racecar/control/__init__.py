"""The control core: scan in, gated `DriveCommand` out, the same code on the car, in the
simulator and in the tests.

Owns: the geometry of a scan and of the car (`geometry`, `footprints`), the wall fit
(`wall_fit`), the PID (`pid`) and the state steering law (`steering_law`), the wall follower
(`wall_follower`), the stopping model (`stopping`), the safety gate (`gate`), one step of the
whole (`pipeline`), the command types (`command`) and the conversion of a command to VESC units
(`actuation`).

Must not import: asyncio, serial or any other I/O; the car's daemon (`racecar.car`), the
simulator, the logs or any tool. Time comes in as an argument. It reads `racecar.config` and
the typed values of `drivers.types`, nothing else of the drivers. Checked by import-linter
(`[tool.importlinter]` in pyproject.toml).
"""
