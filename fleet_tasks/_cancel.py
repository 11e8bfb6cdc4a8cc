"""Stopping background tasks for sure.

In Python 3.11 `asyncio.wait_for` can swallow a cancellation that arrives just as the operation
it waits for completes (CPython gh-86296, fixed in 3.12). aiomqtt waits for every round trip to
the MQTT broker that way, so a task cancelled during a publish may carry on to its next await
and never end: a clean stop would then hang. `cancel_and_wait` cancels again until every task
has ended; our own code waits with `asyncio.timeout`, which has no such gap.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

__all__ = ["cancel_and_wait"]

log = logging.getLogger(__name__)


async def cancel_and_wait(*tasks: asyncio.Task[Any] | None, retry_s: float = 0.2) -> None:
    """Cancel the tasks and wait until all have ended, cancelling again those that carry on.
    A task that had failed before it was cancelled has its exception logged, not lost."""
    given = [task for task in tasks if task is not None]
    pending = {task for task in given if not task.done()}
    while pending:
        for running in pending:
            running.cancel()
        _, pending = await asyncio.wait(pending, timeout=retry_s)
    for task in given:
        if not task.cancelled() and task.exception() is not None:
            log.error("task %s had failed: %r", task.get_name(), task.exception())
