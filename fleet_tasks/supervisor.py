"""`Supervisor`: the one keeper of a process's background tasks.

Each task is a coroutine factory. When the coroutine raises, the supervisor logs the error and
starts it again after a capped exponential backoff (doubling from `backoff_initial_s` up to
`backoff_max_s`, reset once a run has lasted `healthy_after_s`); when it returns, it is done.
`status()` tells, for each task, whether it is running, waiting to restart (with its last
error) or done: the broker's ``/readyz`` reports it. `aclose()` cancels every task for sure.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from enum import StrEnum

from fleet_tasks._cancel import cancel_and_wait

__all__ = ["Supervisor", "TaskState", "TaskStatus"]

log = logging.getLogger(__name__)


class TaskState(StrEnum):
    running = "running"
    restarting = "restarting"  # it failed and waits for its backoff
    done = "done"  # it returned


@dataclass(frozen=True, slots=True)
class TaskStatus:
    state: TaskState
    restarts: int
    last_error: str | None


class Supervisor:
    def __init__(
        self,
        *,
        backoff_initial_s: float = 0.1,
        backoff_max_s: float = 5.0,
        healthy_after_s: float = 10.0,
    ) -> None:
        self._initial, self._max, self._healthy = backoff_initial_s, backoff_max_s, healthy_after_s
        self._tasks: dict[str, asyncio.Task[None]] = {}
        self._status: dict[str, TaskStatus] = {}

    def spawn(self, name: str, factory: Callable[[], Awaitable[None]]) -> None:
        """Run `factory()` under supervision as task `name` (unique)."""
        if name in self._tasks:
            raise ValueError(f"a task named {name!r} is supervised already")
        self._status[name] = TaskStatus(TaskState.running, 0, None)
        self._tasks[name] = asyncio.create_task(self._keep(name, factory), name=name)

    def status(self) -> dict[str, TaskStatus]:
        return dict(self._status)

    async def aclose(self) -> None:
        await cancel_and_wait(*self._tasks.values())
        self._tasks.clear()

    async def _keep(self, name: str, factory: Callable[[], Awaitable[None]]) -> None:
        delay, restarts = self._initial, 0
        while True:
            started = time.monotonic()
            try:
                await factory()
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                if time.monotonic() - started >= self._healthy:
                    delay = self._initial
                restarts += 1
                error = f"{type(exc).__name__}: {exc}"
                self._status[name] = TaskStatus(TaskState.restarting, restarts, error)
                log.exception("task %s failed; restarting in %.1f s", name, delay)
                await asyncio.sleep(delay)
                delay = min(self._max, delay * 2)
                self._status[name] = TaskStatus(TaskState.running, restarts, error)
            else:
                self._status[name] = TaskStatus(TaskState.done, restarts, None)
                return
