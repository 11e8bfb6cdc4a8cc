"""`NullAdapter`: a car without a button device (site adapter ``type: none``)."""

from __future__ import annotations

import dataclasses
from collections.abc import AsyncIterator

from elevator_adapters._broadcast import StateHub
from elevator_adapters.base import (
    AdapterHealth,
    Capabilities,
    DeviceState,
    ElevatorAdapter,
)
from elevator_adapters.exceptions import AdapterClosed, DeviceUnavailable

__all__ = ["NullAdapter"]


class NullAdapter(ElevatorAdapter):
    """Always ``unavailable``; every command raises `DeviceUnavailable`."""

    def __init__(self, elevator_id: str) -> None:
        self.elevator_id = elevator_id
        self.capabilities = Capabilities(floor_feedback=False, door_feedback=False, max_hold_s=0.0)
        initial = DeviceState.initial(AdapterHealth.UNAVAILABLE)
        self._hub = StateHub(dataclasses.replace(initial, last_error="no button device is fitted"))

    def start(self) -> None:
        pass

    def _refuse(self) -> DeviceUnavailable:
        if self._hub.state.health is AdapterHealth.CLOSED:
            return AdapterClosed(f"{self.elevator_id}: adapter closed")
        return DeviceUnavailable(f"{self.elevator_id}: no button device is fitted")

    async def press_floor(self, floor: str) -> None:
        raise self._refuse()

    async def hold_door(self) -> None:
        raise self._refuse()

    async def release_door(self) -> None:
        raise self._refuse()

    async def alarm(self) -> None:
        raise self._refuse()

    @property
    def state(self) -> DeviceState:
        return self._hub.state

    def changes(self) -> AsyncIterator[DeviceState]:
        return self._hub.subscribe()

    async def aclose(self) -> None:
        self._hub.update(health=AdapterHealth.CLOSED)
        self._hub.close()
