"""The two named controllers, side by side: `seed` (the lab report's, literally) and `best` (ours).

A preset owns the controller: every key of the [wall_follow], [pid], [speed], [safety],
[steering], [window] and [recovery] sections. `preset = "seed"` or `preset = "best"` in `config.toml` sets each of them
to that preset's column of the table below, whatever the file says for it (the file's own value is
still validated, so a typo is never silent). `preset = "custom"` uses the file's values, and
keys missing from the file take the schema defaults, which are the `best` column (a test keeps
them equal). The other sections (lidar, vesc, drive: mode, side, speed and desired distance,
car geometry, actuation gains) describe the car and the task, and no preset touches them;
nor does one touch the three `[safety]` keys that are the car's measured physics (`CAR_KEYS`:
the actuation delay, braking deceleration and acceleration that `racecar calibrate` writes).

Values are in the config file's units (degrees where the key ends in `_deg`) and Enum values
are their strings, exactly as they would be written in TOML.

Where the report leaves a value unstated, the seed column says so in its note: the corner
factor (2.0), the closest proportion (0.5), the PID's assumed rate (40 Hz, the Hokuyo
UST-10LX's), and what a cone with no usable range means: nothing near for a side cone (as the
seed's "inf" for no return), a stop for the front cone (the gate cannot justify moving). A beam
with no echo is a range in the seed's cones, an infinite one, as the report's code reads no
return (`safety.no_echo = "infinity"`): a front cone of no echoes is clear. A beam too near is
a range at the sensor's minimum in both presets, and only error beams are "no usable range".

This module is data only: it imports nothing from the rest of the package.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any


class Preset(str, enum.Enum):
    SEED = "seed"  # the report's controller, literally
    BEST = "best"  # ours: the improvements, each a switch below
    CUSTOM = "custom"  # the file's values as written


@dataclass(frozen=True, slots=True)
class Row:
    key: str  # dotted config key
    seed: Any
    best: Any
    why: str  # for `best`, why it differs; for `seed`, where the value comes from


# Every key of the controller's sections: key, seed, best, and why. First
# where the presets differ, then the report's numbers both keep, then the values of our
# repairs that the seed's switches leave unused.
TABLE: tuple[Row, ...] = (
    # -- where they differ ------------------------------------------------------------------------
    Row("wall_follow.corner_factor",       2.0,       4.0,
        "seed: unstated, 2.0 chosen; best: a corner seen ~1.85 m ahead leaves room to turn at "
        "the 1.2 m radius the right servo limit allows"),
    Row("window.enabled",                  False,     True,
        "seed: the follower's wish goes to the gate as is; best: shaped into an arc the car "
        "can drive, clear beyond the stopping distance, so hairpins, steps and wall tips are "
        "turned in time (the three map runs and the race tracks: no stop for good)"),
    Row("recovery.enabled",                False,     True,
        "seed: a stop lasts until the way clears; best: creep round, or back out and turn "
        "(a pocket, a turn too tight round a wall's tip), then a stop with reason stuck"),
    Row("wall_follow.corner_cone_deg",     180.0,     15.0,
        "seed: the whole front third (report §2.1.1); best: a corner is a wall ahead. In a "
        "1.4-3.1 m hall both walls fill the front third and read as a corner, the far wall "
        "joined the fit and the car turned away into a gate stop: sweep (2000 cases, 600 "
        "wall-following) false stops 73 -> 24 (71 -> 14 in halls), 15 and 20 alike; Table I "
        "and the 45-degree and corner runs unchanged"),
    Row("wall_follow.corner_gap_m",        0.0,       1.0,
        "seed: any wall ahead is a corner; best: only one the outline joins to the followed "
        "wall. A right-wall follower read a right bend's outer wall as a corner and asked for "
        "full lock left, so the window turned right late, an arc at a time: at 3.5 m/s "
        "Hockenheim right 0.873 -> 0.966 of the cruise distance, Austin left 0.911 -> 0.961"),
    Row("wall_follow.keep_fraction",       0.5,       0.8,
        "seed: unstated, 0.5 chosen (at a corner it drops every front point); best: keeps the "
        "nearer front points, so the fitted wall bends into the corner"),
    Row("wall_follow.fit",                 "ols",     "tls",
        "perpendicular distances fit a wall of any orientation; y-on-x fails on a wall ahead"),
    Row("wall_follow.lookahead_m",         0.0,       0.9,
        "steer on the distance 0.9 m ahead: damping ratio (0.9 + 0.27) / 2 x sqrt(kp / 0.325) "
        "~1.3 with kp 1.5 (the lidar 0.27 m ahead of the rear axle), no overshoot; it also "
        "turns into a concave corner early enough for the gate's 0.09 m cushion (0.7 m and "
        "kp 1.0: the gate stopped the turn for good, score 0.956; now 0.985, no stop)"),
    Row("wall_follow.limit_turns",         False,     True,
        "the convex corner at 0.25 m: full lock swept the inner side over the corner and the "
        "gate held the car for good (travel 5.1 of 17 m); capped, it drives all 17 m with no "
        "stop (score 0.968, 0.078 m from the corner at worst)"),
    Row("wall_follow.lost_wall_m",         0.0,       3.0,
        "seed: no wall fit stops at once (report §2.1.2 needs two points); best: a wall that "
        "ends into open space is looked for again, heading held, for 3 m before a no_wall "
        "stop (the issue's run: stopped for good at the opening, 0.36 m from anything)"),
    Row("pid.kp",                          0.8,       1.5,
        "the lookahead damps the loop, so a stiffer kp settles sooner: Table I's worst straight "
        "row (right, 1.5 m/s) 0.9803 with kp 1.0 and 0.7 m, 0.9823 now"),
    Row("pid.ki",                          0.2,       0.1,
        "only trims a steering bias; clamped, so a smaller gain is enough"),
    Row("pid.dt_from_scan",                False,     True,
        "dt from the sensor's timestamps, not an assumed 40 Hz"),
    Row("pid.clamp_integral",              False,     True,
        "no wind-up while the car is held or the steering saturated"),
    Row("pid.reset_on_mode_change",        False,     True,
        "integral and derivative restart after a hold or a lost wall"),
    Row("pid.derivative_on_measurement",   False,     True,
        "no derivative kick when the setpoint or the mode changes"),
    Row("pid.derivative_filter_s",         0.0,       0.05,
        "first-order filter on the derivative against 1 cm of lidar noise at 40 Hz"),
    Row("pid.limit_output",                False,     True,
        "never ask for more steering than the servo gives"),
    Row("speed.adaptive",                  False,     True,
        "slower into turns (lateral acceleration) and toward obstacles (comfortable braking)"),
    Row("safety.method",                   "cones",   "footprint",
        "the car's rectangle swept along the commanded arc: sees inside a turn, ignores a wall "
        "beside a straight path"),
    Row("safety.stopping_model",           "seed",    "physical",
        "reaction time x v + v^2 / 2a, not a flat 0.85 m above 1.5 m/s"),
    Row("safety.speed_source",             "command", "reachable",
        "the car may be faster than it was asked to be, but not faster than its motor can make "
        "it by the time the brake acts: Table II at 4 m/s head-on stopped 1.04 m short with "
        "max_measured (it assumed 4 m/s at ~2.9), 0.44 m with reachable"),
    Row("safety.latch",                    False,     True,
        "a stop holds until the path is clear for release_clear_s: no stop-and-go chatter"),
    Row("safety.min_valid_fraction",       0.0,       0.25,
        "stop when under a quarter of the forward beams are usable, i.e. not errors (seed: an "
        "empty front cone); no echo is free space, not a reason to stop"),
    Row("safety.no_echo",                  "infinity", "detection_range",
        "seed: the report's code reads no return as infinity in every cone, so a cone of no "
        "echoes is clear however fast the car goes; best: free space only as far as a dark "
        "surface would have echoed (lidar.detection_range_m), the speed capped so that the "
        "stopping region stays inside it"),
    Row("safety.straight_escape",          False,     True,
        "the commanded steering is held only over the reaction (and the servo's time to "
        "straighten), then the braking may run straight; a stop brakes along the path last "
        "judged clear. At 3-4 m/s, 0.02-0.06 rad of steering noise toward the followed wall, "
        "held for all 1.1-1.8 m of stopping, swept it 1.2-2 m ahead: sweep false stops 24 -> 5 "
        "(braking straight would have kept 0.22-0.36 m); Tables I-III unchanged"),
    Row("safety.cushion_no_closer",        False,     True,
        "a car started 0.12-0.16 m off a wall with 2-2.6 cm of lidar noise had points inside "
        "its 0.084-0.092 m side cushion, which any path hits: held, 3 of 5 for good. Now it may "
        "move where it gets no closer (at rest: than the deepest point; moving: no point deeper, "
        "none in): false stops 5 -> 0, near-miss stops 45 -> 23; Tables I-III unchanged"),
    Row("safety.confirm_lone_point",       False,     True,
        "at 3.5 m/s round a thin wall's tip, one beam of 2.6 cm noise read 0.1 m nearer than "
        "both neighbours, in the side cushion: a stop nothing called for (progress run 1392). "
        "A lone point beside the car now waits for one of the next two scans, never one "
        "ahead or one the bare car would meet a scan later: progress false stops 1 -> 0 "
        "(--seed 1, 2000 runs, 8 runs with fewer stops, the rest identical); Tables I-III "
        "identical (tried on points ahead too, Table II's end distances fell up to 2.3 cm)"),
    # -- the report's numbers, kept by both (best uses the cones only if method = cones) ----------
    Row("pid.kd",                          0.03,      0.03,   "report §2.1.3"),
    Row("pid.assumed_dt_s",                0.025,     0.025,  "unstated: one scan at 40 Hz"),
    Row("safety.front_cone_deg",           30.0,      30.0,   "report §2.2.2: +-15 degrees"),
    Row("safety.side_cone_inner_deg",      20.0,      20.0,   "report §2.2.2"),
    Row("safety.side_cone_outer_deg",      40.0,      40.0,   "report §2.2.2"),
    Row("safety.cone_lowest_fraction",     0.25,      0.25,   "report §2.2.2"),
    Row("safety.front_min_distance_m",     0.25,      0.25,   "report: bumper 0.21 + 0.04"),
    Row("safety.side_min_distance_m",      0.18,      0.18,   "report: tyres 0.14 + 0.04"),
    Row("safety.side_stop_front_below_m",  0.8,       0.8,    "report §2.2.2"),
    Row("safety.seed_stop_time_s",         0.33,      0.33,   "report §2.2.2"),
    Row("safety.seed_stop_speed_mps",      1.5,       1.5,    "report §2.2.2"),
    Row("safety.seed_stop_flat_m",         0.85,      0.85,   "report §2.2.2"),
    # -- our repairs' values, unused by the seed's switches ----------------------------------------
    Row("wall_follow.turn_clearance_m",    0.02,      0.02,   "2x the lidar's noise: no flicker"),
    Row("wall_follow.lost_wall_speed_mps", 0.5,       0.5,
        "half the default cruise: 6 s to search 3 m, 0.13 m stopping distance"),
    Row("pid.max_dt_s",                    0.2,       0.2,    "8 lost scans restart the D term"),
    Row("pid.integral_limit_m_s",          0.5,       0.5,    "x ki 0.1: 0.05 rad of trim at most"),
    Row("speed.min_speed_mps",             0.3,       0.3,    "above the VESC's ~0.2 m/s minimum"),
    Row("speed.max_lateral_accel_mps2",    3.0,       3.0,    "half of a 6 m/s^2 tyre grip"),
    Row("speed.approach_decel_mps2",       3.0,       3.0,
        "half of the grip, as the turn limit: braking and turning at once stay inside the 6 "
        "m/s^2 friction circle (4.2). A quarter (1.5) slowed the car for every bend's outer wall "
        "straight ahead: race tracks at 2 and 3.5 m/s, 0.8 m, 6 tracks, 0.76 -> 0.88 of cruise. "
        "With the window on (best) unused, as the standoff and the band: the window limits the "
        "speed to the clearance along the arc it hands on (Montreal's hairpin at 3.5 m/s: "
        "crawled round at the floor, the outer wall straight ahead, 0.84 -> 0.93 of cruise)"),
    Row("speed.approach_standoff_m",       0.5,       0.5,    "room left ahead of the bumper"),
    Row("speed.followed_wall_band_m",      0.05,      0.05,
        "5x the lidar's noise: the followed wall is no obstacle while the state law can land"),
    Row("safety.scan_period_s",            0.025,     0.025,  "a 40 Hz lidar"),
    Row("safety.processing_delay_s",       0.005,     0.005,  "a step is < 0.1 ms; 5 ms: jitter"),
    Row("safety.actuation_delay_s",        0.03,      0.03,   "seed-notes: command to torque"),
    Row("safety.brake_decel_mps2",         5.0,       5.0,    "6 m/s^2 grip, 1.2 margin"),
    Row("safety.max_accel_mps2",           4.0,       4.0,
        "seed-notes' +3 m/s^2 with a 1.33 margin: measure the car"),
    Row("safety.footprint_margin_m",       0.09,      0.09,
        "the report's 0.1 m goal: Table II at +-80 deg ended 0.056 m off the wall with 0.04, "
        "0.112 m now"),
    Row("safety.footprint_front_margin_m", 0.09,      0.09,
        "Tables II and III at 0.5-1 m/s ended 0.065-0.09 m short with 0.04, 0.115-0.14 now"),
    Row("safety.side_margin_gap_fraction", 0.4,       0.4,
        "a wall followed at 0.25 m leaves 0.11 m: the side cushion is 0.044 m there"),
    Row("safety.release_clear_s",          0.3,       0.3,    "12 clear scans before moving on"),
    Row("safety.release_margin_m",         0.1,       0.1,
        "10x the lidar's noise: no chatter; as free path, so a car beside a close wall releases"),
    Row("safety.steering_rate_radps",      3.2,       3.2,
        "seed-notes' servo slew rate: straightening 0.06 rad adds 19 ms of reaction"),
    Row("safety.cushion_tolerance_m",      0.005,     0.005,
        "how much closer one stopping path may bring the car to what is inside its cushion"),
    # -- the steering law (racecar.control.steering_law): the seed's is the PID; its numbers are best's ----
    Row("safety.rest_noise_m",             0.0,       0.03,
        "at rest beside a wall turned 6-10 degrees toward it, 2-3 cm of range noise put one "
        "point inside the cushions or none: relaxed or not, the car was held (a false stop); "
        "3 cm is three times the UST-10LX's noise. Unused by the seed (cushion_no_closer off)"),
    Row("steering.law",                    "pid",     "state",
        "the PID on the distance 0.9 m ahead is a fixed-gain PD: its poles scale with speed "
        "(1.1 rad/s at 0.5 m/s), and its integral stores the approach. The state law places "
        "them at every speed, heads at the wall and turns out at the last moment. From 1.0 m, "
        "45 degrees toward the wall, mean |error| 0-3 / 3-6 / 6-8 s at 0.5 m/s 267 / 67 / 30 "
        "mm -> 148 / 0.4 / 0.3 mm, at 1.5 m/s 159 / 10 / 7.5 -> 85 / 0.4 / 0.3 mm; Table I "
        "straight 0.982-0.989 -> 0.990-0.995, corners 0.985 / 0.968 -> 0.988 / 0.971"),
    Row("steering.max_rate_per_s",         3.0,       3.0,
        "the distance loop's pole at speed, its heading loop's at 2x: at 6 rad/s ~55 ms of "
        "delay (half a scan, processing, actuation) costs only ~20 degrees of phase"),
    Row("steering.min_lookahead_m",        0.3,       0.3,
        "at a crawl the error decays at v / 0.3 m (0.45 m: 5.7 mm over 3-6 s from the 45-degree "
        "start at 0.5 m/s, 0.3 m: 1.1 mm), no tighter a turn for a small error"),
    Row("steering.heading_rate_ratio",     2.0,       2.0,
        "poles at v / l and 2 v / l: a damping ratio of 1.06, no overshoot"),
    Row("steering.approach_max_deg",       55.0,      55.0,
        "the steepest approach asked for: from the seed's 45-degree start the car turns in "
        "while it is still slow (the fastest approach from rest does), then out"),
    Row("steering.turn_out_fraction",      0.9,       0.9,
        "the turn out is planned at 90 % of the tightest (1.2 m radius right), the rest to "
        "correct with (0.95 overshot 33-46 mm from some headings, 0.7 landed 10 mm slower); "
        "never tighter than keeps the nose's dip within half the corridor's room (the 0.25 m "
        "convex corner: without that bound the landing swept the cushion, a stop for good)"),
    Row("steering.delay_s",                0.05,      0.05,
        "half a scan, processing and actuation (47.5 ms): the law steers the state the car "
        "will be in when the command acts, so a late turn out does not overshoot"),
    Row("window.arcs",                     21,        21,     "one every ~2 degrees of steering"),
    Row("window.horizon_s",                0.3,       0.3,
        "0.3 s beyond the stopping distance: at 2 m/s a turn starts 0.6 m before the gate "
        "would have to stop it"),
    Row("window.margin_m",                 0.15,      0.15,   "and 15 cm more, beyond the cushions"),
    Row("window.look_s",                   1.0,       1.0,
        "an arc blocked within 1 s of travel leads into something: at 1.5 m/s 1.5 m, more "
        "than the 0.92 m turning radius, so a step is turned at in time; at a crawl the "
        "follower's own approach is left alone (Table I unchanged)"),
    Row("window.keep_speed_fraction",      0.7,       0.7,
        "nearest the wish among the arcs keeping 70 % of the fastest's speed"),
    Row("recovery.wait_s",                 1.0,       1.0,
        "a person who steps in front and away again is waited for, not driven round"),
    Row("recovery.creep_speed_mps",        0.3,       0.3,    "the speed floor, a walking pace"),
    Row("recovery.creep_distance_m",       0.5,       0.5,    "then the follower drives again"),
    Row("recovery.reverse_speed_mps",      0.4,       0.4,
        "walking pace: 0.4 m/s stops within ~5 cm on what the scan sees at the rear sides"),
    Row("recovery.reverse_distance_m",     0.8,       0.8,
        "less than a car length and never farther than it drove: ground its scans saw"),
    Row("recovery.attempts",               4,         4,      "then a stop that says why"),
    Row("recovery.turn_legs",              16,        16,
        "a U-turn in a 1.3 m pocket takes ~10 legs; 16 before trying the other way"),
    Row("recovery.progress_m",             2.0,       2.0,    "2 m driven on: the attempts renew"),
    Row("recovery.memory_m",               4.0,       4.0,
        "the last 4 m driven: five times the longest leg backwards"),
    Row("steering.trim_ki",                0.1,       0.1,    "as pid.ki: a steering bias only"),
    Row("steering.trim_band_m",            0.02,      0.02,
        "the trim integrates only within 2 cm of the line: never the approach"),
    Row("steering.trim_band_deg",          2.0,       2.0,    "... and within 2 degrees of parallel"),
    Row("steering.trim_leak_s",            10.0,      10.0,   "what it holds fades in ~10 s"),
    Row("steering.trim_limit_m_s",         0.5,       0.5,    "x trim_ki 0.1: 0.05 rad at most"),
    Row("steering.second_wall_fraction",   0.8,       0.8,
        "at the concave corner the line through both walls is tilted ~11 degrees and 0.51 m "
        "off: a car on it is 'on its approach' and turned too late (a gate stop for good, "
        "score 0.957); the front median 1.95 m against the line's 2.67 m says second wall. "
        "Heading at the followed wall alone, the two agree (1.0)"),
)


# The car's own physics, which `racecar calibrate` measures: the table lists them (both columns
# are the schema's default), but no preset sets them, so the file's measured values hold.
CAR_KEYS = frozenset(("safety.actuation_delay_s", "safety.brake_decel_mps2",
                      "safety.max_accel_mps2"))


def preset_values(preset: Preset) -> dict[str, Any]:
    """The dotted keys `preset` sets, with their values; empty for `custom`."""
    if preset is Preset.CUSTOM:
        return {}
    column = "seed" if preset is Preset.SEED else "best"
    return {row.key: getattr(row, column) for row in TABLE if row.key not in CAR_KEYS}
