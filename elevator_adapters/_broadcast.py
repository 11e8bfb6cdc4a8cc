"""State fan-out for `ElevatorAdapter.changes()`: several consumers, none can block the adapter."""

from __future__ import annotations

import asyncio
import dataclasses
import time
import weakref
from collections import deque
from typing import Any

from elevator_adapters.base import AdapterHealth, DeviceState

__all__ = ["StateHub"]

_BACKLOG = 64  # a consumer this far behind loses the oldest states (the newest is kept)


class _Subscription:
    def __init__(self) -> None:
        self._queue: deque[DeviceState] = deque(maxlen=_BACKLOG)
        self._wakeup = asyncio.Event()
        self._ended = False

    def push(self, state: DeviceState) -> None:
        self._queue.append(state)
        self._wakeup.set()

    def end(self) -> None:
        self._ended = True
        self._wakeup.set()

    def __aiter__(self) -> _Subscription:
        return self

    async def __anext__(self) -> DeviceState:
        while not self._queue:
            if self._ended:
                raise StopAsyncIteration
            self._wakeup.clear()
            await self._wakeup.wait()
        return self._queue.popleft()

    async def aclose(self) -> None:
        self._ended = True
        self._queue.clear()


class StateHub:
    """Holds the current `DeviceState`; `update` publishes a new one when anything changed."""

    def __init__(self, initial: DeviceState) -> None:
        self._state = initial
        self._subscribers: weakref.WeakSet[_Subscription] = weakref.WeakSet()

    @property
    def state(self) -> DeviceState:
        return self._state

    def update(self, **changes: Any) -> None:
        new = dataclasses.replace(self._state, **changes)
        if new.health is not self._state.health:
            new = dataclasses.replace(new, since=time.monotonic())
        if new != self._state:
            self._state = new
            for subscriber in list(self._subscribers):
                subscriber.push(new)

    def subscribe(self) -> _Subscription:
        subscription = _Subscription()
        if self._state.health is AdapterHealth.CLOSED:
            subscription.end()
        else:
            self._subscribers.add(subscription)
        return subscription

    def close(self) -> None:
        for subscriber in list(self._subscribers):
            subscriber.end()
        self._subscribers.clear()
