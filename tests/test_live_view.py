"""The live view: a real WebSocket client speaking the Foxglove protocol receives the run's scans,
commands, wall estimates, telemetry, log lines and config on the recorder's channels and
schemas; scans keep to `scan_rate_hz`; nothing is encoded for a channel nobody subscribes to;
the server listens on 127.0.0.1 unless told otherwise; a server that cannot start, or a
missing foxglove-sdk, is a ConfigError naming the key; a failure inside is counted, never
raised."""

from __future__ import annotations

import json
import logging
import math
import socket
import struct
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from itertools import pairwise
from typing import Any

import numpy as np
import pytest
from synthetic_scans import wall, world_scan
from test_recorder import telemetry_at
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

import racecar.logs.live_view as live_view
from racecar.config import Config, LiveViewConfig
from racecar.control.command import DriveCommand, StopReason
from racecar.control.gate import GateVerdict
from racecar.control.wall_fit import WallEstimate
from racecar.errors import ConfigError
from racecar.logs.channels import CHANNELS, SCHEMAS, LogHandler, encode_message
from racecar.logs.live_view import TOPICS, LiveView

# The SDK's name for the Foxglove WebSocket protocol v1; older clients offer the older name.
SUBPROTOCOLS = [Subprotocol("foxglove.sdk.v1"), Subprotocol("foxglove.websocket.v1")]
RECV_TIMEOUT_S = 10.0
OP_MESSAGE_DATA = 0x01  # binary opcode of a server's message


