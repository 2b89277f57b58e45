"""Hardware in the loop: the real daemon drives the simulated car through emulated devices.

`racecar sim --hil SCENARIO.toml` starts `racecar run` as a subprocess against an emulated
Hokuyo and an emulated VESC on pseudo-terminals, exactly as it runs on the car, and closes the
loop through the simulator in this process's event loop, in real time:

- Time. The world and the vehicle advance on the event loop's clock (`loop.time()`, the
  monotonic clock the emulated VESC also stamps commands with). Simulated time 0 is the scan
  on which the daemon armed (its `armed` log line: the first scan whose command drives); until
  then the car stands at its start pose under the brake, as on a start line, so the daemon's
  start-up and its arming run do not count. The run ends `duration_s` later, or at a collision.
- Sensor. The emulated Hokuyo streams at its model's rate on its own absolute schedule; for
  each scan its range source brings the simulation up to that instant and ray-casts the world
  from the car's pose with `SimLidar` (the same noise, dropouts and beam classes as lock-step
  mode). The emulator rounds to millimetres and sends each beam without a range as the
  model's own code for no echo, too near or error, so the daemon decodes them as it would on
  the car.
- Actuation. Every chunk the daemon writes to the VESC first brings the simulation up to that
  instant and sets the GET_VALUES reply from the true speed (the same telemetry as lock-step);
  the motor and servo commands it carried are then turned back into a `DriveCommand` with the
  true car's gains (`command_from_vesc`; the scenario's `[vehicle]` gains, else the config's)
  and queued on the vehicle at their arrival time, which adds its own actuation delay. So the
  telemetry's ERPM is the true car's, and a wrong gain in the config is a wrong speed here.
  The processing delay is the daemon's real one, so `[sim] processing_delay_s` plays no part
  here.

Scoring and truth are `racecar.sim.runner.Simulation`'s, the same as lock-step mode, and the
result is the same `RunResult`. A trace row is taken at each scan's emission; its command is
the last one the VESC had received by then (the reply to the previous scan).

This module owns the HIL wiring: the daemon's config file and process, the two ports, the
clock mapping. It must not change the daemon, the drivers or the emulators (it uses them as
the bench tests do) and keeps no physics or truth of its own.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import signal
import sys
import tempfile
from collections import deque
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from drivers.emulated.hokuyo import EmulatedHokuyo, source_values
from drivers.emulated.ports import PtyPort, without_gc_pauses
from drivers.emulated.vesc import EmulatedVesc
from drivers.vesc_messages import CommId
from racecar.config import ActuationConfig, ActuationMode, Config, parse_config, to_toml
from racecar.control.command import DriveCommand
from racecar.errors import ConfigError
from racecar.sim.runner import RunResult, Simulation
from racecar.sim.scenario import Scenario, merge_tables

_LOGGER = logging.getLogger(__name__)

# The daemon's log lines when its supervisor arms and when it holds the car
# (`racecar.car.daemon.Daemon._log_state`, in the format `racecar.cli` uses when stderr is not a
# terminal).
ARMED_LINE = "INFO racecar: armed"
HELD_PREFIX = "WARNING racecar: held:"
# Start-up is a Python process importing numpy (until its first line, `STARTED_PREFIX`), then
# two device handshakes and the arming run of scans; on a loaded machine each can take several
# seconds. Timed apart, so that a slow interpreter start never counts against arming.
STARTED_PREFIX = "INFO racecar: started:"
LAUNCH_TIMEOUT_S = 20.0
STARTUP_TIMEOUT_S = 20.0  # from the daemon's started line to armed
STOP_TIMEOUT_S = 5.0  # SIGTERM to exit; the daemon brakes and closes its ports at once
LOG_TAIL_LINES = 40  # of the daemon's log, in an error message
# The repository root (parent of the `racecar` package): the daemon must run this same tree.
_SOURCE_ROOT = Path(__file__).resolve().parents[2]


class HilError(RuntimeError):
    """The daemon did not do its part: it exited, never armed, or sent a motor command the
    simulated motor does not model. Carries its log's tail."""


