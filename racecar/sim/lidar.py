"""The simulated Hokuyo: ray casting against the world, with the sensor's noise and dropouts.

This module owns turning a pose and a `World` into a `Scan` exactly as the driver delivers one:
float32 ranges, float64 angles from the model's `PP` values (`drivers.hokuyo_models.MODELS`),
a class per beam, the sensor's timestamp and the detection range a no-echo beam stands for.
All beams are cast at once, with no loop over beams or segments: against every obstacle, and
against each wall segment for the beams inside the angle it subtends (the beam-segment pairs
enumerated with numpy). It does not decide when scans happen (the runner does) and does not
model the sweep's motion blur: each scan is a snapshot at its timestamp.

What each beam says (`drivers.types.Beam`), as the real sensor would:

- NO_ECHO: the beam hits nothing, or the nearest surface it hits lies beyond the range at which
  a surface of that reflectance is seen (`visible_range_m`), or its range is beyond DMAX.
- TOO_NEAR: the measured range is inside DMIN (something on the window).
- ERROR: a dropout (`dropout_fraction` of the beams, at random, whatever they hit).
- RANGE otherwise, with Gaussian noise on the distance.

The reflectance model: a surface is seen out to the datasheet's white range at the white
reference's reflectance (0.9) and to its dark range at 0.1; in between and below, the range
follows the power law through those two points (range proportional to reflectance ** k, k =
ln(white / dark) / ln 9: 0.42 for the UST-10LX, about 0.5 where the dark figure came from
the inverse-square law), and no surface is seen farther than the white range. The incidence angle
is not modelled: a wall seen at a grazing angle echoes as if faced.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.hokuyo_models import (
    DARK_REFLECTANCE,
    WHITE_REFLECTANCE,
    DetectionRange,
    detection_range,
)
from drivers.types import Beam, LidarParams, Scan
from racecar.sim.world import World, in_car_frames

# What a beam without a range carries in `ranges_m`: the driver's value for an error code is
# not a distance either, and consumers must look at `beams` first.
INVALID_RANGE_M = 0.0


def visible_range_m(ranges: DetectionRange, reflectance: np.ndarray) -> np.ndarray:
    """How far a surface of each `reflectance` (0 to 1) is seen, by the module's power law."""
    k = math.log(ranges.white_m / ranges.dark_m) / math.log(WHITE_REFLECTANCE / DARK_REFLECTANCE)
    relative = np.minimum(np.asarray(reflectance, dtype=np.float64), WHITE_REFLECTANCE)
    return ranges.white_m * (relative / WHITE_REFLECTANCE) ** k


# Each segment's interval of beam angles, and the same shifted by a turn (see below).
_WRAP_RAD = np.array([[0.0], [2.0 * np.pi]])


