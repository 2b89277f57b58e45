"""`racecar sweep`: thousands of random scenarios in the lock-step simulator, judged by physics.

Owns drawing the cases (`families`), running and judging one (`judge`), running many on one
core, a process pool or a Dask cluster (`runner`), adding them up with the bound they support
(`summary`), and the command (`cli`).

A tool on top of the simulator: it may use the simulator, the control core and the config;
the car and the control core must not import it.
"""
