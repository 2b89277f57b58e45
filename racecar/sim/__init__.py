"""The lock-step simulator: a world, a vehicle model and a ray-cast lidar around the daemon's own
control `Pipeline`, in one process, with no serial ports and no asyncio.

Modules: `vehicle` (the car's dynamics and footprint), `world` (walls, obstacles, exact
clearance geometry), `lidar` (the simulated Hokuyo), `scenario` (the TOML format), `runner`
(simulated time and the truth), `suite` (the report's experiments), `plots` (figures, needs
matplotlib), `cli` (`racecar sim`). This package imports nothing on import, so that loading
the `racecar` command line does not load the simulator; the daemon never imports it.
"""
