"""The PID from the wall-distance error to steering (report §2.1.3), with the seed's flaws as
switches of `[pid]`. Pure arithmetic on the numbers it is given: time comes in as an argument.
"""

from __future__ import annotations

from racecar.config import PidConfig


class Pid:
    """A PID whose repairs over the seed are each a switch of `PidConfig`.

    The seed: dt = `assumed_dt_s` always; integral += error x dt, then output =
    kp e + ki integral + kd (e - e_prev) / dt, with no derivative on the first step; no limits.
    The repairs: dt from the timestamps (a gap over `max_dt_s`, or time going backwards,
    restarts the derivative without integrating); the integral clamped; the derivative taken
    on the measurement and low-pass filtered; the output clipped to (`out_lo`, `out_hi`).
    """

    def __init__(self, cfg: PidConfig, out_lo: float, out_hi: float) -> None:
        self._cfg = cfg
        self._lo, self._hi = out_lo, out_hi
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self.derivative = 0.0
        self._prev: tuple[float, float, float] | None = None  # (time, error, measurement)

    def update(self, error: float, measurement: float, time_s: float) -> float:
        """One step.

        Args:
            error: measurement minus setpoint (m).
            measurement: the measured distance itself (m), for the derivative on measurement.
            time_s: the measurement's timestamp (s), for dt when `dt_from_scan`.

        Returns:
            The output (rad), clipped when `limit_output`.
        """
        cfg = self._cfg
        prev = self._prev
        dt: float | None = cfg.assumed_dt_s
        if cfg.dt_from_scan:
            dt = None if prev is None else time_s - prev[0]
            if dt is not None and not 0.0 < dt <= cfg.max_dt_s:
                dt = None
        if dt is not None:
            self.integral += error * dt
            if cfg.clamp_integral:
                limit = cfg.integral_limit_m_s
                self.integral = min(max(self.integral, -limit), limit)
            if prev is not None:
                rate = ((measurement - prev[2]) if cfg.derivative_on_measurement
                        else (error - prev[1])) / dt
                tau = cfg.derivative_filter_s  # first-order low pass; tau 0 passes the rate
                self.derivative += (rate - self.derivative) * dt / (tau + dt)
        else:
            self.derivative = 0.0
        self._prev = (time_s, error, measurement)
        output = cfg.kp * error + cfg.ki * self.integral + cfg.kd * self.derivative
        if cfg.limit_output:
            output = min(max(output, self._lo), self._hi)
        return output
