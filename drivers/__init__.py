"""Device drivers for the racecar: the Hokuyo lidar (SCIP 2.0) and the VESC motor controller.

Each device has a pure codec (`scip`, `vesc`: bytes in, typed events out, no I/O) and a thin
asyncio driver (`hokuyo`, `vesc_link`) that owns the port and feeds the codec. `emulated/`
holds the device side of the same codecs, served on pseudo-terminals or loopback TCP.

Nothing in this package decides how the car moves; that is `racecar`'s job.
"""
