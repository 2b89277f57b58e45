"""The sections of `config.toml`: one frozen dataclass a table, and `Config`, the whole file.

Every key is declared here with its default, bounds and a one-line description
(`racecar.config.keys.param`); the enums are the keys' choices. Pure data: no file is read here,
and nothing here knows about devices or control.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from racecar.config.keys import Options, param
from racecar.config.presets import Preset
from racecar.errors import ConfigError


@dataclass(frozen=True, slots=True)
class LidarConfig:
    """The Hokuyo: where it is and how patient to be with it."""

    port: str = param("/dev/sensors/hokuyo",
                      doc="pyserial URL: a device path, or socket://HOST:10940 for Ethernet")
    baudrate: int = param(115200, lo=1200, hi=3_000_000,
                          doc="bit rate for RS-232 models; ignored by USB and Ethernet")
    answer_timeout_s: float = param(1.0, lo=0.01, hi=30.0,
                                    doc="longest wait for a reply to one command")
    stall_timeout_scans: float = param(10.0, lo=1.0, hi=400.0,
                                       doc="reopen the sensor after this many periods without a scan")
    reopen_backoff_max_s: float = param(2.0, lo=0.01, hi=60.0,
                                        doc="longest wait between attempts to reopen a lost port")
    status_poll_s: float = param(0.05, lo=0.01, hi=10.0,
                                 doc="ask the sensor's II self-test this often while streaming")
    detection_range_m: float = param(0.0, lo=0.0, hi=100.0,
                                     doc="a beam with no echo is free space this far; "
                                         "0: the model's datasheet range for a dark surface")


@dataclass(frozen=True, slots=True)
class VescConfig:
    """The VESC: where it is and how often to ask it for telemetry."""

    port: str = param("/dev/sensors/vesc", doc="pyserial URL of the VESC's USB or UART port")
    baudrate: int = param(115200, lo=1200, hi=3_000_000,
                          doc="bit rate for a UART link; ignored by USB")
    answer_timeout_s: float = param(0.5, lo=0.01, hi=30.0,
                                    doc="longest wait for a reply to one request")
    telemetry_rate_hz: float = param(50.0, lo=1.0, hi=500.0,
                                     doc="how often GET_VALUES is polled")
    telemetry_timeout_s: float = param(0.1, lo=0.01, hi=10.0,
                                       doc="telemetry older than this is stale")
    telemetry_lead_s: float = param(0.003, lo=0.0, hi=0.02,
                                    doc="while scans flow, GET_VALUES is asked this long before "
                                        "each expected scan instead of on the rate's beat; 0: "
                                        "on the beat")
    reopen_backoff_max_s: float = param(2.0, lo=0.01, hi=60.0,
                                        doc="longest wait between attempts to reopen a lost port")


class DriveMode(str, enum.Enum):
    WALL_FOLLOW = "wall_follow"  # the wall follower steers and sets the speed
    STRAIGHT = "straight"  # constant speed, steering zero: the seed's safety experiments
    CONTROLLER = "controller"  # drive.controller's wish (racecar.control.controller)


class FollowSide(str, enum.Enum):
    LEFT = "left"
    RIGHT = "right"


class FitMethod(str, enum.Enum):
    OLS = "ols"  # ordinary least squares, y on x (the seed's regression)
    TLS = "tls"  # total least squares: perpendicular distances, any orientation


class SafetyMethod(str, enum.Enum):
    CONES = "cones"  # the seed's front and side cones
    FOOTPRINT = "footprint"  # the car's rectangle swept along the commanded arc


class NoEcho(str, enum.Enum):
    """What the gate makes of a beam that returned no echo (`drivers.types.Beam.NO_ECHO`)."""

    INFINITY = "infinity"  # the seed's: no return is infinitely far, clear however fast
    # Free space to the scan's detection range and unknown beyond it: the speed is capped so
    # that the stopping region stays inside it.
    DETECTION_RANGE = "detection_range"


class StoppingModel(str, enum.Enum):
    SEED = "seed"  # 0.33 s x v up to 1.5 m/s, 0.85 m above
    PHYSICAL = "physical"  # reaction time x v + v^2 / (2 a_brake)


class SpeedSource(str, enum.Enum):
    COMMAND = "command"  # the desired command's speed (the seed's "last drive command")
    MAX_MEASURED = "max_measured"  # the larger of that and the VESC's measured speed
    # The fastest the car can be when the brake acts: fresh measured speed plus what the motor
    # can add in the telemetry's age and the reaction time, never above what it was told.
    REACHABLE = "reachable"


class ActuationMode(str, enum.Enum):
    DUTY = "duty"  # duty = calibrated duty per m/s x speed (optionally a PI on measured speed)
    ERPM = "erpm"  # the VESC's speed loop: ERPM = gain x speed + offset


@dataclass(frozen=True, slots=True)
class DriveConfig:
    """What the car is asked to do: the task, not the controller (no preset touches these)."""

    mode: DriveMode = param(DriveMode.WALL_FOLLOW,
                            doc="wall_follow, straight at speed_mps, or controller")
    side: FollowSide = param(FollowSide.LEFT, doc="the wall to follow")
    speed_mps: float = param(1.0, lo=0.0, hi=5.0,
                             doc="cruise speed (the pipeline never backs up on its own)")
    desired_distance_m: float = param(0.5, lo=0.1, hi=3.0,
                                      doc="distance from the lidar to the wall to hold")
    # mode = "controller" (racecar.control.controller): whose wish, how long it may take.
    controller: str = param("", doc="controller: 'pkg.module:Name', 'path/file.py:Name' or "
                                    "an entry point of racecar.controllers")
    controller_budget_ms: float = param(5.0, lo=0.1, hi=1000.0,
                                        doc="controller: longest step; over it the car stops")
    controller_options: Options = param(Options(), doc="controller: its own table, passed "
                                                       "through unchecked")


@dataclass(frozen=True, slots=True)
class WallFollowConfig:
    """Scan slicing and the wall fit (report section 2.1.1-2.1.2)."""

    corner_factor: float = param(4.0, lo=0.5, hi=10.0,
                                 doc="corner when the front median < factor x desired distance")
    corner_cone_deg: float = param(15.0, lo=1.0, hi=180.0,
                                   doc="half-angle about the heading of the ranges whose median "
                                       "tests for a corner, within the front third; 180 = all")
    corner_gap_m: float = param(1.0, lo=0.0, hi=10.0,
                                doc="a corner only where the outline from beside the car to "
                                    "that cone has no wider gap; 0 = not checked")
    keep_fraction: float = param(0.8, lo=0.05, hi=1.0,
                                 doc="proportion of the chosen points kept, closest first")
    fit: FitMethod = param(FitMethod.TLS, doc="ols (the seed's y-on-x) or tls (orientation-free)")
    lookahead_m: float = param(0.9, lo=0.0, hi=5.0,
                               doc="steer on the wall distance this far ahead; 0 = at the lidar")
    limit_turns: bool = param(True, doc="cap steering so the inner side clears points beside it")
    turn_clearance_m: float = param(0.02, lo=0.0, hi=1.0,
                                    doc="turn limit: clearance beyond the gate's side cushion")
    lost_wall_m: float = param(3.0, lo=0.0, hi=100.0,
                               doc="no wall fit: hold the heading this far looking for the "
                                   "wall again, then stop (no_wall); 0 = stop at once")
    lost_wall_speed_mps: float = param(0.5, lo=0.0, hi=5.0,
                                       doc="speed while looking for a lost wall "
                                           "(never above drive.speed_mps)")


@dataclass(frozen=True, slots=True)
class PidConfig:
    """The PID from wall distance error to steering (report section 2.1.3) and its repairs."""

    kp: float = param(1.5, lo=0.0, hi=20.0, doc="rad of steering per m of error")
    ki: float = param(0.1, lo=0.0, hi=20.0, doc="rad per m s of integrated error")
    kd: float = param(0.03, lo=0.0, hi=5.0, doc="rad per m/s of error rate")
    dt_from_scan: bool = param(True, doc="dt from scan timestamps; false = assumed_dt_s always")
    assumed_dt_s: float = param(0.025, lo=0.001, hi=1.0,
                                doc="the step the seed assumes: one scan at 40 Hz")
    max_dt_s: float = param(0.2, lo=0.001, hi=5.0,
                            doc="a longer gap between scans: no integration, derivative restarts")
    clamp_integral: bool = param(True, doc="clamp the integral to +-integral_limit_m_s")
    integral_limit_m_s: float = param(0.5, lo=0.0, hi=100.0, doc="integral clamp, m s")
    reset_on_mode_change: bool = param(True, doc="reset after a gate hold or a lost wall")
    derivative_on_measurement: bool = param(True,
                                            doc="differentiate the distance, not the error")
    derivative_filter_s: float = param(0.05, lo=0.0, hi=5.0,
                                       doc="time constant of the derivative filter; 0 = none")
    limit_output: bool = param(True, doc="clip the output to the achievable steering range")


@dataclass(frozen=True, slots=True)
class SpeedConfig:
    """Speed adaptation of the wall follower: never above drive.speed_mps."""

    adaptive: bool = param(True, doc="slow for turns and obstacles ahead; false = constant")
    min_speed_mps: float = param(0.3, lo=0.0, hi=5.0,
                                 doc="adaptation never goes below this (VESC min ERPM ~0.2 m/s)")
    max_lateral_accel_mps2: float = param(3.0, lo=0.1, hi=20.0,
                                          doc="v <= sqrt(a x turn radius); half of 6 m/s^2 grip")
    approach_decel_mps2: float = param(3.0, lo=0.1, hi=20.0,
                                       doc="v <= sqrt(2 a (free distance ahead - standoff))")
    approach_standoff_m: float = param(0.5, lo=0.0, hi=5.0,
                                       doc="free distance ahead of the bumper kept at the end")
    followed_wall_band_m: float = param(
        0.05, lo=0.0, hi=1.0,
        doc="state law: points within this of the fitted wall (or beyond it) are the followed "
            "wall, no obstacle while the law can still land on the line before it")


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """The gate (report section 2.2) and its repairs."""

    method: SafetyMethod = param(SafetyMethod.FOOTPRINT, doc="cones or footprint")
    stopping_model: StoppingModel = param(StoppingModel.PHYSICAL, doc="seed or physical")
    speed_source: SpeedSource = param(SpeedSource.REACHABLE,
                                      doc="command, max_measured or reachable")
    front_cone_deg: float = param(30.0, lo=1.0, hi=180.0, doc="full width of the front cone")
    side_cone_inner_deg: float = param(20.0, lo=0.0, hi=180.0,
                                       doc="side cones start this far from straight ahead")
    side_cone_outer_deg: float = param(40.0, lo=0.0, hi=180.0, doc="and end this far")
    cone_lowest_fraction: float = param(0.25, lo=0.01, hi=1.0,
                                        doc="per cone, the median of this lowest fraction")
    front_min_distance_m: float = param(0.25, lo=0.0, hi=5.0,
                                        doc="front: stop when nearest - stopping <= this")
    side_min_distance_m: float = param(0.18, lo=0.0, hi=5.0,
                                       doc="sides: stop when nearest - stopping <= this")
    side_stop_front_below_m: float = param(0.8, lo=0.0, hi=10.0,
                                           doc="a side stop only while the front is nearer")
    seed_stop_time_s: float = param(0.33, lo=0.0, hi=5.0,
                                    doc="seed model: stopping distance = this x v ...")
    seed_stop_speed_mps: float = param(1.5, lo=0.0, hi=10.0, doc="... up to this speed ...")
    seed_stop_flat_m: float = param(0.85, lo=0.0, hi=10.0, doc="... and this above it")
    scan_period_s: float = param(0.025, lo=0.0, hi=1.0,
                                 doc="physical model: worst wait for the scan that sees it")
    processing_delay_s: float = param(0.005, lo=0.0, hi=1.0, doc="scan to command")
    actuation_delay_s: float = param(0.03, lo=0.0, hi=1.0, doc="command to braking torque")
    brake_decel_mps2: float = param(5.0, lo=0.5, hi=20.0,
                                    doc="braking deceleration: 6 m/s^2 grip with a 1.2 margin")
    max_accel_mps2: float = param(4.0, lo=0.1, hi=50.0,
                                  doc="reachable: the most the motor speeds the car up")
    footprint_margin_m: float = param(0.09, lo=0.0, hi=1.0,
                                      doc="cushion at the car's sides and rear")
    footprint_front_margin_m: float = param(0.09, lo=0.0, hi=1.0,
                                            doc="cushion ahead of the bumper")
    side_margin_gap_fraction: float = param(0.4, lo=0.0, hi=1.0,
                                            doc="side cushion <= this x (desired distance - "
                                                "half width): never wider than the task allows")
    latch: bool = param(True, doc="a stop holds until the path has been clear release_clear_s")
    release_clear_s: float = param(0.3, lo=0.0, hi=10.0, doc="clear time needed to release")
    release_margin_m: float = param(0.1, lo=0.0, hi=2.0,
                                    doc="hysteresis: release needs this much extra clearance")
    min_valid_fraction: float = param(0.25, lo=0.0, hi=1.0,
                                      doc="fewer beams that are not errors where the gate "
                                          "looks: stop")
    no_echo: NoEcho = param(NoEcho.DETECTION_RANGE,
                            doc="a beam with no echo: detection_range (free to the scan's "
                                "detection range, speed capped to stop inside it) or "
                                "infinity (the seed's: clear however far)")
    straight_escape: bool = param(True, doc="footprint: the braking may run straight ahead after "
                                            "the reaction on the commanded arc; a stop steers so")
    steering_rate_radps: float = param(3.2, lo=0.1, hi=50.0,
                                       doc="straight escape: the servo's slew rate, rad/s")
    cushion_no_closer: bool = param(True, doc="footprint: with something already inside the "
                                              "cushions, they are relaxed: move no closer")
    cushion_tolerance_m: float = param(0.005, lo=0.0, hi=0.1,
                                       doc="no closer: the relaxed cushions end this far short "
                                           "of what is inside them")
    rest_noise_m: float = param(0.03, lo=0.0, hi=0.1,
                                doc="no closer, starting from rest (not held): at the sides "
                                    "each point counts this much nearer (the range noise)")
    confirm_lone_point: bool = param(True, doc="footprint, moving: a point beside the car in "
                                               "the cushions that neither neighbouring "
                                               "beam's point joins stops it only if a next "
                                               "scan sees something in the way too")


@dataclass(frozen=True, slots=True)
class CarConfig:
    """The car's geometry, measured from the lidar (x forward, y left)."""

    front_m: float = param(0.21, lo=0.0, hi=2.0, doc="front bumper ahead of the lidar (report)")
    rear_m: float = param(0.34, lo=0.0, hi=2.0, doc="rear bumper behind the lidar (estimate)")
    half_width_m: float = param(0.14, lo=0.01, hi=1.0,
                                doc="outside of a front tyre from the centre line (report)")
    wheelbase_m: float = param(0.325, lo=0.05, hi=2.0, doc="front to rear axle")
    rear_axle_m: float = param(0.27, lo=0.0, hi=2.0,
                               doc="rear axle behind the lidar (estimate: measure the car)")
    max_steering_deg: float = param(19.5, lo=1.0, hi=45.0,
                                    doc="steering limit either way (0.34 rad, F1TENTH)")


