"""`MqttAdapter`: the same device protocol carried over an MQTT bus (aiomqtt, QoS 1).

Topics, under the site's ``topic_prefix`` and the device's ``device_id``
(see ``docs/device-protocol.md``, "MQTT binding")::

    <prefix>/<device>/status             device -> all, retained: its HELLO line while up;
                                         "OFFLINE" (its Last Will) or empty when gone
    <prefix>/<device>/cmd/<client>       client -> device: request lines
    <prefix>/<device>/reply/<client>     device -> client: replies and EVENT lines
    <prefix>/<device>/client/<client>    client -> device: "OFFLINE" (client's Last Will, and
                                         on a clean close): the device drops its holds

Each payload is one protocol line without its LF. A new HELLO on ``status`` means the device
restarted: the adapter handshakes again and re-asserts its hold.
"""

from __future__ import annotations

import asyncio
import contextlib
import uuid

import aiomqtt

from elevator_adapters.base import AdapterOptions
from elevator_adapters.client import ProtocolClient
from elevator_adapters.exceptions import ConnectionLost, DeviceUnavailable, ProtocolError
from elevator_adapters.link import Link
from elevator_adapters.protocol import LineError, decode_line
from fleet_tasks import cancel_and_wait
from site_model import MqttAdapterSpec

__all__ = ["MqttAdapter", "MqttTopics"]

QOS = 1
OFFLINE = "OFFLINE"


class MqttTopics:
    def __init__(self, prefix: str, device_id: str) -> None:
        self.base = f"{prefix.rstrip('/')}/{device_id}"
        self.status = f"{self.base}/status"

    def cmd(self, client: str) -> str:
        return f"{self.base}/cmd/{client}"

    def reply(self, client: str) -> str:
        return f"{self.base}/reply/{client}"

    def client(self, client: str) -> str:
        return f"{self.base}/client/{client}"


class _MqttLink(Link):
    def __init__(self, client: aiomqtt.Client, topics: MqttTopics, client_id: str) -> None:
        self._client, self._topics, self._id = client, topics, client_id
        self._inbox: asyncio.Queue[str | BaseException] = asyncio.Queue()
        self._greeted = False
        self._pump = asyncio.create_task(self._pump_messages())

    async def _pump_messages(self) -> None:
        try:
            async for message in self._client.messages:
                payload = message.payload if isinstance(message.payload, bytes) else b""
                if message.topic.matches(self._topics.status):
                    if not payload or payload == OFFLINE.encode():
                        self._inbox.put_nowait(ConnectionLost("the device went offline"))
                        continue
                    if self._greeted:
                        self._inbox.put_nowait(ConnectionLost("the device restarted"))
                        continue
                    self._greeted = True
                self._inbox.put_nowait(self._decode(payload))
        except aiomqtt.MqttError as exc:
            self._inbox.put_nowait(ConnectionLost(f"MQTT connection lost: {exc}"))

    @staticmethod
    def _decode(payload: bytes) -> str | BaseException:
        try:
            return decode_line(payload)
        except LineError as exc:
            return ProtocolError(f"the device sent a bad line: {exc}")

    async def send(self, line: str) -> None:
        try:
            await self._client.publish(self._topics.cmd(self._id), line.encode("ascii"), qos=QOS)
        except aiomqtt.MqttError as exc:
            raise ConnectionLost(f"MQTT publish failed: {exc}") from exc

    async def receive(self) -> str:
        item = await self._inbox.get()
        if isinstance(item, BaseException):
            raise item
        return item

    async def close(self) -> None:
        await cancel_and_wait(self._pump)
        with contextlib.suppress(aiomqtt.MqttError):
            await self._client.publish(self._topics.client(self._id), OFFLINE.encode(), qos=QOS)
        with contextlib.suppress(aiomqtt.MqttError):
            await self._client.__aexit__(None, None, None)


class MqttAdapter(ProtocolClient):
    """A button device reached through an MQTT broker (site adapter ``type: mqtt``)."""

    def __init__(
        self,
        elevator_id: str,
        spec: MqttAdapterSpec,
        floors: tuple[str, ...],
        *,
        feedback: bool = False,
        options: AdapterOptions | None = None,
    ) -> None:
        options = options or AdapterOptions()
        super().__init__(elevator_id, floors, feedback=feedback, options=options)
        self.spec = spec
        self.topics = MqttTopics(spec.topic_prefix, spec.device_id)
        self.client_id = options.mqtt_client_id or f"{options.client_name}-{uuid.uuid4().hex[:12]}"

    async def _open_link(self) -> Link:
        will = aiomqtt.Will(self.topics.client(self.client_id), OFFLINE, qos=QOS)
        client = aiomqtt.Client(
            self.spec.host,
            self.spec.port,
            identifier=self.client_id,
            will=will,
            timeout=self.options.connect_timeout_s,
            keepalive=max(1, int(self.options.keepalive_s * 3)),
        )
        entering = asyncio.ensure_future(client.__aenter__())
        try:
            await asyncio.shield(entering)  # see _discard: a connect is never cut half-way
            await client.subscribe(
                [(self.topics.reply(self.client_id), QOS), (self.topics.status, QOS)]
            )
        except BaseException as exc:
            await self._discard(client, entering)
            if isinstance(exc, aiomqtt.MqttError):
                where = f"{self.spec.host}:{self.spec.port}"
                raise DeviceUnavailable(f"MQTT broker {where}: {exc}") from exc
            raise
        return _MqttLink(client, self.topics, self.client_id)

    @staticmethod
    async def _discard(client: aiomqtt.Client, entering: asyncio.Future[aiomqtt.Client]) -> None:
        """Close a client whatever its connect attempt is doing, so none of its tasks outlive it.

        aiomqtt connects in an executor thread that cannot be cancelled; cut off, it would
        still connect later and leave its loop task running. So wait for the attempt (bounded
        by the client's own timeout), then disconnect.
        """
        await asyncio.wait([entering])
        if not entering.cancelled() and entering.exception() is None:
            with contextlib.suppress(aiomqtt.MqttError):
                await client.__aexit__(None, None, None)
