"""The live view: the in-process monitor's messages on a Foxglove WebSocket server (`--live`).

`tfnmpc mission --live` and `tfnmpc survey --live` start a server of the Foxglove SDK on 127.0.0.1
only (the port is `--live-port`, 8765 by default; 0 picks a free one) and hand `LiveView.forward` to the
monitor (nodes/monitor.py), which calls it with every message of its FORWARDED_TOPICS as it arrives.
The channels of the `topics` given (the launcher gives FORWARDED_TOPICS; /tfnmpc/truth_state carries
data only with the truth model) exist before the server starts: a channel created while a client
subscribes could miss that client (measured: one of the eight topics never reached the client in
about half the runs when channels were created on their first message). A channel of another topic is
made on its first message. The encoding is the bag's: message encoding
`cdr`, the schema `pkg/msg/Type` in `ros2msg` with the complete definition text the recorder writes
(bag/schema.py), and as data the very CDR bytes the bag records. Foxglove decodes it as it decodes the
bag, so one layout (config/foxglove_layout.json, docs/live-view.md) shows both.

A client that subscribes gets the latest message of the channel at once, then every new one: the
latched topics (reference and floor profile, terrain model) are published once at the start of a
leg, and a window opened mid-flight should not wait for the next prediction either.
"""

from __future__ import annotations

import threading

from ..bag.recorder import DEFAULT_TOPICS
from ..bag.schema import message_definition

HOST = "127.0.0.1"  # never another interface: the view has no authentication
DEFAULT_PORT = 8765


class LiveError(RuntimeError):
    """The server cannot start (port taken, bad port)."""


def _replay_listener(view: "LiveView"):
    """A server listener that sends a new subscriber the channel's latest message."""
    from foxglove.websocket import ServerListener  # the SDK is imported only for a live view

    class Replay(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            view._replay(channel.topic)

    return Replay()


class LiveView:
    """The server and its channels; `forward(topic, data)` may be called from any thread."""

    def __init__(self, port: int = DEFAULT_PORT, name: str = "tfnmpc", topics=()):
        import foxglove

        if not 0 <= int(port) <= 65535:
            raise LiveError(f"--live-port must be in 0..65535, got {port}")
        self._foxglove = foxglove
        self._context = foxglove.Context()
        self._lock = threading.Lock()
        self._channels: dict = {}  # topic -> foxglove.Channel
        self._latest: dict[str, bytes] = {}
        self.counts: dict[str, int] = {}
        for topic in topics:  # before the server: no client can subscribe while a channel registers
            self._channels[topic] = self._channel(topic)
        try:
            self.server = foxglove.start_server(name=name, host=HOST, port=int(port), context=self._context,
                                                server_listener=_replay_listener(self))
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            raise LiveError(f"cannot start the Foxglove server on {HOST}:{port}: {exc}") from None
        self.port = self.server.port

    @property
    def url(self) -> str:
        return f"ws://{HOST}:{self.port}"

    def _channel(self, topic: str):
        fg, definition = self._foxglove, message_definition(DEFAULT_TOPICS[topic])
        schema = fg.Schema(name=definition.name, encoding=definition.encoding, data=definition.data)
        return fg.Channel(topic, schema=schema, message_encoding="cdr", context=self._context)

    def forward(self, topic: str, data: bytes) -> None:
        data = bytes(data)
        with self._lock:  # no SDK call but the channel's creation under the lock (see _replay)
            channel = self._channels.get(topic)
            if channel is None:
                channel = self._channels[topic] = self._channel(topic)
            self._latest[topic] = data
            self.counts[topic] = self.counts.get(topic, 0) + 1
        channel.log(data)

    def _replay(self, topic: str) -> None:
        # Runs in the server's thread: takes no lock of ours, so it cannot wait on a forward() that
        # waits on the server. Reading a dict entry is atomic; a message forwarded meanwhile is sent too.
        data, channel = self._latest.get(topic), self._channels.get(topic)
        if data is not None and channel is not None:
            channel.log(data)

    def close(self) -> None:
        self.server.stop()
