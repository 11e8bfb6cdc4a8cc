"""The MQTT adapter and the emulated MQTT device, against the real Mosquitto on 127.0.0.1:1883.

Every test uses its own topic prefix, so nothing here meets other users of the broker.
"""

from __future__ import annotations

import asyncio
import dataclasses
import uuid
from collections.abc import AsyncIterator

import aiomqtt
import pytest

from elevator_adapters.base import AdapterHealth
from elevator_adapters.emulator.device import DeviceOptions
from elevator_adapters.emulator.runner import Emulator
from elevator_adapters.exceptions import DeviceUnavailable, InvalidFloor
from elevator_adapters.factory import open_adapter
from elevator_adapters.mqtt import MqttAdapter, MqttTopics
from site_model import MqttAdapterSpec, Site
from tests.elevator_adapters.conftest import FAST, free_port, with_elevator
from tests.elevator_adapters.test_tcp_adapter import connected, until

pytestmark = pytest.mark.mqtt


@pytest.fixture
def mqtt_site(site: Site) -> Site:
    spec = MqttAdapterSpec(type="mqtt", device_id="E1", topic_prefix=f"t-{uuid.uuid4().hex[:10]}")
    return with_elevator(site, adapter=spec)


@pytest.fixture
async def mqtt_emulator(mqtt_site: Site) -> AsyncIterator[Emulator]:
    options = DeviceOptions(max_hold_s=2.0, idle_timeout_s=1.0)
    async with Emulator(mqtt_site, speedup=20.0, device_options=options) as emulator:
        yield emulator


@pytest.fixture
async def mqtt_adapter(mqtt_site: Site, mqtt_emulator: Emulator) -> AsyncIterator[MqttAdapter]:
    adapter = open_adapter(mqtt_site.elevator("E1"), options=FAST)
    assert isinstance(adapter, MqttAdapter)
    async with adapter:
        await until(adapter, connected)
        yield adapter


async def test_commands_over_mqtt(mqtt_emulator: Emulator, mqtt_adapter: MqttAdapter) -> None:
    device = mqtt_emulator.cars["E1"].device
    await mqtt_adapter.press_floor("3")
    await mqtt_adapter.hold_door()
    assert device.held and mqtt_adapter.state.door_held
    await mqtt_adapter.release_door()
    await mqtt_adapter.alarm()
    with pytest.raises(InvalidFloor):
        await mqtt_adapter.press_floor("9")
    assert [line for _, line in device.commands] == ["FLOOR 3", "KEEPOPEN", "CLOSE", "ALARM"]
    assert not device.held


async def test_device_restarted_while_holding_over_mqtt(
    mqtt_emulator: Emulator, mqtt_adapter: MqttAdapter
) -> None:
    bridge = mqtt_emulator.cars["E1"].mqtt
    assert bridge is not None
    await mqtt_adapter.hold_door()
    await bridge.aclose()
    assert not mqtt_emulator.cars["E1"].device.held
    await until(mqtt_adapter, lambda s: s.health is not AdapterHealth.CONNECTED)
    await bridge.start()
    await until(mqtt_adapter, lambda s: connected(s) and s.door_held)
    assert mqtt_emulator.cars["E1"].device.held  # re-asserted after the restart


async def test_a_vanished_client_loses_its_hold(mqtt_site: Site, mqtt_emulator: Emulator) -> None:
    spec = mqtt_site.elevator("E1").adapter
    assert isinstance(spec, MqttAdapterSpec)
    topics = MqttTopics(spec.topic_prefix, spec.device_id)
    async with aiomqtt.Client("127.0.0.1", 1883) as raw:
        await raw.subscribe(topics.reply("raw"), qos=1)
        for line in (b"1 HELLO 1", b"2 KEEPOPEN"):
            await raw.publish(topics.cmd("raw"), line, qos=1)
        async with asyncio.timeout(5):
            async for message in raw.messages:
                if message.payload == b"2 ACK held=1 expires_s=2":
                    break
        assert mqtt_emulator.cars["E1"].device.held
        await raw.publish(topics.client("raw"), b"OFFLINE", qos=1)  # what its Will says
        async with asyncio.timeout(5):
            while mqtt_emulator.cars["E1"].device.held:  # noqa: ASYNC110  (no event to wait on)
                await asyncio.sleep(0.02)


async def test_a_silent_client_is_timed_out(mqtt_site: Site, mqtt_emulator: Emulator) -> None:
    spec = mqtt_site.elevator("E1").adapter
    assert isinstance(spec, MqttAdapterSpec)
    topics = MqttTopics(spec.topic_prefix, spec.device_id)
    async with aiomqtt.Client("127.0.0.1", 1883) as raw:
        await raw.subscribe(topics.reply("quiet"), qos=1)
        for line in (b"1 HELLO 1", b"2 KEEPOPEN"):
            await raw.publish(topics.cmd("quiet"), line, qos=1)
        async with asyncio.timeout(5):
            async for message in raw.messages:
                if message.payload.startswith(b"* ERR IDLE_TIMEOUT"):  # type: ignore[union-attr]
                    break
    assert not mqtt_emulator.cars["E1"].device.held


async def test_device_never_online_is_unavailable(mqtt_site: Site) -> None:
    async with open_adapter(mqtt_site.elevator("E1"), options=FAST) as adapter:
        state = await until(adapter, lambda s: s.health is AdapterHealth.UNAVAILABLE)
        assert state.last_error
        with pytest.raises(DeviceUnavailable):
            await adapter.hold_door()


async def test_broker_unreachable_is_unavailable(mqtt_site: Site) -> None:
    spec = mqtt_site.elevator("E1").adapter
    assert isinstance(spec, MqttAdapterSpec)
    unreachable = dataclasses.replace(FAST)
    adapter = MqttAdapter(
        "E1", spec.model_copy(update={"port": free_port()}), ("0", "1"), options=unreachable
    )
    async with adapter:
        state = await until(adapter, lambda s: s.health is AdapterHealth.UNAVAILABLE)
        assert "MQTT broker" in (state.last_error or "")
