"""Stream a run to Foxglove while the car drives (`[live_view]`, the `live` extra: foxglove-sdk).

Scans, the fitted wall, the command with the gate's verdict, telemetry, the config and log
lines go out on foxglove-sdk's WebSocket server, on the same topics, JSON schemas and message
bytes as a run file (racecar.logs.recorder: `CHANNELS`, `SCHEMAS`, `encode_message`), so one
Foxglove layout opens both a recorded file and the live car. The simulator's truth is not
streamed. The server listens on `live_view.host` (127.0.0.1 unless the config says otherwise).

What it owns: the server, its channels, the scan throttle (`scan_rate_hz`) and the count of
its own failures. What it must not do: change anything the car does, or let an error of its
own reach the caller; a failure is counted and logged at most every `_ERROR_LOG_PERIOD_S`.

Cost to the caller: a call checks whether any client subscribes to the channel (the SDK keeps
that count) and returns when none does, so with no client the live view costs one check a call.
Otherwise the message is encoded in the caller's thread and handed to the SDK, whose own
threads (a tokio runtime) send it and drop a slow client's oldest messages rather than wait. A
scan of 1081 beams costs about 0.2 ms here to encode and as much again to send, at most
`scan_rate_hz` times a second; a command, tens of microseconds. Encoding in a thread of our own would still hold the GIL that the
control loop needs, and would add a queue of messages nobody may be watching.

Messages are stamped by the SDK with the wall clock when they are sent, as a live view is
watched; their fields carry the caller's times, as in a run file.
"""

from __future__ import annotations

import json
import logging
import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from racecar.config import LiveViewConfig
from racecar.errors import ConfigError, install_hint
from racecar.logs.channels import CHANNELS, SCHEMAS, RunChannels, encode_message

if TYPE_CHECKING:
    import foxglove
    from foxglove.websocket import ServerListener

_LOGGER = logging.getLogger(__name__)

# RunChannels' topics: every run-file channel but the simulator's truth.
TOPICS = ("/scan", "/telemetry", "/command", "/wall", "/config", "/log")

# A failure that repeats on every call must not flood the journal at 40 Hz.
_ERROR_LOG_PERIOD_S = 10.0
# How long close() waits for the SDK to let go of its port (it takes about a millisecond).
_CLOSE_TIMEOUT_S = 1.0


@dataclass(frozen=True, slots=True)
class LiveViewStats:
    """What the live view has done so far (a snapshot)."""

    sent: int  # messages handed to the server
    unsubscribed: int  # calls that found no client subscribed: nothing encoded
    throttled: int  # scans skipped to keep to scan_rate_hz
    failed: int  # calls that raised inside the live view (none reached the caller)
    last_error: str | None