class SimLidar:
    """One lidar model with its noise; `scan(pose, world, time_s)` gives the next `Scan`.

    Each scan is stamped with `detection_range_m`: the config's `lidar.detection_range_m` if
    it is not 0, else the model's datasheet range for a dark surface, as the driver does.
    """

    def __init__(self, params: LidarParams, range_noise_m: float, dropout_fraction: float,
                 rng: np.random.Generator, detection_range_m: float = 0.0) -> None:
        ranges = detection_range(params.model)
        if ranges is None:
            raise ValueError(f"no datasheet detection range for {params.model!r}")
        self.params = params
        self.ranges = ranges
        self.detection_range_m = detection_range_m or ranges.dark_m
        self.range_noise_m = range_noise_m
        self.dropout_fraction = dropout_fraction
        self._rng = rng
        steps = np.arange(params.first_step, params.last_step + 1)
        self.angles_rad = np.asarray(params.step_angle_rad(steps), dtype=np.float64)
        self._cos, self._sin = np.cos(self.angles_rad), np.sin(self.angles_rad)
        self._dirs = np.stack([self._cos, self._sin], axis=1)
        self._angle0 = float(self.angles_rad[0])
        self._step = 2.0 * np.pi / params.steps_per_rev
        self._seq = 0
        # The walls' visible ranges, worked out again only for another world's walls.
        self._walls_seen: tuple[np.ndarray, np.ndarray] | None = None

    def true_ranges(self, pose: tuple[float, float, float], world: World) -> np.ndarray:
        """Noise-free range of every beam to the nearest surface (infinity for no hit)."""
        return self._cast(pose, world, math.inf)[0]

    def _cast(self, pose: tuple[float, float, float], world: World,
              radius_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Each beam's range to the nearest surface, and whether that surface echoes; walls
        farther than `radius_m` may be left out (a large world's tiles, `World.facing`)."""
        poses = np.array([pose])
        best = np.full(self.angles_rad.shape, np.inf)
        reach = np.zeros(self.angles_rad.shape)  # how far the nearest surface can be seen
        if len(world.segments):
            front = world.facing(pose[0], pose[1], radius_m)
            segs = in_car_frames(poses, world.segments[front].reshape(-1, 2))[0].reshape(-1, 4)
            best, reach = self._nearest_segment_hits(segs, self._wall_reach(world)[front])
        centres, radii, reflectances = world.circles
        if len(centres):
            hits = self._hit_circles(in_car_frames(poses, centres)[0], radii)
            nearest = hits.argmin(axis=1)
            circle = hits[np.arange(len(hits)), nearest]
            nearer = circle < best
            best = np.where(nearer, circle, best)
            reach = np.where(nearer, visible_range_m(self.ranges, reflectances)[nearest], reach)
        return best, best <= reach

    def _wall_reach(self, world: World) -> np.ndarray:
        """How far each of `world`'s wall segments can be seen."""
        reflectances = world.segment_reflectances
        if self._walls_seen is None or self._walls_seen[0] is not reflectances:
            self._walls_seen = (reflectances, visible_range_m(self.ranges, reflectances))
        return self._walls_seen[1]

    def _nearest_segment_hits(self, segs: np.ndarray,
                              visible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Range (B,) of each beam to the nearest segment (S, 4) in the car frame, and the
        `visible` (S,) range of that segment (0 where a beam hits none).

        A segment can only be hit by the beams inside the angle it subtends at the sensor, and
        most beams see only one or two segments, so the beam-segment pairs are enumerated from
        those angular intervals (all at once, with `np.repeat`) instead of testing all B x S.
        """
        ax, ay, bx, by = segs.T
        ex, ey = bx - ax, by - ay
        th_a = np.arctan2(ay, ax)
        span = np.remainder(np.arctan2(by, bx) - th_a + np.pi, 2 * np.pi) - np.pi
        lo = np.remainder(th_a + np.minimum(span, 0.0) + np.pi, 2 * np.pi) - np.pi
        # An interval starting below +pi may run past it; its part beyond pi is the same beams
        # as the interval shifted by -2 pi (a field of view is always under 360 degrees).
        lo = lo - _WRAP_RAD
        hi = lo + np.abs(span)
        # Beam indices inside [lo, hi]; the 1e-9 keeps a beam that passes exactly through an
        # end point (the brute-force cast counts it, u = 0 or 1).
        k0 = np.maximum(np.ceil((lo - self._angle0) / self._step - 1e-9), 0).astype(np.int64)
        k1 = np.minimum(np.floor((hi - self._angle0) / self._step + 1e-9),
                        len(self.angles_rad) - 1).astype(np.int64)
        counts = np.maximum(k1 - k0 + 1, 0).ravel()
        seg = (np.arange(2 * len(segs)) % len(segs)).repeat(counts)  # both intervals' segment
        beam = np.arange(counts.sum()) + (k0.ravel() - (counts.cumsum() - counts)).repeat(counts)
        # The ray-line intersection t = (a x e) / (d x e): the numerator is the segment's alone.
        den = self._cos[beam] * ey[seg] - self._sin[beam] * ex[seg]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (ax * ey - ay * ex)[seg] / den
        # Only hits ahead of the sensor count; a beam parallel to a segment gives inf or nan.
        t = np.where(t > 0.0, t, np.inf)
        best = np.full(self.angles_rad.shape, np.inf)
        np.minimum.at(best, beam, t)
        # Where two segments tie (a polyline's vertex) either one's reach will do.
        nearest = t == best[beam]
        reach = np.zeros(self.angles_rad.shape)
        reach[beam[nearest]] = visible[seg[nearest]]
        return best, reach

    def _hit_circles(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """Beam-circle ranges (B, C): the first root of |t d - c| = r along each unit beam."""
        b = self._dirs @ centres.T  # projection of each centre on each beam
        disc = b * b - (np.einsum("ij,ij->i", centres, centres) - radii * radii)
        root = np.sqrt(np.maximum(disc, 0.0))
        near = b - root
        # A sensor inside a circle sees its far side; the Hokuyo's minimum range hides that anyway.
        t = np.where(near > 0.0, near, b + root)
        return np.where((disc >= 0.0) & (t > 0.0), t, np.inf)

    def scan(self, pose: tuple[float, float, float], world: World, time_s: float) -> Scan:
        """A `Scan` of the world from `pose` at `time_s`, with range noise and dropouts."""
        p = self.params
        # No surface is seen beyond the white range (`visible_range_m`): walls beyond it can
        # only give no-echo beams, which they give when left out.
        ranges, echoes = self._cast(pose, world, self.ranges.white_m)
        ranges = ranges + self._rng.normal(0.0, self.range_noise_m, ranges.shape)
        near = ranges < p.range_min_m
        valid = echoes & (ranges <= p.range_max_m) & ~near
        beams = np.where(valid, np.uint8(Beam.RANGE), np.uint8(Beam.NO_ECHO))
        beams[near] = Beam.TOO_NEAR
        if self.dropout_fraction > 0.0:
            dropped = self._rng.random(ranges.shape) < self.dropout_fraction
            beams[dropped] = Beam.ERROR
            valid &= ~dropped
        out = np.where(valid, ranges, INVALID_RANGE_M).astype(np.float32)
        scan = Scan(ranges_m=out, angles_rad=self.angles_rad, beams=beams,
                    sensor_time_s=time_s, host_time_s=time_s, seq=self._seq,
                    detection_range_m=self.detection_range_m)
        self._seq += 1
        return scan