@dataclass(frozen=True, slots=True)
class ActuationConfig:
    """DriveCommand to VESC units (protocols section 2.7-2.8); gains and limits of this car."""

    mode: ActuationMode = param(ActuationMode.DUTY, doc="duty (the design card's) or erpm")
    duty_per_mps: float = param(0.06, lo=0.0, hi=1.0,
                                doc="calibrated duty for 1 m/s (3500 kV, 2 pole pairs, 11.1 V)")
    max_duty: float = param(0.3, lo=0.0, hi=0.95, doc="duty limit either way")
    speed_pi: bool = param(False, doc="duty mode: PI on the measured speed around the feed-forward")
    speed_kp: float = param(0.02, lo=0.0, hi=1.0, doc="duty per m/s of speed error")
    speed_ki: float = param(0.05, lo=0.0, hi=10.0, doc="duty per m of integrated speed error")
    speed_integral_limit_m: float = param(1.0, lo=0.0, hi=100.0, doc="PI integral clamp, m")
    speed_to_erpm_gain: float = param(4614.0, lo=-1e6, hi=1e6, doc="ERPM per m/s")
    speed_to_erpm_offset: float = param(0.0, lo=-1e5, hi=1e5, doc="ERPM at 0 m/s")
    max_erpm: float = param(23250.0, lo=0.0, hi=1e6, doc="ERPM limit either way")
    steering_to_servo_gain: float = param(-1.2135, lo=-100.0, hi=100.0, doc="servo per rad")
    steering_to_servo_offset: float = param(0.5304, lo=0.0, hi=1.0, doc="servo at 0 rad")
    servo_min: float = param(0.15, lo=0.0, hi=1.0, doc="lowest servo position")
    servo_max: float = param(0.85, lo=0.0, hi=1.0, doc="highest servo position")
    brake_current_a: float = param(30.0, lo=0.0, hi=200.0,
                                   doc="brake current for stops: ~6 m/s^2 on a 3.5 kg car")