class LiveView(RunChannels):
    """A foxglove-sdk WebSocket server fed by the same calls as the recorder.

    The calls (`scan`, `telemetry`, `command`, `config`, `log`) may come from any thread and
    never raise. Use as a context manager, or call `close()`. `host` and `port` are the address
    it listens on (`port` the one chosen when the config said 0).
    """

    def __init__(self, config: LiveViewConfig) -> None:
        """Start the server on `config.host`:`config.port`.

        Raises:
            ConfigError: foxglove-sdk is not installed (naming `live_view.enabled`), or the
                server cannot listen on that address (naming `live_view.host` and `.port`).
        """
        try:
            import foxglove
        except ImportError as err:
            raise ConfigError("live_view.enabled: the live view needs the foxglove-sdk package "
                              f"({install_hint('live')})") from err
        self._scan_period_s = 1.0 / config.scan_rate_hz
        self._next_scan_s = -math.inf
        self._last_config = None
        self._closed = False
        # The SDK's thread publishes too (the config, to a new subscriber): guard the counters.
        self._lock = threading.Lock()
        self._sent = self._unsubscribed = self._throttled = self._failed = 0
        self._last_error: str | None = None
        self._next_error_log_s = -math.inf
        # A context of our own: the SDK's global one would share topics with any other user.
        # It must live as long as the server: once it is collected, the server silently
        # advertises no channel.
        self._context = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {
            topic: foxglove.Channel(topic, message_encoding="json", context=self._context,
                                    schema=foxglove.Schema(
                                        name=CHANNELS[topic], encoding="jsonschema",
                                        data=json.dumps(SCHEMAS[CHANNELS[topic]]).encode()))
            for topic in TOPICS}
        try:
            self._server = foxglove.start_server(
                name="racecar", host=config.host, port=config.port, context=self._context,
                server_listener=_listener(self._subscribed))
        except RuntimeError as err:  # the SDK's FoxgloveError: cannot resolve or bind
            raise ConfigError(f"live_view.host, live_view.port: cannot listen on "
                              f"{config.host}:{config.port}: {err}") from err
        self.host = config.host
        self.port = self._server.port

    @property
    def stats(self) -> LiveViewStats:
        with self._lock:
            return LiveViewStats(self._sent, self._unsubscribed, self._throttled, self._failed,
                                 self._last_error)

    def close(self) -> LiveViewStats:
        """Stop the server; later calls do nothing. Idempotent.

        Returns once the port is free again (within `_CLOSE_TIMEOUT_S`), so that a live view
        restarted by a config reload can listen on the same port at once.
        """
        if not self._closed:
            self._closed = True
            try:
                self._server.stop()
                _wait_until_bindable(self.host, self.port, _CLOSE_TIMEOUT_S)
            except Exception as err:  # noqa: BLE001 - shutdown must go on
                self._fail("close", err)
        return self.stats

    def _put(self, topic: str, time_s: float, payload: tuple[Any, ...]) -> None:
        if self._closed:
            return
        try:
            channel = self._channels[topic]
            if not channel.has_sinks():
                with self._lock:
                    self._unsubscribed += 1
                return
            if topic == "/scan" and not self._scan_due(time_s):
                with self._lock:
                    self._throttled += 1
                return
            channel.log(encode_message(topic, time_s, payload))
            with self._lock:
                self._sent += 1
        except Exception as err:  # noqa: BLE001 - the live view must not stop the car
            self._fail(topic, err)

    def _scan_due(self, time_s: float) -> bool:
        """True for the scans that keep to scan_rate_hz, on the caller's clock."""
        if time_s < self._next_scan_s:
            return False
        # Due times stay on a grid, so arrival jitter does not lower the rate; after a gap
        # of a whole period the grid starts again from this scan.
        after = self._next_scan_s + self._scan_period_s
        self._next_scan_s = after if after > time_s else time_s + self._scan_period_s
        return True

    def _subscribed(self, topic: str) -> None:
        """A client subscribed to `topic` (on the SDK's thread). The config is sent once, at
        start and on reload, and a client usually connects later: give it the one in force."""
        if topic == "/config" and self._last_config is not None:
            time_s, payload = self._last_config
            self._put("/config", time_s, payload)

    def _fail(self, where: str, err: Exception) -> None:
        now = time.monotonic()
        error = f"{where}: {type(err).__name__}: {err}"
        with self._lock:
            self._failed += 1
            failed = self._failed
            self._last_error = error
            due = now >= self._next_error_log_s
            if due:
                # Set before logging: a log handler that feeds this live view and fails too
                # must not recurse.
                self._next_error_log_s = now + _ERROR_LOG_PERIOD_S
        if due:
            _LOGGER.warning("live view: %s (%d failures so far; the car is not affected)",
                            error, failed)


def _listener(on_subscribe: Callable[[str], None]) -> ServerListener:
    """The SDK's server listener, calling `on_subscribe(topic)` on each subscription.

    Subclassing the SDK's `ServerListener` gives every other callback its no-op default (the
    SDK logs an error for a callback the listener lacks); the class is built here because
    foxglove-sdk is imported only once the live view is enabled.
    """
    from foxglove.websocket import ChannelView, Client, ServerListener

    class _Listener(ServerListener):
        def on_subscribe(self, client: Client, channel: ChannelView) -> None:
            on_subscribe(channel.topic)

    return _Listener()


def _wait_until_bindable(host: str, port: int, timeout_s: float) -> None:
    """Return once a listener could bind `host`:`port` again, or after `timeout_s`.

    The SDK's stop() returns before its runtime has closed the listening socket; until then a
    new server on the same port fails with "address in use" (one restart in two, here).
    """
    family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    deadline = time.monotonic() + timeout_s
    while True:
        with socket.socket(family, kind, proto) as probe:
            # As the SDK's listener binds: the closed connections' TIME_WAIT does not count.
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                probe.bind(address)
                return
            except OSError:
                if time.monotonic() >= deadline:
                    return  # the next bind reports the error, naming the port
        time.sleep(0.001)
