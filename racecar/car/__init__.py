"""The car: the daemon that drives it (`racecar run`) and the commands that talk to its devices.

Owns: the daemon's wiring (`daemon`), its deadline timer (`timers`) and journal lines
(`journal`), the only writer to the VESC (`motor`), whether the inputs are healthy enough to
drive (`supervisor`), the joystick's dead-man and teleop (`joystick`), systemd's notify socket
(`sdnotify`), the car's lock (`lock`), and the `racecar run` and `racecar check` commands (`cli`,
`check`).

May use the control core, the config, the logs and the drivers. Must not import the simulator
or any tool (sweep, tune, calibrate, report): the car runs without them.
"""
