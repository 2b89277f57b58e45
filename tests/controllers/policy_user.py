"""A policy as Gymnasium's environment sees one (observation dict in, [speed, steering] out),
driven on the car by `controller = "policy"` with `policy = "tests/controllers/policy_user.py:farthest"`."""

from __future__ import annotations

import numpy as np


def farthest(obs: dict[str, np.ndarray]) -> np.ndarray:
    ranges = obs["ranges"]
    n = ranges.size
    angles = np.linspace(-2.36, 2.36, n)  # the UST-10LX's 270 degrees
    ahead = np.abs(angles) < 1.2
    best = int(np.argmax(np.where(ahead, ranges, -1.0)))
    return np.array([1.0, float(np.clip(angles[best], -0.26, 0.31))], dtype=np.float32)
