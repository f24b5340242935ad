"""A Foxglove WebSocket client (``foxglove.websocket.v1`` or ``foxglove.sdk.v1``) recording what it subscribes to.

Boundary module; needs the optional extra ``live`` (``websockets``; ``rosbags`` decodes CDR), imported
here only, so the core install is unchanged. A server such as foxglove_bridge (ROS 2) or the Foxglove
SDK's advertises its channels as JSON (``serverInfo``, ``advertise``, ``unadvertise``); the client
subscribes to the pose topic (``topic``, or the one advertised channel of a pose type, as ``record
replay`` chooses) and to ``/tf`` and ``/tf_static`` when advertised, and the server sends binary
frames: opcode 0x01, subscription id (u32), log time (u64 ns), payload. Each message is appended,
unchunked and flushed, to an MCAP file with the channel's schema as advertised (JSON schema, ros2msg
text, or a protobuf FileDescriptorSet, base64 in the advertisement), so the ordinary foreign-log
reader decodes it (JSON, protobuf or CDR) and ``ripcli.io.mcap.follow`` follows it as it grows.

A dropped connection is retried with exponential backoff (RECONNECT_FIRST doubling to RECONNECT_MAX,
one line on stderr each time); after a restart the server's channels are subscribed again and the
same MCAP channel continues, pose messages whose time is not after the last one dropped. Faults end
the session with one line (``failure``): the server cannot be reached at first, the pose topic is
not advertised within ADVERTISE_WAIT s, several pose topics and no ``topic``.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import shutil
import struct
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from ripcli.errors import InputError
from ripcli.io.mcap.container import POSE_SCHEMAS, TF_SCHEMAS
from ripcli.io.mcap.schemas import TF_STATIC_TOPIC, TF_TOPIC

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")  # foxglove_bridge's; the Foxglove SDK's (the same
#                                                              messages, renamed)
MESSAGE_DATA = 0x01
ADVERTISE_WAIT = 3.0     # s after connecting for the pose topic to be advertised
RECONNECT_FIRST = 0.25   # s before the first retry after a dropped connection
RECONNECT_MAX = 4.0      # s, the longest wait between retries
CONNECT_TIMEOUT = 5.0    # s for the opening handshake
SCHEMA_ENCODINGS = {"json": "jsonschema", "cdr": "ros2msg", "protobuf": "protobuf", "ros1": "ros1msg"}
BINARY_SCHEMAS = ("protobuf", "flatbuffer")


def _websockets() -> Any:
    try:
        from websockets.asyncio.client import connect
    except ImportError:
        raise InputError("ws:// sources need the live extra: pip install 'ripcli[live]' (websockets, rosbags)") \
            from None
    return connect


class Recorder:
    """The MCAP being written: one schema and channel per (topic, encoding, schema name), kept over reconnections."""

    def __init__(self, handle: IO[bytes]) -> None:
        from mcap.writer import CompressionType, Writer

        self.handle = handle
        self.writer = Writer(handle, use_chunking=False, compression=CompressionType.NONE, enable_crcs=True)
        self.started = False
        self.channels: dict[tuple[str, str, str], int] = {}
        self.last_time: dict[int, int] = {}
        self.dropped = 0
        self.messages = 0

    def channel(self, advertised: dict[str, Any], profile: str) -> int:
        key = (advertised["topic"], advertised["encoding"], advertised.get("schemaName", ""))
        if key in self.channels:
            return self.channels[key]
        if not self.started:
            self.writer.start(profile=profile, library="ripcli foxglove-websocket client")
            self.started = True
        encoding = advertised.get("schemaEncoding") or SCHEMA_ENCODINGS.get(advertised["encoding"], "")
        text = advertised.get("schema", "")
        data = base64.b64decode(text) if encoding in BINARY_SCHEMAS else text.encode()
        schema_id = self.writer.register_schema(advertised.get("schemaName", ""), encoding, data)
        channel_id = self.writer.register_channel(advertised["topic"], advertised["encoding"], schema_id)
        self.channels[key] = channel_id
        self.handle.flush()
        return channel_id

    def message(self, channel_id: int, log_time: int, payload: bytes) -> None:
        if log_time <= self.last_time.get(channel_id, -1):
            self.dropped += 1  # a restarted server sending earlier times again
            return
        self.last_time[channel_id] = log_time
        self.writer.add_message(channel_id, log_time, payload, log_time, 0)
        self.handle.flush()
        self.messages += 1

    def finish(self) -> None:
        if not self.started:
            self.writer.start(profile="", library="ripcli foxglove-websocket client")
            self.started = True
        self.writer.finish()
        self.handle.flush()


def _why(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:120]}" if text else type(exc).__name__


def _pose_channel(url: str, channels: dict[int, dict[str, Any]], topic: str | None) -> dict[str, Any] | None:
    if topic is not None:
        named = [c for c in channels.values() if c["topic"] == topic]
        return named[0] if named else None
    poses = [c for c in channels.values() if c.get("schemaName") in POSE_SCHEMAS]
    if len({c["topic"] for c in poses}) > 1:
        raise InputError(f"{url}: several pose topics advertised ({', '.join(sorted(c['topic'] for c in poses))}); "
                         f"pass --topic")
    return poses[0] if poses else None


class Session:
    """A client in a thread, writing ``path``; ``failure`` is set (one line) when it gives up."""

    def __init__(self, url: str, path: Path, *, topic: str | None, note: Callable[[str], None]) -> None:
        self.url, self.path, self.topic, self.note = url, path, topic, note
        self.failure: str | None = None
        self.connected = threading.Event()
        self._loop = asyncio.new_event_loop()
        self._task: asyncio.Task | None = None
        self._thread = threading.Thread(target=self._run, name="ripcli-foxglove-ws", daemon=True)
        self._handle = open(path, "wb")  # noqa: SIM115  (closed in stop)
        self.recorder = Recorder(self._handle)
        self.tf_seen = False

    def start(self) -> Session:
        self._thread.start()
        return self

    def stop(self, *, finish: bool = False) -> None:
        if self._task is not None and not self._loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the loop closed meanwhile: the thread is done
                self._loop.call_soon_threadsafe(self._task.cancel)
        self._thread.join(10)
        if finish:
            self.recorder.finish()
        self._handle.close()

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._task = self._loop.create_task(self._main())
        with contextlib.suppress(asyncio.CancelledError):
            self._loop.run_until_complete(self._task)
        self._loop.close()

    async def _main(self) -> None:
        connect = _websockets()
        delay, ever = RECONNECT_FIRST, False
        while True:
            try:
                async with connect(self.url, subprotocols=list(SUBPROTOCOLS), max_size=None,
                                   open_timeout=CONNECT_TIMEOUT, ping_interval=None) as socket:
                    if socket.subprotocol not in SUBPROTOCOLS:
                        self.failure = f"{self.url}: the server speaks none of {', '.join(SUBPROTOCOLS)}"
                        return
                    if ever:
                        self.note(f"{self.url}: reconnected")
                    ever, delay = True, RECONNECT_FIRST
                    self.connected.set()
                    await self._session(socket)
                    reason = "the server closed the connection"
                    self.connected.clear()
            except InputError as exc:
                self.failure = str(exc)
                return
            except Exception as exc:  # OSError, timeouts, websockets' ConnectionClosed and handshake errors
                why = _why(exc)
                if not ever:
                    self.failure = f"{self.url}: cannot connect ({why})"
                    return
                reason = f"cannot reconnect ({why})" if not self.connected.is_set() else f"connection lost ({why})"
                self.connected.clear()
            self.note(f"{self.url}: {reason}; reconnecting in {delay:g} s")
            await asyncio.sleep(delay)
            delay = min(2 * delay, RECONNECT_MAX)

    async def _session(self, socket: Any) -> None:
        channels: dict[int, dict[str, Any]] = {}
        subscriptions: dict[int, int] = {}   # subscription id -> MCAP channel id
        subscribed: set[int] = set()         # server channel ids
        pose: dict[str, Any] | None = None
        loop = asyncio.get_running_loop()
        deadline = loop.time() + ADVERTISE_WAIT
        while True:
            timeout = None if pose is not None else max(deadline - loop.time(), 0.0)
            try:
                frame = await asyncio.wait_for(socket.recv(), timeout)
            except TimeoutError:
                advertised = ", ".join(sorted({c["topic"] for c in channels.values()})) or "none"
                what = f"topic {self.topic} is not" if self.topic else "no pose topic (PoseStamped, PoseInFrame...) is"
                raise InputError(f"{self.url}: {what} advertised (advertised: {advertised})"
                                 f"{'' if self.topic else '; pass --topic'}") from None
            if isinstance(frame, str):
                message = json.loads(frame)
                op = message.get("op")
                if op == "advertise":
                    for channel in message.get("channels", []):
                        channels[int(channel["id"])] = channel
                elif op == "unadvertise":
                    for channel_id in message.get("channelIds", []):
                        channels.pop(int(channel_id), None)
                    continue
                else:
                    continue
                if pose is None:
                    pose = _pose_channel(self.url, channels, self.topic)
                wanted = [c for c in channels.values() if int(c["id"]) not in subscribed and (
                    c is pose or (c["topic"] in (TF_TOPIC, TF_STATIC_TOPIC) and c.get("schemaName") in TF_SCHEMAS))]
                if pose is None or not wanted:
                    continue
                profile = "ros2" if pose["encoding"] == "cdr" else ""
                requests = []
                for channel in wanted:
                    subscription = len(subscriptions) + 1
                    subscriptions[subscription] = self.recorder.channel(channel, profile)
                    subscribed.add(int(channel["id"]))
                    requests.append({"id": subscription, "channelId": int(channel["id"])})
                    self.tf_seen = self.tf_seen or channel["topic"] != pose["topic"]
                await socket.send(json.dumps({"op": "subscribe", "subscriptions": requests}))
            elif len(frame) >= 13 and frame[0] == MESSAGE_DATA:
                subscription, log_time = struct.unpack_from("<IQ", frame, 1)
                if subscription in subscriptions:
                    self.recorder.message(subscriptions[subscription], log_time, bytes(frame[13:]))


@contextlib.contextmanager
def websocket_to_mcap(url: str, *, topic: str | None = None,
                      note: Callable[[str], None] = lambda _: None) -> Iterator[tuple[Path, Session]]:
    """Record ``url`` to a growing MCAP in a private temporary directory while the block runs:
    (its path, the session: ``failure`` says why it gave up, ``stop(finish=True)`` closes the file)."""
    _websockets()  # the extra's absence is one line before anything starts
    directory = Path(tempfile.mkdtemp(prefix="ripcli-ws-"))
    session = Session(url, directory / "live.mcap", topic=topic, note=note).start()
    try:
        yield session.path, session
    finally:
        session.stop()
        shutil.rmtree(directory, ignore_errors=True)