@dataclass(frozen=True, slots=True)
class DaemonConfig:
    """`racecar run`: when the inputs are healthy enough to drive, and how the VESC is fed."""

    stale_scan_periods: float = param(3.0, lo=1.0, hi=40.0,
                                      doc="brake after this many scan periods without a healthy scan")
    min_valid_fraction: float = param(0.2, lo=0.0, hi=1.0,
                                      doc="a scan with fewer beams measured (a range or no "
                                          "echo; not an error, not too near) is unhealthy")
    healthy_scans_to_arm: int = param(10, lo=1, hi=1000,
                                      doc="healthy scans in a row before driving (start, recovery)")
    keepalive_after_s: float = param(0.04, lo=0.005, hi=0.045,
                                     doc="repeat or brake when nothing was written for this long")
    stale_telemetry_speed_mps: float = param(1.0, lo=0.0, hi=10.0,
                                             doc="speed cap while the VESC's telemetry is stale")
    status_period_s: float = param(1.0, lo=0.1, hi=3600.0, doc="period of the status log line")


# Linux input event codes (linux/input-event-codes.h): the joystick's defaults.
BTN_TL, BTN_TR = 0x136, 0x137  # left and right shoulder buttons (LB, RB)
ABS_Y, ABS_RX = 0x01, 0x03  # left stick vertical, right stick horizontal
JOYSTICK_MAX_TIMEOUT_S = 0.25  # the bound: a silent joystick releases the dead-man by then


