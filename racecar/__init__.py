"""racecar: wall following with a safety gate for a 1/10-scale car, without ROS.

The packages, from the bottom up (each `__init__` says what it owns and must not import; the
layers are checked by import-linter, `[tool.importlinter]` in pyproject.toml):

    racecar.errors      the package's errors and exit codes
    racecar.config      config.toml in, typed dataclasses out; the presets
    racecar.control     the control core: scan in, gated DriveCommand out (no I/O)
    racecar.logs        run logs: the channels, the MCAP recorder, the live view
    racecar.car         the daemon (`racecar run`), the motor, `racecar check`
    racecar.sim         the simulator, lock-step and HIL (`racecar sim`)
    racecar.sweep       the randomized sweep (`racecar sweep`)
    racecar.calibrate   `racecar calibrate`
    racecar.tune        `racecar tune`
    racecar.report      `racecar report`: run files read back and drawn
    racecar.cli         the `racecar` command: one entry point, a subcommand per job

The device codecs and drivers are the top-level `drivers` package, which imports nothing of
this one.
"""

__version__ = "0.2.0"
