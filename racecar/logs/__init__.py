"""Run logs: what a run publishes (`channels`), written to MCAP files behind a bounded queue
(`recorder`), or streamed to Foxglove while the car drives (`live_view`).

Owns the channels' layout, their encoding, the writer thread, file rotation, the disk budget and
the live view's server. Must not block or change what the car does. May use the control core's
types and the config; must not import the car's daemon, the simulator or any tool. Reading run
files back is `racecar.report`'s.
"""
