"""`racecar calibrate`: measure the car's gains, delays and braking, and write them to the config.

Owns the procedure (`procedure`: what to drive and when, scan by scan), the lane seen in one
scan (`view`), the fits (`fits`), the runs and their estimates (`runs`), all pure, and the
command (`cli`) that runs the procedure inside the daemon, on the car or in the simulator.

A tool on top: it may use the car, the simulator, the control core and the config; nothing
below may import it.
"""