@dataclass(frozen=True, slots=True)
class JoystickConfig:
    """`[joystick]`: the dead-man switch and teleop (off: autonomy needs no joystick)."""

    enabled: bool = param(False, doc="autonomy only while the dead-man is held; teleop allowed")
    device: str = param("/dev/input/by-id/usb-Logitech_Gamepad_F710-event-joystick",
                        doc="the joystick's evdev device (a /dev/input/event* path)")
    deadman_button: int = param(BTN_TR, lo=0, hi=0x2FF,
                                doc="key code held for autonomy (311 = BTN_TR, right shoulder)")
    teleop_button: int = param(BTN_TL, lo=0, hi=0x2FF,
                               doc="key code held to drive by hand (310 = BTN_TL, left shoulder)")
    speed_axis: int = param(ABS_Y, lo=0, hi=0x3F, doc="axis code for speed (1 = ABS_Y, left stick)")
    steering_axis: int = param(ABS_RX, lo=0, hi=0x3F,
                               doc="axis code for steering (3 = ABS_RX, right stick)")
    speed_scale_mps: float = param(-1.0, lo=-5.0, hi=5.0,
                                   doc="teleop m/s at full deflection; negative: stick up is -1")
    steering_scale_deg: float = param(-19.5, lo=-45.0, hi=45.0,
                                      doc="teleop steering at full deflection; negative: right is +1")
    deadzone: float = param(0.05, lo=0.0, hi=0.5, doc="axis deflection read as zero (fraction)")
    timeout_s: float = param(JOYSTICK_MAX_TIMEOUT_S, lo=0.02, hi=JOYSTICK_MAX_TIMEOUT_S,
                             doc="no event and no state poll for this long: dead-man released")
    reopen_backoff_s: float = param(0.5, lo=0.05, hi=10.0,
                                    doc="wait between attempts to reopen a lost joystick")

    def __post_init__(self) -> None:
        if self.deadman_button == self.teleop_button:
            raise ConfigError("joystick.teleop_button: must differ from joystick.deadman_button")
        if self.speed_axis == self.steering_axis:
            raise ConfigError("joystick.steering_axis: must differ from joystick.speed_axis")


