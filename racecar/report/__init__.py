"""`racecar report`: recorded runs read back and judged (`reading`), drawn (`drawing`), and the
command that prints them (`cli`).

Reads MCAP files written by `racecar.logs` and writes only text and figures. Sits above the
simulator (a run on a map is drawn on that map: `racecar.sim.grid_map`, `racecar.sim.plots`);
must not import the car's daemon or drivers, and nothing below it may import it.
"""
