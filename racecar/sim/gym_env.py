"""The lock-step simulator as a Gymnasium environment (the `gym` extra: `pip install
'racecar[gym]'`), with the project's safety gate as an optional shield.

    import gymnasium, racecar.sim.gym_env
    env = gymnasium.make("racecar/LockStep-v0", scenario="my_track.toml", shield=True)

- **Scenario**: any scenario (a file, a parsed `Scenario`, a `map` one; default the built-in
  demo) over a base config table (default: none, the built-in defaults), as `racecar sim`
  runs it. One step is one scan period of the scenario's lidar.
- **Observation** (`racecar.control.policy.observe`, the same on the car): a Dict of
  `ranges` (float32, m, one per beam; 0 where the beam carries no range), `beams` (the beam
  classes, `drivers.types.Beam`: 0 range, 1 no echo, 2 too near, 3 error) and `speed`
  (float32 [1], the speed the VESC would measure, m/s).
- **Action**: Box `[speed_mps, steering_rad]`, speed in [0, max_speed_mps] (the lidar sees
  nothing behind: no backing up), steering within the servo's range.
- **Reward**, per step: the lidar's path length this step (m, progress), plus
  `wall_weight` x the seed's wall score of the step, 1 / (1 + 0.5 |d - drive.desired_distance_m|)
  with d the true distance to `drive.side`'s wall (0 when none is in sight), and
  `-collision_penalty` on a collision, which ends the episode (`terminated`); the scenario's
  duration truncates it.
- **Seeded**: `reset(seed=...)` seeds the lidar's noise; the same seed and actions give the
  same episode.
- **Shield**: with `shield=True` the action is the *desired* command of the project's
  pipeline (as teleop is), and the gate decides what reaches the wheels, so a policy learns
  with the safety that will guard it on the car; `info["gated"]` is the command sent and
  `info["reason"]` the gate's reason.
- **Throughput**: `vector_env(n, ...)` gives n environments as one Gymnasium vector env
  (processes with `asynchronous=True`).

A trained policy then drives through `[drive] mode = "controller"`, `controller = "policy"`
(`racecar.control.policy.PolicyController`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from racecar.config import Config, parse_config
from racecar.control.command import DriveCommand
from racecar.control.policy import fresh_speed_mps, observe
from racecar.sim.runner import LockStep, seed_score
from racecar.sim.scenario import Scenario, builtin_scenario, load_scenario

ENV_ID = "racecar/LockStep-v0"


class RacecarEnv(gymnasium.Env[dict[str, np.ndarray], np.ndarray]):
    """See the module's docstring."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | str | Path | None = None,
                 base_config: Mapping[str, Any] | None = None, shield: bool = False,
                 max_speed_mps: float = 2.0, wall_weight: float = 0.1,
                 collision_penalty: float = 10.0) -> None:
        if scenario is None:
            scenario = builtin_scenario()
        elif not isinstance(scenario, Scenario):
            scenario = load_scenario(Path(scenario))
        self.scenario = scenario
        self.base_config = dict(base_config or {})
        self.config: Config = parse_config(scenario.table(self.base_config))
        self.shield = shield
        self.wall_weight = wall_weight
        self.collision_penalty = collision_penalty
        self._sim: LockStep | None = None
        probe = LockStep(scenario, self.config)
        n = probe.lidar.scan(probe.pose, probe.world, 0.0).beams.size
        lo, hi = probe.pipeline.steering_range
        far = float(max(probe.lidar.ranges.white_m, 1.0)) * 2.0  # the model's longest range, twice
        self.observation_space = spaces.Dict({
            "ranges": spaces.Box(0.0, far, (n,), np.float32),
            "beams": spaces.MultiDiscrete(np.full(n, 4)),
            "speed": spaces.Box(-20.0, 20.0, (1,), np.float32)})
        self.action_space = spaces.Box(np.array([0.0, lo], np.float32),
                                       np.array([max_speed_mps, hi], np.float32))
        self._n = 0
        self._scan: Any = None
        self._telemetry: Any = None
        self._now = 0.0

    def _observation(self) -> dict[str, np.ndarray]:
        obs = observe(self._scan, fresh_speed_mps(self._telemetry, self._now, self.config))
        obs["ranges"] = np.minimum(obs["ranges"], self.observation_space["ranges"].high)
        return obs

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        self._sim = LockStep(dataclasses.replace(self.scenario, seed=seed), self.config)
        self._sim.begin()
        self._n = 0
        sensed = self._sim.sense(0)
        assert sensed is not None, "the scenario starts the car inside something"
        self._now, self._scan, self._telemetry = sensed
        return self._observation(), {}

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool,
                                                dict[str, Any]]:
        sim = self._sim
        assert sim is not None, "call reset() first"
        speed, steering = (float(v) for v in np.asarray(action, dtype=np.float64).reshape(2))
        lo, hi = self.action_space.low, self.action_space.high
        wish = DriveCommand(min(max(speed, float(lo[0])), float(hi[0])),
                            min(max(steering, float(lo[1])), float(hi[1])))
        cmd = (sim.pipeline.step(self._scan, self._telemetry, self._now, desired=wish)
               if self.shield else wish)
        travelled = sim.travel_m
        wall = sim.act(self._now, self._scan, cmd)
        self._n += 1
        sensed = sim.sense(self._n) if self._n < sim.scans else None
        terminated = sim.collided
        truncated = sensed is None and not terminated
        if sensed is None:
            sim.advance(min(self._n, sim.scans) * sim.lidar.params.scan_period_s)
        else:
            self._now, self._scan, self._telemetry = sensed
        reward = sim.travel_m - travelled
        if math.isfinite(wall):
            reward += self.wall_weight * seed_score(
                np.array([abs(wall - self.config.drive.desired_distance_m)]))
        if terminated:
            reward -= self.collision_penalty
        info = {"gated": cmd, "reason": str(getattr(cmd.reason, "value", cmd.reason)),
                "collided": sim.collided, "clearance_m": sim.clearance_m}
        return self._observation(), float(reward), terminated, truncated, info


def vector_env(n: int, asynchronous: bool = False, **kwargs: Any) -> gymnasium.vector.VectorEnv:
    """`n` environments made with `kwargs`, stepped together (in processes if asynchronous)."""
    make = [lambda: RacecarEnv(**kwargs) for _ in range(n)]
    return (gymnasium.vector.AsyncVectorEnv(make) if asynchronous
            else gymnasium.vector.SyncVectorEnv(make))


if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point="racecar.sim.gym_env:RacecarEnv")
