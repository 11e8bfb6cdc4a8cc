"""The emulated button device on an MQTT bus: the topic scheme of `elevator_adapters.mqtt`.

One MQTT connection per device. Its Last Will sets the retained ``status`` to ``OFFLINE``; a
clean stop clears it. A session is opened per client id on its first command and closed by
that client's ``OFFLINE`` on ``client/<id>``, by the idle timeout or by a device restart;
holds go with the session, as with TCP.
"""

from __future__ import annotations

import asyncio
import contextlib
import uuid
from collections.abc import Callable

import aiomqtt

from elevator_adapters.emulator.device import Device, DeviceSession
from elevator_adapters.mqtt import OFFLINE, QOS, MqttTopics
from elevator_adapters.protocol import MAX_LINE_BYTES
from fleet_tasks import cancel_and_wait
from site_model import MqttAdapterSpec

__all__ = ["MqttDevice"]

_OUT_QUEUE = 256


class MqttDevice:
    def __init__(self, device: Device, spec: MqttAdapterSpec, *, host: str, port: int) -> None:
        self.device, self.spec, self.host, self.port = device, spec, host, port
        self.topics = MqttTopics(spec.topic_prefix, spec.device_id)
        self._sessions: dict[str, DeviceSession] = {}
        self._outbox: asyncio.Queue[tuple[str, bytes, bool]] = asyncio.Queue(_OUT_QUEUE)
        self._client: aiomqtt.Client | None = None
        self._tasks: list[asyncio.Task[None]] = []

    async def start(self) -> None:
        will = aiomqtt.Will(self.topics.status, OFFLINE, qos=QOS, retain=True)
        # a unique client id: two devices with one id would keep disconnecting each other
        identifier = f"device-{self.spec.device_id}-{uuid.uuid4().hex[:8]}"
        client = aiomqtt.Client(self.host, self.port, identifier=identifier, will=will)
        try:
            await client.__aenter__()
            await client.subscribe(
                [(f"{self.topics.base}/cmd/+", QOS), (f"{self.topics.base}/client/+", QOS)]
            )
            greeting = self.device.greeting().encode()
            await client.publish(self.topics.status, greeting, qos=QOS, retain=True)
        except aiomqtt.MqttError as exc:
            raise OSError(f"MQTT broker {self.host}:{self.port}: {exc}") from exc
        self._client = client
        self._tasks = [asyncio.create_task(self._receive()), asyncio.create_task(self._publish())]

    def hang_up(self, session: DeviceSession) -> None:
        for client_id, known in list(self._sessions.items()):
            if known is session:
                del self._sessions[client_id]

    def _forget(self, client_id: str) -> None:
        """The device ended this client's session (idle, evicted): its next request is new."""
        if (session := self._sessions.get(client_id)) is not None:
            self.hang_up(session)

    async def aclose(self) -> None:
        """A clean stop: sessions end (holds released), the retained status is cleared."""
        for session in self._sessions.values():
            self.device.close_session(session)
        self._sessions.clear()
        await cancel_and_wait(*self._tasks)
        if self._client is not None:
            with contextlib.suppress(aiomqtt.MqttError):
                await self._client.publish(self.topics.status, b"", qos=QOS, retain=True)
            with contextlib.suppress(aiomqtt.MqttError):
                await self._client.__aexit__(None, None, None)
            self._client = None

    async def _receive(self) -> None:
        assert self._client is not None
        async for message in self._client.messages:
            parts = message.topic.value.split("/")
            kind, client_id = parts[-2], parts[-1]
            payload = message.payload if isinstance(message.payload, bytes) else b""
            if kind == "client":
                if (session := self._sessions.pop(client_id, None)) is not None:
                    self.device.close_session(session)
            elif kind == "cmd":
                self._on_command(client_id, payload[: MAX_LINE_BYTES + 1])

    def _on_command(self, client_id: str, payload: bytes) -> None:
        session = self._sessions.get(client_id)
        if session is None:
            send = self._sender(client_id)
            session = self.device.open_session(
                send, greet=False, hang_up=lambda: self._forget(client_id)
            )
            if session is None:
                send(self.device.refusal())
                return
            self._sessions[client_id] = session
        reply, fatal = self.device.handle(session, payload)
        session.send(reply)
        self.device.emit_event()
        if fatal:
            self.device.close_session(session)
            self._sessions.pop(client_id, None)

    def _sender(self, client_id: str) -> Callable[[str], None]:
        topic = self.topics.reply(client_id)

        def send(line: str) -> None:
            with contextlib.suppress(asyncio.QueueFull):  # a flooded bus loses replies, not us
                self._outbox.put_nowait((topic, line.encode("ascii"), False))

        return send

    async def _publish(self) -> None:
        assert self._client is not None
        while True:
            topic, payload, retain = await self._outbox.get()
            await self._client.publish(topic, payload, qos=QOS, retain=retain)
