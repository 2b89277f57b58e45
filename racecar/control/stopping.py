"""How far the car runs once the gate decides to stop, and the speed that fits a distance.

The seed's model (0.33 s x v up to 1.5 m/s, 0.85 m above) or physics (reaction time x v +
v^2 / (2 a_brake), the reaction time being one scan period, the processing and the actuation
delay), switched by `[safety] stopping_model`. Pure arithmetic on `SafetyConfig`.
"""

from __future__ import annotations

import math

from racecar.config import SafetyConfig, StoppingModel


def reaction_time_s(cfg: SafetyConfig) -> float:
    """From an obstacle appearing to braking torque: a scan period, processing, actuation."""
    return cfg.scan_period_s + cfg.processing_delay_s + cfg.actuation_delay_s


def stopping_distance_m(speed_mps: float, cfg: SafetyConfig) -> float:
    """How far the car travels after the gate decides to stop, from `speed_mps` (>= 0)."""
    if cfg.stopping_model is StoppingModel.SEED:
        if speed_mps <= cfg.seed_stop_speed_mps:
            return cfg.seed_stop_time_s * speed_mps
        return cfg.seed_stop_flat_m
    return reaction_time_s(cfg) * speed_mps + speed_mps * speed_mps / (2.0 * cfg.brake_decel_mps2)


def speed_for_stopping_m(distance_m: float, cfg: SafetyConfig) -> float:
    """The highest speed whose stopping distance is at most `distance_m` (inf: any; 0 when
    `distance_m` <= 0): `stopping_distance_m` inverted."""
    if distance_m <= 0.0:
        return 0.0
    if cfg.stopping_model is StoppingModel.SEED:
        if distance_m >= cfg.seed_stop_flat_m:
            return math.inf
        return min(cfg.seed_stop_speed_mps, distance_m / max(cfg.seed_stop_time_s, 1e-9))
    # t v + v^2 / 2a = s, the positive root.
    t, a = reaction_time_s(cfg), cfg.brake_decel_mps2
    return a * (math.sqrt(t * t + 2.0 * distance_m / a) - t)
