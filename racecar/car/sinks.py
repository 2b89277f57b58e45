"""Where a run goes besides the motor: the recorder (`[log]`) and the live view (`[live_view]`),
as the config asks, with the journal's lines forwarded to each.

Owns starting and closing them, and the log handlers that feed them. The sinks only take
references to immutable values; their own threads do the work, so they cannot stall the loop.
A missing optional package is a `ConfigError` that names it.
"""

from __future__ import annotations

import asyncio
import logging
import time

from racecar.config import Config
from racecar.errors import ConfigError
from racecar.logs.channels import LogHandler, RunChannels, monotonic_to_wall_s
from racecar.logs.live_view import LiveView
from racecar.logs.recorder import Recorder


class Sinks:
    """`channels` is what the daemon publishes to, each scan; empty when neither is enabled."""

    def __init__(self) -> None:
        self.channels: tuple[RunChannels, ...] = ()
        self._handlers: list[LogHandler] = []

    def start(self, config: Config) -> None:
        """The recorder and the live view, as configured; a missing package is a ConfigError."""
        sinks: list[RunChannels] = []
        try:
            if config.log.enabled:
                sinks.append(Recorder(config.log, time_offset_s=monotonic_to_wall_s()))
            if config.live_view.enabled:
                sinks.append(LiveView(config.live_view))
        except ConfigError:
            for sink in sinks:
                sink.close()
            raise
        for sink in sinks:
            handler = LogHandler(sink)
            # The SDK logs from its own threads (a bad handshake, say): not a line of the run's.
            handler.addFilter(lambda record: not record.name.startswith("foxglove"))
            logging.getLogger().addHandler(handler)
            self._handlers.append(handler)
            sink.config(config, time.monotonic(), "start")
        self.channels = tuple(sinks)

    async def close(self) -> None:
        """Finish the run files off the loop (closing joins the writer thread)."""
        for handler in self._handlers:
            logging.getLogger().removeHandler(handler)
        self._handlers.clear()
        sinks, self.channels = self.channels, ()
        loop = asyncio.get_running_loop()
        for sink in sinks:
            await loop.run_in_executor(None, sink.close)
