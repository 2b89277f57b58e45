"""`racecar run`: the daemon that drives the car. One asyncio process, one path to the motor.

    Hokuyo ─on_scan─▶ newest-wins slot ─▶ Supervisor (may the car move?) ─▶ MotorOutput.drive
                                          joystick (dead-man, teleop) ─┘  (pipeline → gate → VESC)
    VESC ─on_telemetry─▶ latest Telemetry (the gate's measured speed; each scan asks for the
                         next GET_VALUES just before the scan after it)
    tick timer ─▶ keep-alive (repeat a fresh decision, else brake), staleness, status line,
                  WATCHDOG=1; one timer, re-armed by every scan (without a joystick): it
                  wakes when the next of these is due, not on a fixed beat
    scans, telemetry, commands, log lines ─▶ sinks: the run recorder ([log]), the live view

What it owns: the wiring, the signals (SIGTERM/SIGINT stop, SIGHUP reloads the config),
sd_notify, and when the tick brakes or keeps the VESC fed. The tick's deadlines are
`racecar.car.timers`', the journal's lines `racecar.car.journal`'s (one per state change and a
status line a second, never one per scan), the `racecar run` command `racecar.car.cli`'s.
What it must not do: decide how the car moves (the pipeline and its gate do) or write to the
VESC (only `MotorOutput` does).

With `[joystick] enabled`, the car drives itself only while the dead-man is held, and a teleop
command goes through the same pipeline step (and so the same gate) in place of the wall
follower's; a released, lost or silent joystick brakes, checked on every scan and on every
keep-alive. A `Director` (`racecar calibrate`) takes the joystick's place the same way.
The sinks (`racecar.car.sinks`: the recorder, the live view) only take references to immutable
values; their own threads do the work, so they cannot stall the loop.

Every scan is handled in the read callback that completed it, once that read's backlog is
drained (`on_scans_read`), not a turn of the loop later; older scans of the same backlog are
replaced by the newest (counted), so the newest data always wins and latency never builds up.
Whatever goes wrong ends in a brake: a lost or stale lidar, a lost VESC (nothing to brake with
then, but the daemon keeps reopening it), a signal, or an unhandled exception, after which the
process exits 1 so systemd restarts it.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import signal
import time
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import Any, Protocol

from drivers import port_lock
from drivers.hokuyo import Hokuyo, StreamSettings
from drivers.hokuyo import LinkState as LidarState
from drivers.types import Scan, Telemetry
from drivers.vesc_link import LinkState as VescState
from drivers.vesc_link import VescLink
from racecar import __version__
from racecar.car import joystick
from racecar.car.controller_thread import ThreadedRunner
from racecar.car.journal import Journal
from racecar.car.joystick import DeadMan, Decision, JoystickReader, Mode
from racecar.car.lock import device_ports
from racecar.car.motor import MotorOutput
from racecar.car.sdnotify import Notifier
from racecar.car.sinks import Sinks
from racecar.car.supervisor import Health, Supervisor, Verdict
from racecar.car.timers import TickTimer
from racecar.config import Config, load_config
from racecar.control.actuation import measured_speed_mps
from racecar.control.command import DriveCommand
from racecar.control.controller import reload_controller
from racecar.control.pipeline import Pipeline
from racecar.errors import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK, ConfigError

_LOGGER = logging.getLogger("racecar")

# Until the lidar's PP reply says otherwise, assume the slowest supported sensor (URG-04LX).
_UNKNOWN_SCAN_PERIOD_S = 0.1


class Daemon:
    """The running car. `run()` returns the process's exit code."""

    def __init__(self, config: Config, config_path: Path | None,
                 notifier: Notifier | None = None, director: Director | None = None,
                 lock: port_lock.CarLock | None = None) -> None:
        self._config = config
        self._lock = lock  # the car's lock: a reload that moves a port renames it there
        # In place of the joystick: what to drive, decided per scan (`racecar calibrate`).
        self._director = director
        self._directed = Decision(Mode.STOP, reason="starting")
        self._config_path = config_path
        self._notify = notifier or Notifier()
        self._deadman: DeadMan | None = None
        self._hand: Decision | None = None  # what the joystick allowed at the last step
        self._sinks = Sinks()
        self._supervisor = Supervisor(config.daemon, _UNKNOWN_SCAN_PERIOD_S)
        # mode "controller": its steps on a worker thread, abandoned past the budget.
        self._runner = ThreadedRunner()
        self._pipeline = Pipeline(config, self._runner)
        self._telemetry: Telemetry | None = None
        self._pending: Scan | None = None
        self._lidar: Hokuyo | None = None
        self._vesc: VescLink | None = None
        self._motor: MotorOutput | None = None
        self._tasks: dict[str, asyncio.Task[None]] = {}
        self._done: asyncio.Future[int] | None = None
        self._ready_sent = False
        self._journal = Journal()
        # systemd sets the watchdog once, in the environment: read it once, not every tick.
        self._timer = TickTimer(self._tick, self._notify.watchdog_interval_s())

    # --- life cycle ------------------------------------------------------------------------

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        self._done = loop.create_future()
        loop.set_exception_handler(self._on_loop_exception)
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, self._finish, EXIT_OK, f"signal {sig.name}")
        loop.add_signal_handler(signal.SIGHUP, self._reload)
        try:
            self._sinks.start(self._config)
        except ConfigError as err:
            _LOGGER.error("config: %s", err)
            return EXIT_CONFIG
        self._start_vesc()
        self._start_lidar()
        self._start_joystick()
        # Everything built so far lives as long as the process: keep it out of the collector's
        # full passes, which would otherwise walk it and stall the control loop.
        gc.freeze()
        _LOGGER.info("started: lidar %s, vesc %s, preset %s, mode %s; racecar %s",
                     self._config.lidar.port, self._config.vesc.port, self._config.preset.value,
                     self._config.drive.mode.value, __version__)
        self._tick()
        try:
            code = await self._done
        finally:
            await self._shutdown()
        return code

    def _finish(self, code: int, why: str) -> None:
        assert self._done is not None
        if not self._done.done():
            # Done first: the brake below may fail and report to _on_loop_exception, which
            # must not come back in here.
            self._done.set_result(code)
            _LOGGER.log(logging.INFO if code == EXIT_OK else logging.ERROR, "stopping: %s", why)
            self._stop_motor(f"stopping: {why}")

    async def _shutdown(self) -> None:
        self._notify.stopping()
        if self._motor is not None:
            self._motor.centre("shutdown", time.monotonic())
        for task in self._tasks.values():
            task.cancel()
        await asyncio.gather(*self._tasks.values(), return_exceptions=True)
        await self._sinks.close()
        self._notify.close()

    def _on_loop_exception(self, loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        error = context.get("exception")
        if isinstance(error, OSError) and context.get("transport") is not None:
            # A port that failed under a write: the device went away before its hang-up was
            # read. serial_asyncio_fast reports that here (asyncio's own transports do not),
            # then aborts the transport, whose connection_lost tells the driver, which holds
            # the car and reconnects. A device lost is not a crash.
            _LOGGER.warning("port lost during a write: %s", error)
            return
        loop.default_exception_handler(context)
        self._finish(EXIT_FAILURE, f"unhandled error: {context.get('exception') or context['message']}")

    def _spawn(self, name: str, coro: Coroutine[Any, Any, None]) -> None:
        task = asyncio.get_running_loop().create_task(coro, name=name)
        task.add_done_callback(self._task_ended)
        self._tasks[name] = task

    def _task_ended(self, task: asyncio.Task[None]) -> None:
        # The drivers' run() only ever ends by cancellation; anything else is a crash.
        if not task.cancelled() and task.exception() is not None:
            self._finish(EXIT_FAILURE, f"{task.get_name()} failed: {task.exception()!r}")

    def _start_lidar(self) -> None:
        cfg = self._config.lidar
        self._lidar = Hokuyo(cfg.port, on_scan=self._on_scan, on_scans_read=self._process,
                             on_state=self._on_lidar_state,
                             settings=StreamSettings(detection_range_m=cfg.detection_range_m),
                             baudrate=cfg.baudrate, answer_timeout_s=cfg.answer_timeout_s,
                             stall_periods=cfg.stall_timeout_scans,
                             backoff_max_s=cfg.reopen_backoff_max_s,
                             status_poll_s=cfg.status_poll_s)
        self._spawn("lidar", self._lidar.run())

    def _start_vesc(self) -> None:
        cfg = self._config.vesc
        self._vesc = VescLink(cfg.port, on_telemetry=self._on_telemetry,
                              on_state=self._on_vesc_state, poll_rate_hz=cfg.telemetry_rate_hz,
                              telemetry_timeout_s=cfg.telemetry_timeout_s,
                              answer_timeout_s=cfg.answer_timeout_s,
                              backoff_max_s=max(cfg.reopen_backoff_max_s, 0.1),
                              baudrate=cfg.baudrate)
        self._motor = MotorOutput(self._vesc, self._config.actuation, cfg.telemetry_timeout_s,
                                  fresh_for_s=self._supervisor.stale_after_s)
        self._spawn("vesc", self._vesc.run())

    def _start_joystick(self) -> None:
        cfg = self._config.joystick
        if not cfg.enabled:
            self._deadman = None
            return
        self._deadman = DeadMan(cfg)
        # Looked up here, not bound at import, so a test's stand-in device can take its place.
        self._spawn("joystick", JoystickReader(cfg, self._deadman, joystick.open_evdev).run())

    async def _restart_sinks(self) -> None:
        await self._sinks.close()
        try:
            self._sinks.start(self._config)
        except ConfigError as err:
            _LOGGER.error("reload: %s; running without it", err)

    async def _restart(self, name: str, start: Callable[[], None]) -> None:
        task = self._tasks.pop(name)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        start()

    # --- config reload (SIGHUP) ------------------------------------------------------------

    def _reload(self) -> None:
        if self._config_path is None:
            _LOGGER.warning("reload: no config file to reload (running on built-in defaults)")
            return
        self._notify.reloading()
        try:
            new = load_config(self._config_path)
            reload_controller(new.drive.controller)  # an edited controller's code, read again
            pipeline = Pipeline(new, self._runner)
        except ConfigError as err:
            _LOGGER.error("reload rejected, running config kept: %s", err)
            self._notify.reloaded(f"reload rejected: {err}")
            return
        old, self._config = self._config, new
        if self._lock is not None:
            self._lock.set_ports(device_ports(new))
        # Swapped between two scans (this runs in the loop, as scans do), and whole.
        self._supervisor = Supervisor(new.daemon, self._supervisor_period(),
                                      "config reloaded: re-arming on healthy scans")
        self._pipeline = pipeline
        loop = asyncio.get_running_loop()
        if new.vesc != old.vesc or new.actuation != old.actuation:
            loop.create_task(self._restart("vesc", self._start_vesc))
        if new.lidar != old.lidar:
            loop.create_task(self._restart("lidar", self._start_lidar))
        else:
            self._on_lidar_state(self._lidar.state if self._lidar else LidarState.LOST, "reload")
        if new.joystick != old.joystick:
            if "joystick" in self._tasks:
                loop.create_task(self._restart("joystick", self._start_joystick))
            else:
                self._start_joystick()
        if new.log != old.log or new.live_view != old.live_view:
            loop.create_task(self._restart_sinks())
        else:
            for sink in self._sinks.channels:
                sink.config(new, time.monotonic(), "reload")
        if self._vesc is not None and new.vesc == old.vesc:
            self._on_vesc_state(self._vesc.state, "reload")
        _LOGGER.info("config reloaded from %s: preset %s, mode %s, speed %.2f m/s",
                     self._config_path, new.preset.value, new.drive.mode.value,
                     new.drive.speed_mps)
        self._notify.reloaded("config reloaded")

    def _supervisor_period(self) -> float:
        params = self._lidar.params if self._lidar is not None else None
        return params.scan_period_s if params is not None else _UNKNOWN_SCAN_PERIOD_S

    # --- device callbacks ------------------------------------------------------------------

    def _on_lidar_state(self, state: LidarState, reason: str) -> None:
        streaming = state is LidarState.STREAMING
        if streaming:
            self._supervisor.set_scan_period(self._supervisor_period())
            if self._motor is not None:
                self._motor.fresh_for_s = self._supervisor.stale_after_s
        self._supervisor.lidar(streaming, f"{state.value} ({reason})")
        if not streaming:
            self._stop_motor(self._supervisor.reason)
        self._maybe_ready()
        self._log_state()

    def _on_vesc_state(self, state: VescState, reason: str) -> None:
        up = state in (VescState.READY, VescState.STALE)
        self._supervisor.vesc(up, reason)
        self._supervisor.telemetry(state is VescState.READY)
        if not up:  # lost or in fault: brake now, not at the next scan
            self._stop_motor(self._supervisor.reason)
        self._maybe_ready()
        self._log_state()

    def _on_telemetry(self, telemetry: Telemetry) -> None:
        self._telemetry = telemetry
        for sink in self._sinks.channels:
            sink.telemetry(telemetry)

    def _maybe_ready(self) -> None:
        if self._ready_sent or self._lidar is None or self._vesc is None:
            return
        if self._lidar.state is LidarState.STREAMING and self._vesc.state is VescState.READY:
            self._ready_sent = True
            params = self._lidar.params
            self._notify.ready(f"lidar {params.model if params else '?'}, VESC {self._vesc.firmware}")

    # --- the control step ------------------------------------------------------------------

    def _on_scan(self, scan: Scan) -> None:
        for sink in self._sinks.channels:
            sink.scan(scan)
        if self._pending is not None:
            self._journal.window.replaced += 1
        self._pending = scan

    def _process(self) -> None:
        """The newest scan of a read, once the read's backlog is drained (`on_scans_read`)."""
        scan, self._pending = self._pending, None
        # A stop can come between a scan and its step (a signal, a directed run's end): the
        # stop's brake is then the last decision, and a scan queued before it never drives.
        if scan is None or self._motor is None or (self._done is not None and self._done.done()):
            return
        now = time.monotonic()
        was_armed = self._supervisor.health is Health.ARMED
        problem = self._supervisor.scan(scan, now)
        verdict = self._supervisor.verdict(now)
        held_by_hand = self._deadman_decision(now)
        if self._director is not None:
            last = self._motor.last
            allowed = verdict.may_drive and held_by_hand.autonomy_allowed
            self._directed = self._director.decide(scan, self._telemetry,
                                                   last.command if last else None, allowed, now)
            if self._director.finished:
                self._finish(EXIT_OK, self._directed.reason or "directed run finished")
                return
        hand = self._directed_over(held_by_hand)
        if verdict.may_drive and (not was_armed or self._hand is None
                                  or hand.mode is not self._hand.mode):
            # Start clean: no integral from before (a controller is built anew).
            self._pipeline = Pipeline(self._config, self._runner)
        self._hand = hand
        held = _why_held(verdict, hand)
        if held is not None:
            self._stop_motor(held, now)
        elif not problem:
            pipeline = self._pipeline
            command = self._motor.drive(pipeline, scan, self._telemetry, now,
                                        self._supervisor.speed_limit_mps(), desired=hand.command)
            latency_s = time.monotonic() - scan.host_time_s
            self._journal.window.latencies_s.append(latency_s)
            for sink in self._sinks.channels:
                sink.command(command, pipeline.verdict, pipeline.wall, now,
                             desired=pipeline.desired, latency_s=latency_s)
        self._journal.window.scans += 1
        self._log_state()
        lead_s = self._config.vesc.telemetry_lead_s
        if lead_s > 0.0 and self._vesc is not None:
            # The next GET_VALUES just before the next scan (VescLink.poll_at): its reply is
            # handled before that scan comes, and is then about lead_s old.
            self._vesc.poll_at(scan.host_time_s + self._supervisor_period() - lead_s)
        # The write moved the keep-alive on and the healthy scan the stale time: move the one
        # deadline timer with them, so the tick sleeps while scans flow instead of waking
        # every keep-alive period to find nothing due. Not with a joystick: there the tick's
        # wake-ups between scans also catch a released dead-man sooner (measured: 17 ms on
        # average, 23 ms without them).
        if self._deadman is None:
            self._arm_tick(time.monotonic())

    def _joystick_decision(self, now_s: float) -> Decision:
        """What the joystick allows, with a director in autonomy's place."""
        return self._directed_over(self._deadman_decision(now_s))

    def _deadman_decision(self, now_s: float) -> Decision:
        """What the joystick allows; with no `[joystick]`, autonomy always is."""
        return self._deadman.decide(now_s) if self._deadman is not None else _AUTONOMY

    def _directed_over(self, hand: Decision) -> Decision:
        """A director drives in autonomy's place: only while the dead-man is held, never
        against teleop."""
        if self._director is None or hand.mode is Mode.STOP:
            return hand
        if hand.mode is Mode.TELEOP:
            return Decision(Mode.STOP, reason="joystick: teleop held")
        return self._directed

    def _stop_motor(self, reason: str, now_s: float | None = None) -> None:
        if self._motor is None:
            return
        now = time.monotonic() if now_s is None else now_s
        self._motor.stop(reason, now)
        if self._sinks.channels and self._motor.last is not None:
            for sink in self._sinks.channels:
                sink.command(self._motor.last.command, None, None, now)

    def _tick(self) -> None:
        """Keep the VESC fed, judge staleness, ping the watchdog, log status; then sleep until
        the next of those is due (`racecar.car.timers`)."""
        self._timer.fired()
        now = time.monotonic()
        cfg = self._config.daemon
        verdict = self._supervisor.verdict(now)
        motor = self._motor
        if motor is not None:
            held = _why_held(verdict, self._joystick_decision(now))
            last = motor.last
            if held is not None and (last is None or not last.command.brake):
                # Held since the last write (stale scans, a released dead-man): brake now,
                # not when the keep-alive falls due.
                self._stop_motor(held, now)
            elif now - motor.last_write_s >= cfg.keepalive_after_s:
                if held is not None:
                    self._stop_motor(held, now)
                else:
                    motor.keepalive(now)
        self._log_state()
        if self._timer.watchdog_due(now):
            self._notify.watchdog()
        if self._timer.status_due(now, cfg.status_period_s):
            self._log_status()
        self._arm_tick(now)

    def _arm_tick(self, now: float) -> None:
        motor = self._motor
        self._timer.arm(now, self._config.daemon.keepalive_after_s,
                        motor.last_write_s if motor is not None else None,
                        self._supervisor.stale_at_s)

    def _log_state(self) -> None:
        self._journal.state(self._supervisor, self._pipeline.verdict, self._hand)
        self._journal.recovery(self._pipeline.recovery)

    def _log_status(self) -> None:
        last = self._motor.last if self._motor is not None else None
        measured = (measured_speed_mps(self._telemetry, self._config.actuation)
                    if self._telemetry is not None else None)
        line = self._journal.status(self._config.daemon.status_period_s,
                                    last.command.speed_mps if last is not None else 0.0,
                                    last.command.steering_rad if last is not None else 0.0,
                                    measured)
        self._notify.status(line)


_AUTONOMY = Decision(Mode.AUTONOMY)


class Director(Protocol):
    """Drives the car in the wall follower's place (`racecar calibrate`): per scan, a teleop
    `Decision` (its command goes through the pipeline and its gate) or a stop; `finished`
    ends the daemon, braked. With `[joystick] enabled`, only while the dead-man is held."""

    finished: bool

    def decide(self, scan: Scan, telemetry: Telemetry | None, written: DriveCommand | None,
               may_drive: bool, now_s: float) -> Decision: ...


def _why_held(verdict: Verdict, hand: Decision) -> str | None:
    """Why the car must brake now (the supervisor's reason first, then the joystick's), or
    None when it may drive."""
    if not verdict.may_drive:
        return verdict.reason
    if hand.mode is Mode.STOP:
        return hand.reason
    return None
