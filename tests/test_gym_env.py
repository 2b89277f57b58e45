"""The Gymnasium environment over the lock-step simulator (`gym` extra): the checker, seeding,
the shield, the vector env, and a policy driving through the controller interface."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from racecar.config import parse_config  # noqa: E402
from racecar.sim.gym_env import ENV_ID, RacecarEnv, vector_env  # noqa: E402
from racecar.sim.runner import run_scenario  # noqa: E402
from racecar.sim.scenario import parse_scenario  # noqa: E402

# A small box room with a pillar: random actions meet a wall soon without the shield.
ROOM = parse_scenario({
    "name": "room with a pillar", "duration_s": 3.0, "lidar": "UST-10LX", "seed": 1,
    "car": {"pose": [0.0, 0.0, 0.0]},
    "walls": [{"points": [[-1.5, -1.5], [4.0, -1.5], [4.0, 1.5], [-1.5, 1.5], [-1.5, -1.5]]}],
    "obstacles": [{"center": [2.0, 0.3], "radius_m": 0.2}],
})
POLICY = Path(__file__).resolve().parent / "controllers" / "policy_user.py"


def test_the_environment_passes_gymnasiums_checker() -> None:
    check_env(RacecarEnv(ROOM, shield=True), skip_render_check=True)
    assert gymnasium.make(ENV_ID, scenario=ROOM).unwrapped.scenario is ROOM


def episode(env: RacecarEnv, seed: int, steps: int = 60) -> list[float]:
    env.action_space.seed(seed)
    env.reset(seed=seed)
    rewards = []
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        rewards.append(reward)
        if terminated or truncated:
            break
    return rewards


def test_the_same_seed_gives_the_same_episode() -> None:
    env = RacecarEnv(ROOM)
    assert episode(env, 3) == episode(env, 3)
    assert episode(env, 3) != episode(env, 4)


def random_collisions(shield: bool, steps: int) -> tuple[int, int]:
    env = RacecarEnv(ROOM, shield=shield)
    env.action_space.seed(7)
    env.reset(seed=7)
    collisions = episodes = 0
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            collisions += int(terminated and info["collided"])
            episodes += 1
            env.reset()
    return collisions, episodes


@pytest.mark.timeout(240)  # 10 000 steps: 22 s on this idle machine, more when it is shared
def test_a_random_policy_never_collides_with_the_shield_and_does_without() -> None:
    shielded, episodes = random_collisions(True, 10_000)
    bare, bare_episodes = random_collisions(False, 2_000)
    print(f"random policy: {shielded} collisions in 10000 shielded steps ({episodes} episodes), "
          f"{bare} in 2000 unshielded ({bare_episodes} episodes)")
    assert shielded == 0
    assert bare > 0


def test_the_vector_env_steps_several_at_once() -> None:
    envs = vector_env(3, scenario=ROOM, shield=True)
    obs, _ = envs.reset(seed=1)
    assert obs["ranges"].shape[0] == 3
    obs, reward, *_ = envs.step(envs.action_space.sample())
    assert reward.shape == (3,)
    envs.close()


def test_a_policy_drives_through_the_controller_interface() -> None:
    # The policy the env would have trained: drive at 1 m/s toward the farthest range.
    table = {"drive": {"mode": "controller", "controller": "policy",
                       "controller_options": {"policy": f"{POLICY}:farthest"}}}
    parse_config(table)
    result = run_scenario(ROOM, table)
    assert not result.collided and result.travel_m > 0.5
    env = RacecarEnv(ROOM, shield=True)
    obs, _ = env.reset(seed=1)
    import importlib.util

    spec = importlib.util.spec_from_file_location("policy_user", POLICY)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert env.action_space.contains(np.asarray(module.farthest(obs), np.float32))
