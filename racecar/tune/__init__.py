"""`racecar tune SPACE.toml`: an Optuna study over named config keys, scored on the seed suite
and a sweep subset under the safety constraints.

Owns the space file (`space`), the objective and its constraints (`objective`), the study
(`study`) and the command (`cli`). A tool on top of the sweep and the simulator; nothing below
may import it. Optuna (the `tune` extra) is imported only when a study runs.
"""
