"""The calibration's fits: arrays of times and measurements in, a value with its uncertainty out.

Pure numpy, no state: a line's slope (`line_fit`), a gain through the origin (`gain_fit`), the
servo's line (`servo_line`), the motor's ERPM ramp and when it began (`onset_fit`), the range's
acceleration from an onset on (`quadratic_fit`) and the inverse-variance mean of several runs
(`combine`). Each `Fit` carries one standard deviation and
the number of samples it rests on.

What it must not do: know the procedure, the config or a scan; `racecar.calibrate.runs` turns
the runs into these arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

ONSET_SLACK_S = 0.005  # the range's onset may differ from the ERPM's by this (two clocks)
LATE_SIGMAS = 2.5  # a reply this many robust deviations later than its ramp's line was read late
LATE_MIN_S = 0.0005
MIN_RAMP_SAMPLES = 5  # replies on a ramp that time it


@dataclass(frozen=True, slots=True)
class Fit:
    value: float
    sigma: float
    samples: int


def line_fit(t: np.ndarray, y: np.ndarray) -> tuple[Fit, float]:
    """Slope of y against t with its standard error, and the intercept at t = 0."""
    a = np.column_stack([t, np.ones_like(t)])
    coef, rss, *_ = np.linalg.lstsq(a, y, rcond=None)
    dof = max(t.size - 2, 1)
    resid = float(rss[0]) if rss.size else float(np.sum((a @ coef - y) ** 2))
    cov = resid / dof * np.linalg.inv(a.T @ a)
    return Fit(float(coef[0]), math.sqrt(max(cov[0, 0], 0.0)), int(t.size)), float(coef[1])


def gain_fit(x: Sequence[float], y: Sequence[float], sigma_x: Sequence[float] = ()) -> Fit:
    """y = g x through the origin: g, and its uncertainty from the residuals (or, with one
    point or a perfect fit, from the x's own uncertainties)."""
    xa, ya = np.asarray(x, float), np.asarray(y, float)
    sxx = float(xa @ xa)
    g = float(xa @ ya) / sxx
    resid = float(np.sum((ya - g * xa) ** 2))
    sigma = math.sqrt(resid / max(xa.size - 1, 1) / sxx) if xa.size > 1 else 0.0
    if len(sigma_x):
        sx = np.asarray(sigma_x, float)
        sigma = max(sigma, abs(g) * math.sqrt(float(np.sum((xa * sx) ** 2))) / sxx)
    return Fit(g, sigma, int(xa.size))


@dataclass(frozen=True, slots=True)
class Ramp:
    """The motor's ERPM going from one level to another along a line: when it left the first
    (`start`, s), when it reaches the second (`end_s`), and its slope (ERPM/s)."""

    start: Fit
    end_s: float
    slope: Fit


def onset_fit(t: np.ndarray, erpm: np.ndarray, level: float, lo: float, hi: float,
              target: float) -> Ramp | None:
    """The ramp of the ERPM from `level` to `target`: the line through the samples between
    fractions `lo` and `hi` of the change, back to `level` (uncertainties from the line's
    covariance). A reply read late (the host's loop busy when it came) carries a later time
    than its ERPM's: replies later than the line by more than LATE_SIGMAS robust deviations
    (at least LATE_MIN_S) are left out, the latest first and never below MIN_RAMP_SAMPLES,
    and the line fitted again."""
    span = target - level
    frac = (erpm - level) / span
    w = (frac > lo) & (frac < hi)
    line = _ramp_line(t[w], erpm[w], span)
    for _ in range(2):
        if line is None:
            return None
        t0, slope, mid, _ = line
        late = (t[w] - t0) - (erpm[w] - mid) / slope  # how much later than the line says
        centre = float(np.median(late))
        spread = 1.4826 * float(np.median(np.abs(late - centre)))
        keep = late <= centre + max(LATE_SIGMAS * spread, LATE_MIN_S)
        # Never below MIN_RAMP_SAMPLES: past that, the latest are the least trusted.
        room = keep.size - MIN_RAMP_SAMPLES
        if keep.all() or room <= 0:
            break
        if np.count_nonzero(~keep) > room:
            keep = np.ones(keep.size, bool)
            keep[np.argsort(late)[keep.size - room:]] = False
        w[np.flatnonzero(w)[~keep]] = False
        line = _ramp_line(t[w], erpm[w], span)
    if line is None:
        return None
    t0, slope, mid, cov = line
    start = t0 + (level - mid) / slope
    # d start / d slope = -(level - mid) / slope^2, d start / d mid = -1 / slope
    g = np.array([-(level - mid) / slope ** 2, -1.0 / slope])
    sigma = math.sqrt(max(float(g @ cov @ g), 0.0))
    n = int(np.count_nonzero(w))
    return Ramp(Fit(start, sigma, n), t0 + (target - mid) / slope,
                Fit(slope, math.sqrt(max(float(cov[0, 0]), 0.0)), n))


def _ramp_line(t: np.ndarray, erpm: np.ndarray,
               span: float) -> tuple[float, float, float, np.ndarray] | None:
    """ERPM = slope (t - t0) + mid, t0 the samples' mean time: (t0, slope, mid, covariance);
    None with fewer than 3 samples or a slope against the change."""
    if t.size < 3:
        return None
    t0 = float(t.mean())
    a = np.column_stack([t - t0, np.ones(t.size)])
    coef, *_ = np.linalg.lstsq(a, erpm, rcond=None)
    slope, mid = float(coef[0]), float(coef[1])
    if slope * span <= 0:
        return None
    resid = float(np.sum((a @ coef - erpm) ** 2))
    return t0, slope, mid, resid / max(t.size - 2, 1) * np.linalg.inv(a.T @ a)


def quadratic_fit(t: np.ndarray, d: np.ndarray, onset: float, t_ref: float,
                  moving: bool) -> Fit:
    """The range's acceleration from the onset on: d = d0 (- v (t - t_ref) when `moving`)
    + c/2 (t - ts)^2 after ts. Returns c with its uncertainty. ts is the ERPM's `onset`, or
    within ONSET_SLACK_S of it where that fits the range better: the lidar's clock and the
    VESC's replies are mapped onto the host's separately, each with its own few ms."""
    best: tuple[float, Fit] | None = None
    for ts in onset + np.arange(-ONSET_SLACK_S, ONSET_SLACK_S + 1e-9, 0.0005):
        cols = [np.ones_like(t)]
        if moving:
            cols.append(-(t - t_ref))
        cols.append(0.5 * np.maximum(t - ts, 0.0) ** 2)
        a = np.column_stack(cols)
        coef, *_ = np.linalg.lstsq(a, d, rcond=None)
        resid = float(np.sum((a @ coef - d) ** 2))
        if best is None or resid < best[0]:
            cov = resid / max(t.size - a.shape[1], 1) * np.linalg.pinv(a.T @ a)
            best = (resid, Fit(float(coef[-1]), math.sqrt(max(float(cov[-1, -1]), 0.0)),
                               int(t.size)))
    assert best is not None
    return best[1]


def combine(fits: Sequence[Fit]) -> Fit | None:
    """Several runs' fits of one quantity: the inverse-variance mean; its uncertainty is the
    larger of the fits' combined one and the runs' own scatter (standard error)."""
    fits = [f for f in fits if math.isfinite(f.value) and math.isfinite(f.sigma)]
    if not fits:
        return None
    values = np.array([f.value for f in fits])
    weights = 1.0 / np.maximum(np.array([f.sigma for f in fits]), 1e-9) ** 2
    mean = float(values @ weights / weights.sum())
    sigma = math.sqrt(1.0 / weights.sum())
    if values.size > 1:
        sigma = max(sigma, float(values.std(ddof=1)) / math.sqrt(values.size))
    return Fit(mean, sigma, sum(f.samples for f in fits))


def servo_line(servo: Sequence[float], delta: Sequence[float]) -> tuple[Fit, Fit]:
    """servo = gain x delta + offset over the steering segments: (gain, offset)."""
    x, y = np.asarray(delta, float), np.asarray(servo, float)
    a = np.column_stack([x, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    resid = float(np.sum((a @ coef - y) ** 2))
    cov = resid / max(x.size - 2, 1) * np.linalg.inv(a.T @ a)
    n = int(x.size)
    return (Fit(float(coef[0]), math.sqrt(max(cov[0, 0], 0.0)), n),
            Fit(float(coef[1]), math.sqrt(max(cov[1, 1], 0.0)), n))
