"""The simulator: a world, a vehicle model and a ray-cast lidar around the daemon's own control.

Lock-step mode (`runner`) steps the daemon's `Pipeline` with the world in one process, with no
serial ports and no asyncio, as fast as numpy allows. HIL mode (`hil`) runs the real daemon as a
subprocess and feeds it through the emulated Hokuyo and VESC on pseudo-terminals, in real time.

Modules: `vehicle` (the car's dynamics and footprint), `world` (walls, obstacles, exact
clearance geometry), `lidar` (the simulated Hokuyo), `scenario` (the TOML format), `runner`
(simulated time and the truth), `hil` (the daemon in the loop), `suite` (the report's
experiments), `plots` (figures, needs matplotlib), `grid_map` (occupancy-grid maps), `cli` (`racecar sim`).

May use the control core, the logs (a run recorded as MCAP), the config and the emulated
devices; must not import the car's daemon (HIL runs it as a subprocess) or any tool. This
package imports nothing on import, so that loading the `racecar` command line does not load
the simulator.
"""