class FoxgloveClient:
    """The client side of the protocol, as the Foxglove app speaks it: serverInfo and advertise
    in, subscribe out, binary message data in."""

    def __init__(self, ws: ClientConnection) -> None:
        self.ws = ws
        self.server_info = json.loads(self.ws.recv(timeout=RECV_TIMEOUT_S))
        advertise = json.loads(self.ws.recv(timeout=RECV_TIMEOUT_S))
        assert advertise["op"] == "advertise"
        self.channels = {c["topic"]: c for c in advertise["channels"]}
        self._topics: dict[int, str] = {}

    def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self._topics) + 1
            self._topics[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def messages(self) -> Iterator[tuple[str, bytes]]:
        """(topic, payload) of each message data frame, waiting for the next one."""
        while True:
            frame = self.ws.recv(timeout=RECV_TIMEOUT_S)
            if isinstance(frame, bytes) and frame[0] == OP_MESSAGE_DATA:
                sub_id, _log_time_ns = struct.unpack_from("<IQ", frame, 1)
                yield self._topics[sub_id], frame[13:]


@contextmanager
def foxglove_client(port: int, host: str = "127.0.0.1") -> Iterator[FoxgloveClient]:
    with connect(f"ws://{host}:{port}", subprotocols=SUBPROTOCOLS,
                 open_timeout=RECV_TIMEOUT_S) as ws:
        yield FoxgloveClient(ws)


def view_config(**kw: Any) -> LiveViewConfig:
    return LiveViewConfig(**{"enabled": True, "port": 0, **kw})


def subscribe_all(client: FoxgloveClient) -> dict[str, Any]:
    """Subscribe to every channel; return the config message once the server has taken them.

    The protocol acknowledges no subscription. A client's messages are handled in order, and
    a subscription to /config is answered with the config in force (the live view must have
    been given one): once it arrives, the subscriptions sent before it are in place. A running
    daemon may stream a scan or a command on the channels already taken before that answer;
    those are passed over here."""
    client.subscribe(*(t for t in TOPICS if t != "/config"))
    client.subscribe("/config")
    for topic, data in client.messages():
        if topic == "/config":
            return dict(json.loads(data))
    raise AssertionError("unreachable")


def verdict(reason: StopReason = StopReason.NONE, front_m: float = math.nan) -> GateVerdict:
    return GateVerdict(reason, assumed_speed_mps=1.0, stopping_distance_m=0.4,
                       latched=reason is not StopReason.NONE, front_m=front_m, path_hits=3)


WALL = WallEstimate(distance_m=0.5, angle_rad=0.02, ahead_m=0.45, corner=False, points=200)


def test_a_client_receives_the_run_on_the_recorders_channels_and_schemas() -> None:
    rng = np.random.default_rng(8)
    # One second of scans at 40 Hz with arrival jitter: ten of them are streamed.
    scans = [world_scan([wall(0.5, 0.0)], time_s=i * 0.025 + rng.uniform(-0.004, 0.004), seq=i)
             for i in range(40)]
    go = desired = DriveCommand(1.0, 0.05)
    stop = DriveCommand(0.0, 0.0, brake=True, reason=StopReason.PATH)
    path_stop = verdict(StopReason.PATH, front_m=0.3)
    expected = [
        ("/command", encode_message("/command", 1.0, (go, verdict(), desired, 0.0006))),
        ("/wall", encode_message("/wall", 1.0, (WALL,))),
        ("/command", encode_message("/command", 1.025, (stop, path_stop, desired, 0.0007))),
        ("/command", encode_message("/command", 1.05, (stop, None, None, None))),
        ("/telemetry", encode_message("/telemetry", 1.06, (telemetry_at(1.06),))),
        ("/log", encode_message("/log", 1.07, (logging.WARNING, "gate stop: path", "racecar"))),
    ]
    with LiveView(view_config(scan_rate_hz=10.0)) as view:
        view.config(Config(), 0.0)  # before any client: a client that comes later still gets it
        with foxglove_client(view.port) as client:
            assert client.server_info["op"] == "serverInfo"
            assert client.server_info["name"] == "racecar"
            assert {t: c["schemaName"] for t, c in client.channels.items()} == \
                {t: CHANNELS[t] for t in TOPICS}
            for topic, channel in client.channels.items():
                assert (channel["encoding"], channel["schemaEncoding"]) == ("json", "jsonschema")
                assert json.loads(channel["schema"]) == SCHEMAS[CHANNELS[topic]]
            config_msg = subscribe_all(client)

            for scan in scans:
                view.scan(scan)
            view.command(go, verdict(), WALL, 1.0, desired=desired, latency_s=0.0006)
            view.command(stop, path_stop, None, 1.025, desired=desired, latency_s=0.0007)
            view.command(stop, None, None, 1.05)  # the supervisor's hold: no gate, no wall
            view.telemetry(telemetry_at(1.06))
            view.log(logging.WARNING, "gate stop: path", 1.07)
            received = client.messages()
            streamed = [next(received) for _ in range(10)]
            got = [next(received) for _ in expected]
        stats = view.stats
    assert config_msg["reason"] == "start"
    assert config_msg["config"]["live_view"]["host"] == "127.0.0.1"

    seqs = [json.loads(data)["seq"] for _, data in streamed]
    assert seqs[0] == 0 and all(3 <= b - a <= 5 for a, b in pairwise(seqs))
    # Byte for byte what a run file holds.
    assert streamed == [("/scan", encode_message("/scan", scans[i].host_time_s, (scans[i],)))
                        for i in seqs]
    assert got == expected
    first_scan = json.loads(streamed[0][1])
    assert first_scan["frame_id"] == "lidar"
    assert len(first_scan["ranges"]) == scans[0].ranges_m.size
    assert 0.0 in first_scan["ranges"]  # the beams that hit nothing: invalid, sent as 0
    command, wall_msg, gated, held, *_ = (json.loads(data) for _, data in got)
    assert command["command"] == {"speed_mps": 1.0, "steering_rad": 0.05, "brake": False,
                                  "reason": ""}
    assert command["verdict"]["reason"] == "" and command["latency_s"] == 0.0006
    assert wall_msg["distance_m"] == 0.5 and wall_msg["points"] == 200
    assert gated["stop"] and gated["verdict"]["reason"] == "path"
    assert gated["verdict"]["latched"] and gated["verdict"]["front_m"] == 0.3
    assert gated["verdict"]["left_m"] is None  # NaN: the cone was not used
    assert held["verdict"] is None and held["desired"] is None
    assert (stats.sent, stats.throttled, stats.failed) == (1 + 10 + 6, 30, 0)


def test_nothing_is_encoded_for_a_channel_nobody_subscribes_to(
        monkeypatch: pytest.MonkeyPatch) -> None:
    encoded: list[str] = []

    def counting_encode(topic: str, *args: Any) -> bytes:
        encoded.append(topic)
        return encode_message(topic, *args)

    monkeypatch.setattr(live_view, "encode_message", counting_encode)
    scan = world_scan([wall(0.5, 0.0)])
    with LiveView(view_config()) as view:
        view.scan(scan)
        view.command(DriveCommand(1.0, 0.0), verdict(), WALL, 0.0)
        assert encoded == [] and view.stats.unsubscribed == 3  # no client at all

        with foxglove_client(view.port) as client:
            view.config(Config(), 0.0)
            client.subscribe("/command")
            client.subscribe("/config")  # answered once /command is in place: see subscribe_all
            assert next(client.messages())[0] == "/config"
            encoded.clear()
            view.scan(scan)
            view.command(DriveCommand(1.0, 0.0), verdict(), WALL, 0.1)
            assert next(client.messages())[0] == "/command"
    assert encoded == ["/command"]  # not the scan, not the wall


def test_a_failure_inside_is_counted_and_logged_once_not_raised(
        monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    def broken(*args: Any) -> bytes:
        raise ValueError("cannot encode")

    with LiveView(view_config()) as view:
        with foxglove_client(view.port) as client:
            view.config(Config(), 0.0)
            subscribe_all(client)
            monkeypatch.setattr(live_view, "encode_message", broken)
            monkeypatch.setattr(live_view, "_ERROR_LOG_PERIOD_S", math.inf)
            with caplog.at_level(logging.WARNING, logger="racecar.logs.live_view"):
                for i in range(20):
                    view.command(DriveCommand(1.0, 0.0), verdict(), None, i * 0.025)
        stats = view.stats
    assert stats.failed == 20
    assert stats.last_error == "/command: ValueError: cannot encode"
    (record,) = [r for r in caplog.records if r.name == "racecar.logs.live_view"]
    assert "cannot encode" in record.getMessage()


def test_the_log_handler_feeds_the_live_view() -> None:
    logger = logging.getLogger("test_live_view.handler")
    logger.propagate = False
    with LiveView(view_config()) as view:
        handler = LogHandler(view, clock=lambda: 7.5)
        logger.addHandler(handler)
        try:
            with foxglove_client(view.port) as client:
                view.config(Config(), 0.0)
                subscribe_all(client)
                logger.warning("gate stop: %s", "path")
                topic, data = next(client.messages())
        finally:
            logger.removeHandler(handler)
    assert topic == "/log"
    assert json.loads(data)["message"] == "gate stop: path"


def loopback_alias_works() -> bool:
    """Linux routes all of 127.0.0.0/8 to the loopback interface; other systems may not."""
    try:
        with socket.create_server(("127.0.0.2", 0)):
            return True
    except OSError:
        return False


def refused(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=RECV_TIMEOUT_S):
            return False
    except ConnectionRefusedError:
        return True


def test_the_server_listens_on_127_0_0_1_unless_the_config_says_otherwise() -> None:
    assert LiveViewConfig().host == "127.0.0.1"
    if not loopback_alias_works():
        pytest.skip("127.0.0.2 is not a loopback address here")
    # An address of this machine other than 127.0.0.1, with no traffic leaving the machine: a
    # server bound to every interface would answer there too.
    with LiveView(LiveViewConfig(enabled=True, port=0)) as view:
        assert view.host == "127.0.0.1"
        assert refused("127.0.0.2", view.port)
        with foxglove_client(view.port, "127.0.0.1") as client:
            assert client.server_info["op"] == "serverInfo"
    with LiveView(view_config(host="127.0.0.2")) as view:
        assert refused("127.0.0.1", view.port)
        with foxglove_client(view.port, "127.0.0.2") as client:
            assert client.server_info["op"] == "serverInfo"


def test_a_server_that_cannot_listen_is_a_config_error_naming_the_keys() -> None:
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match="live_view.host, live_view.port") as err:
            LiveView(view_config(port=port))
    assert f"127.0.0.1:{port}" in str(err.value)
    assert "in use" in str(err.value)


def test_without_foxglove_sdk_the_error_names_live_view_enabled(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove: ImportError
    with pytest.raises(ConfigError, match="live_view.enabled"):
        LiveView(view_config())


def test_after_close_calls_do_nothing_and_the_port_is_free_at_once() -> None:
    view = LiveView(view_config())
    port = view.port
    assert view.close() == view.close()  # idempotent
    view.scan(world_scan([wall(0.5, 0.0)]))
    view.log(logging.INFO, "after close", 0.0)
    assert view.stats.failed == 0 and view.stats.sent == 0
    assert refused("127.0.0.1", port)
    # A reload restarts the live view on the same port, with a client that was connected: the
    # SDK releases the port after its stop() returns, which close() waits for.
    for _ in range(10):
        with LiveView(view_config(port=port)) as view, foxglove_client(port) as client:
            view.config(Config(), 0.0)
            subscribe_all(client)