def command_from_vesc(motor: CommId, value: float, servo: float,
                      cfg: ActuationConfig) -> DriveCommand:
    """The speed and steering a motor command (its kind and argument) and a servo position
    stand for: the inverse of `racecar.control.actuation` (a duty is read as the calibrated speed it
    drives, PI trim included).

    The command is known by its COMM id only: the VESC's command classes belong to the one
    module that writes them (`racecar.car.motor`), and this module only reads the emulator's records.
    """
    steering = (servo - cfg.steering_to_servo_offset) / cfg.steering_to_servo_gain
    if motor is CommId.SET_CURRENT_BRAKE:
        return DriveCommand(0.0, steering, brake=True)
    if motor is CommId.SET_DUTY:
        return DriveCommand(value / cfg.duty_per_mps, steering)
    if motor is CommId.SET_RPM:
        return DriveCommand((value - cfg.speed_to_erpm_offset) / cfg.speed_to_erpm_gain, steering)
    raise HilError(f"the daemon sent {motor.name}, which the simulated motor does not model")


class _VescTap(asyncio.Protocol):
    """Between the pty and the emulated VESC: `hil` sees every chunk before and after it."""

    def __init__(self, vesc: EmulatedVesc, hil: Hil) -> None:
        self._vesc = vesc
        self._hil = hil

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._vesc.connection_made(transport)

    def connection_lost(self, exc: Exception | None) -> None:
        self._vesc.connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        self._hil.before_vesc_data()
        self._vesc.data_received(data)
        self._hil.after_vesc_data()