@dataclass(frozen=True, slots=True)
class LogConfig:
    """`[log]`: recording runs as MCAP files (`racecar report` reads them)."""

    enabled: bool = param(False, doc="record runs as MCAP files in `folder`")
    folder: str = param("/var/lib/racecar/runs",
                        doc="where run files go (created if missing); relative to the cwd")
    file_size_limit_mb: float = param(200.0, lo=0.1, hi=100_000.0,
                                      doc="start a new file when one reaches this size, MB")
    disk_budget_mb: float = param(2000.0, lo=1.0, hi=10_000_000.0,
                                  doc="delete the oldest run files to keep the folder under this, MB")
    queue_size: int = param(4096, lo=16, hi=1_000_000,
                            doc="messages waiting for the writer; beyond this they are dropped")
    flush_period_s: float = param(1.0, lo=0.05, hi=60.0,
                                  doc="close a chunk and fsync at least this often (power-loss window)")

    def __post_init__(self) -> None:
        if self.disk_budget_mb < self.file_size_limit_mb:
            raise ConfigError("log.disk_budget_mb: must be at least log.file_size_limit_mb")


@dataclass(frozen=True, slots=True)
class LiveViewConfig:
    """`[live_view]`: stream scans, the wall fit, commands and the gate to Foxglove (`live` extra)."""

    enabled: bool = param(False, doc="serve a Foxglove WebSocket while the car drives")
    host: str = param("127.0.0.1", doc="address to listen on; 127.0.0.1 keeps it on the car")
    port: int = param(8765, lo=1, hi=65535, doc="TCP port of the Foxglove WebSocket server")
    scan_rate_hz: float = param(10.0, lo=0.1, hi=40.0,
                                doc="scans streamed per second at most (the rest are skipped)")