class Hil(Simulation):
    """One scenario driven by the real daemon; `await run()` carries it out once.

    Args:
        scenario: the run.
        config: the run's validated config (the scenario's sections over the base).
        table: the same config as a TOML table, which the daemon is given (with its ports).
    """

    def __init__(self, scenario: Scenario, config: Config, table: Mapping[str, Any],
                 command: Sequence[str] = ("run",)) -> None:
        super().__init__(scenario, config)
        # The racecar subcommand in the loop (its --config is added); any other than `run`
        # (`racecar calibrate`) ends by itself, which ends the run, and `exit_code` says how.
        self._command = tuple(command)
        self.exit_code: int | None = None
        act = self.true_actuation
        gain = act.duty_per_mps if act.mode is ActuationMode.DUTY else act.speed_to_erpm_gain
        if gain == 0.0 or act.steering_to_servo_gain == 0.0:
            raise ConfigError("actuation: a zero gain cannot be turned back into speed or "
                              "steering, which HIL mode needs")
        self._table = table
        self.vesc = EmulatedVesc()
        self.log: deque[str] = deque(maxlen=LOG_TAIL_LINES)
        self.holds = 0  # times the daemon's supervisor held the car after arming
        # The longest time between two scans after arming: one scan period when this machine
        # keeps real time, more when it stalls (the car then drove blind for that long).
        self.longest_scan_gap_s = 0.0
        # The longest time from a scan leaving the lidar to the next command reaching the VESC
        # (the daemon's reaction, its own stalls included), after arming.
        self.longest_response_s = 0.0
        self._unanswered_scan_s: float | None = None  # loop time of a scan with no command yet
        # Rotations the emulated lidar was too late to send after arming: each is a trace row
        # (and a scan for the daemon) that lock-step mode has and this run does not.
        self.skipped_rotations = 0
        self._hokuyo: EmulatedHokuyo | None = None
        self._skipped_before_t0 = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._t0: float | None = None  # loop time of the scan the daemon armed on
        self._last_scan_s: float | None = None  # loop time of the latest scan sent
        self._received: list[tuple[float, DriveCommand]] = []  # not yet given to the vehicle
        # Every command the VESC received, with its arrival (loop time): the car's true
        # reaction is the vehicle's delay after these, whatever this machine made them wait.
        self.arrivals: list[tuple[float, DriveCommand]] = []
        self._seen: tuple[object, object] = (None, None)  # the VESC's last motor and servo
        self._last_cmd = DriveCommand(0.0, 0.0)  # the newest command the vehicle was given
        self._done: asyncio.Future[None] | None = None
        self._startup: asyncio.TimerHandle | None = None  # the start-up deadline in force

    async def run(self) -> RunResult:
        loop = self._loop = asyncio.get_running_loop()
        started = loop.time()
        self._done = loop.create_future()
        self.start()
        if self.collided:  # placed inside something: nothing to run, as in lock-step
            return self.result(0.0)
        self._set_telemetry(0.0)
        hokuyo = self._hokuyo = EmulatedHokuyo(self.scenario.lidar, source=self._ranges)
        # The emulators stand in for hardware, which never pauses for a garbage collection.
        with without_gc_pauses(), tempfile.TemporaryDirectory(prefix="racecar-hil-") as tmp:
            lidar = PtyPort(hokuyo, link_dir=tmp, name="hokuyo")
            vesc = PtyPort(_VescTap(self.vesc, self), link_dir=tmp, name="vesc")
            config_path = Path(tmp) / "config.toml"
            config_path.write_text(to_toml(merge_tables(self._table, {
                "lidar": {"port": lidar.plug()}, "vesc": {"port": vesc.plug()}})))
            # The emulated car's own lock (drivers.port_lock): not the real car's, which a
            # daemon on this machine may be holding.
            env = dict(os.environ, RACECAR_LOCK_DIR=tmp, PYTHONPATH=os.pathsep.join(
                filter(None, (str(_SOURCE_ROOT), os.environ.get("PYTHONPATH")))))
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "racecar", *self._command, "--config", str(config_path),
                stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE,
                stderr=asyncio.subprocess.STDOUT, env=env)
            reader = loop.create_task(self._read_log(proc))
            self._startup = loop.call_at(started + LAUNCH_TIMEOUT_S, self._startup_timed_out,
                                         f"the daemon did not start within {LAUNCH_TIMEOUT_S:g} s")
            try:
                await self._done
                wall_s = loop.time() - started
                self.skipped_rotations = (hokuyo.counters.skipped_rotations
                                          - self._skipped_before_t0)
            finally:
                if self._startup is not None:
                    self._startup.cancel()
                await self._stop(proc)
                await reader
                lidar.close()
                vesc.close()
        self.exit_code = proc.returncode
        if proc.returncode != 0 and not self._ends_itself:
            raise self._error(f"the daemon exited with {proc.returncode} after SIGTERM")
        period = self.lidar.params.scan_period_s
        if self.longest_scan_gap_s > 2 * period:
            _LOGGER.warning("this machine did not keep real time: two scans were %.0f ms apart "
                            "(the period is %.0f ms)", self.longest_scan_gap_s * 1e3, period * 1e3)
        if self.holds:
            # Usually scans that came late because this machine did not keep real time; the
            # run then differs from lock-step mode by those brakings.
            _LOGGER.warning("the daemon held the car %d time(s) during the run; its log ends:\n%s",
                            self.holds, "\n".join(self.log))
        return self.result(wall_s)

    # --- the clock ---------------------------------------------------------------------------

    def _sync(self, now: float) -> None:
        """Bring the vehicle and the world up to loop time `now` (simulated time, once armed);
        the run ends here at a collision or when its duration is up.

        The commands received so far go to the vehicle first, at their arrival times: they
        arrived before `now`, so none can take effect before the vehicle's own time.
        """
        if self._t0 is None or self._finished():
            return
        for arrived, cmd in self._received:
            if arrived >= self._t0:  # before it: the hold brakes of start-up
                self.vehicle.command(cmd, arrived - self._t0)
                self._last_cmd = cmd
        self._received.clear()
        sim_now = now - self._t0
        self.advance(min(sim_now, self.scenario.duration_s))
        if self.collided or sim_now >= self.scenario.duration_s:
            self._finish()

    def _begin(self) -> None:
        """The daemon armed on the latest scan sent: that scan's instant is time 0."""
        assert self._loop is not None and self._last_scan_s is not None
        self._t0 = self._last_scan_s
        assert self._hokuyo is not None
        self._skipped_before_t0 = self._hokuyo.counters.skipped_rotations
        self.record(0.0, self._last_cmd)
        # Scans and VESC traffic move the clock on; this timer ends the run on time if they stop.
        end = self._t0 + self.scenario.duration_s
        self._loop.call_at(end, self._sync, end)

    def _finished(self) -> bool:
        return self._done is None or self._done.done()

    def _finish(self) -> None:
        if not self._finished():
            assert self._done is not None
            self._done.set_result(None)

    def _fail(self, error: HilError) -> None:
        if not self._finished():
            assert self._done is not None
            self._done.set_exception(error)

    def _startup_timed_out(self, what: str) -> None:
        if self._t0 is None:
            self._fail(self._error(what))

    # --- the devices' side -------------------------------------------------------------------

    def _ranges(self, _sensor_time_s: float) -> np.ndarray:
        """The emulated Hokuyo's source: the world seen from the car's pose at this instant."""
        assert self._loop is not None
        now = self._loop.time()
        if self._t0 is not None and not self._finished():
            assert self._last_scan_s is not None
            self.longest_scan_gap_s = max(self.longest_scan_gap_s, now - self._last_scan_s)
        self._last_scan_s = now
        if self._unanswered_scan_s is None:
            self._unanswered_scan_s = now
        self._sync(now)
        if self._t0 is not None and not self._finished():
            self.record(now - self._t0, self._last_cmd)
        scan = self.lidar.scan(self.pose, self.world, now)
        return source_values(scan.ranges_m, scan.beams)

    def before_vesc_data(self) -> None:
        """Before the VESC reads a chunk: the simulation up to now, telemetry its true speed."""
        assert self._loop is not None
        now = self._loop.time()
        self._sync(now)
        self._set_telemetry(now)

    def after_vesc_data(self) -> None:
        """After it: a new motor command or servo position becomes the vehicle's command."""
        motor, servo = self.vesc.last_motor_command, self.vesc.last_servo
        if motor is None or (motor, servo) == self._seen:
            return
        self._seen = (motor, servo)
        v, act = self.vesc, self.true_actuation  # the true car decodes what the VESC got
        comm = motor[1].COMM
        # The argument of the newest motor command is its kind's newest record.
        record = {CommId.SET_DUTY: v.last_duty, CommId.SET_RPM: v.last_rpm,
                  CommId.SET_CURRENT_BRAKE: v.last_brake_current}.get(comm)
        # Before the first servo frame the wheels are straight: the servo's offset position.
        position, arrived = ((servo.value, max(motor[0], servo.time_s)) if servo is not None
                             else (act.steering_to_servo_offset, motor[0]))
        try:
            cmd = command_from_vesc(comm, record.value if record else math.nan, position, act)
        except HilError as err:
            self._fail(self._error(str(err)))
            return
        self._received.append((arrived, cmd))
        self.arrivals.append((arrived, cmd))
        if self._unanswered_scan_s is not None and self._t0 is not None:
            self.longest_response_s = max(self.longest_response_s,
                                          arrived - self._unanswered_scan_s)
        self._unanswered_scan_s = None

    def _set_telemetry(self, now: float) -> None:
        t = self.telemetry(self.vehicle.state.speed_mps, now)
        self.vesc.set_values(erpm=t.erpm, duty=t.duty, input_voltage_v=t.input_voltage_v)

    # --- the daemon --------------------------------------------------------------------------

    async def _read_log(self, proc: asyncio.subprocess.Process) -> None:
        assert proc.stdout is not None
        async for raw in proc.stdout:
            line = raw.decode(errors="replace").rstrip()
            self.log.append(line)
            if line.startswith(STARTED_PREFIX) and self._t0 is None:
                assert self._loop is not None and self._startup is not None
                self._startup.cancel()
                self._startup = self._loop.call_later(
                    STARTUP_TIMEOUT_S, self._startup_timed_out,
                    f"the daemon did not arm within {STARTUP_TIMEOUT_S:g} s of starting")
            # "armed, joystick: ..." when a joystick or a director (calibrate) decides.
            elif self._t0 is None and (line == ARMED_LINE or line.startswith(ARMED_LINE + ",")):
                self._begin()
            elif line.startswith(HELD_PREFIX) and self._t0 is not None and not self._finished():
                self.holds += 1
        code = await proc.wait()
        if self._ends_itself:
            self._finish()
        else:
            self._fail(self._error(f"the daemon exited with {code} during the run"))

    @property
    def _ends_itself(self) -> bool:
        return self._command != ("run",)

    async def _stop(self, proc: asyncio.subprocess.Process) -> None:
        if proc.returncode is not None:
            return
        proc.send_signal(signal.SIGTERM)
        try:
            await asyncio.wait_for(proc.wait(), STOP_TIMEOUT_S)
        except TimeoutError:
            proc.kill()
            await proc.wait()

    def _error(self, what: str) -> HilError:
        return HilError(f"{what}; its log ends:\n" + "\n".join(self.log))


async def run_hil(scenario: Scenario, base_config: Mapping[str, Any] | None = None,
                  record_dir: Path | None = None) -> RunResult:
    """Run `scenario` with the daemon in the loop, its sections merged over `base_config`.

    With `record_dir`, the daemon records the run there itself (its `[log]` section), as it
    would on the car: scans, telemetry, commands and verdicts, but no truth.
    """
    table = scenario.table(base_config)
    if record_dir is not None:
        table = merge_tables(table, {"log": {"enabled": True,
                                             "folder": str(Path(record_dir).resolve())}})
    return await Hil(scenario, parse_config(table), table).run()