class SteeringLaw(str, enum.Enum):
    PID = "pid"  # the PID on the distance error ([pid]), the seed's
    STATE = "state"  # the wall's distance and angle, poles placed (racecar.control.steering_law)


@dataclass(frozen=True, slots=True)
class SteeringConfig:
    """`[steering]`: which law turns the fitted wall into steering, and the designed one's numbers."""

    law: SteeringLaw = param(SteeringLaw.STATE, doc="pid ([pid]) or state (racecar.control.steering_law)")
    max_rate_per_s: float = param(3.0, lo=0.1, hi=20.0,
                                  doc="state: the distance error's decay rate at speed, 1/s")
    min_lookahead_m: float = param(0.3, lo=0.05, hi=5.0,
                                   doc="state: the error decays at speed / lookahead, this at least")
    heading_rate_ratio: float = param(2.0, lo=0.5, hi=10.0,
                                      doc="state: heading loop's rate over the distance loop's")
    approach_max_deg: float = param(55.0, lo=1.0, hi=89.0,
                                    doc="state: the steepest heading at the wall it asks for")
    turn_out_fraction: float = param(0.9, lo=0.05, hi=1.0,
                                     doc="state: fraction of the tightest turn the approach plans")
    trim_ki: float = param(0.1, lo=0.0, hi=20.0, doc="state: rad per m s of trim integral")
    trim_band_m: float = param(0.02, lo=0.0, hi=1.0,
                               doc="state: the trim integrates only this near the line")
    trim_band_deg: float = param(2.0, lo=0.0, hi=90.0,
                                 doc="state: ... and only this near parallel to the wall")
    trim_leak_s: float = param(10.0, lo=0.1, hi=1000.0,
                               doc="state: time constant of the trim integral's leak")
    trim_limit_m_s: float = param(0.5, lo=0.0, hi=100.0, doc="state: trim integral clamp, m s")
    delay_s: float = param(0.05, lo=0.0, hi=0.5,
                           doc="state: scan to wheels; the law steers the state predicted then")
    second_wall_fraction: float = param(0.8, lo=0.0, hi=1.0,
                                        doc="state: a corner's wall ahead nearer than this x the "
                                            "line's reach is a second wall: steer on ahead_m")


@dataclass(frozen=True, slots=True)
class WindowConfig:
    """`[window]`: the follower's wish turned into an arc the car can drive (racecar.control.window)."""

    enabled: bool = param(True, doc="shape the wish; false: the follower's wish goes to the gate as is")
    arcs: int = param(21, lo=3, hi=101,
                      doc="candidate arcs across the steering range, tried when the wish is blocked")
    horizon_s: float = param(0.3, lo=0.0, hi=3.0,
                             doc="an arc must be clear for the stopping distance plus this long "
                                 "at the speed, plus margin_m")
    margin_m: float = param(0.15, lo=0.0, hi=2.0, doc="... plus this, beyond the gate's cushions")
    look_s: float = param(1.0, lo=0.0, hi=5.0,
                          doc="an arc blocked within this many seconds of travel (or its "
                              "horizon, if longer) leads into something: the window looks for "
                              "a way round")
    keep_speed_fraction: float = param(
        0.7, lo=0.0, hi=1.0,
        doc="the arc nearest the wish among those that keep at least this fraction of the "
            "fastest arc's speed")


@dataclass(frozen=True, slots=True)
class RecoveryConfig:
    """`[recovery]`: what the car does after a stop that does not go away (racecar.control.recovery)."""

    enabled: bool = param(True, doc="recover from a lasting stop; false: wait for the way to clear")
    wait_s: float = param(1.0, lo=0.1, hi=60.0,
                          doc="stopped this long with the wish still blocked: recover")
    creep_speed_mps: float = param(0.3, lo=0.05, hi=1.0,
                                   doc="first, the nearest arc forward clear at this speed")
    creep_distance_m: float = param(0.5, lo=0.05, hi=5.0,
                                    doc="... driven this far before the follower drives again")
    reverse_speed_mps: float = param(0.4, lo=0.05, hi=1.5,
                                     doc="else back out along the path just driven at this speed")
    reverse_distance_m: float = param(0.8, lo=0.05, hi=5.0,
                                      doc="... this far at most (never farther than driven)")
    attempts: int = param(4, lo=1, hi=100,
                          doc="recoveries without progress before a stop with reason stuck")
    turn_legs: int = param(16, lo=1, hi=200,
                           doc="a recovery's turn backs up at most this many times before it "
                               "counts as failed (the next one turns the other way)")
    progress_m: float = param(2.0, lo=0.1, hi=100.0,
                              doc="driven this far forward since the last recovery: progress, "
                                  "the attempts count from 0 again")
    memory_m: float = param(4.0, lo=0.0, hi=20.0,
                            doc="what the scans saw along the last this many metres driven, "
                                "kept for what is behind the car when it backs up")


@dataclass(frozen=True, slots=True)
class CalibrateConfig:
    """`[calibrate]`: how long `racecar calibrate` holds each part of its runs (racecar.calibrate.procedure)."""

    segment_s: float = param(0.5, lo=0.1, hi=5.0, doc="each small steering segment, s")
    lock_min_s: float = param(0.45, lo=0.2, hi=5.0, doc="each servo end (lock), at least, s")
    lock_extra_s: float = param(0.25, lo=0.0, hi=5.0,
                                doc="a lock goes on this much longer while it turns the car "
                                    "back toward its start heading, s")
    window_s: float = param(0.5, lo=0.1, hi=5.0, doc="a straight run's steady window, s")
    rest_s: float = param(0.25, lo=0.05, hi=5.0, doc="at rest this long between runs, s")


@dataclass(frozen=True, slots=True)
class Config:
    """The whole config file."""

    preset: Preset = param(Preset.BEST, doc="seed (the lab report's controller), best (ours) or "
                                            "custom (the file's own values)")
    lidar: LidarConfig = field(default_factory=LidarConfig)
    vesc: VescConfig = field(default_factory=VescConfig)
    drive: DriveConfig = field(default_factory=DriveConfig)
    wall_follow: WallFollowConfig = field(default_factory=WallFollowConfig)
    pid: PidConfig = field(default_factory=PidConfig)
    speed: SpeedConfig = field(default_factory=SpeedConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    car: CarConfig = field(default_factory=CarConfig)
    actuation: ActuationConfig = field(default_factory=ActuationConfig)
    daemon: DaemonConfig = field(default_factory=DaemonConfig)
    joystick: JoystickConfig = field(default_factory=JoystickConfig)
    log: LogConfig = field(default_factory=LogConfig)
    live_view: LiveViewConfig = field(default_factory=LiveViewConfig)
    steering: SteeringConfig = field(default_factory=SteeringConfig)
    calibrate: CalibrateConfig = field(default_factory=CalibrateConfig)
    window: WindowConfig = field(default_factory=WindowConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
