from __future__ import annotations

import asyncio

from elevator_adapters.tasks import cancel_and_wait


async def test_a_task_that_swallowed_its_cancellation_is_still_stopped() -> None:
    """What Python 3.11's wait_for can do inside aiomqtt: the first cancel is lost."""
    swallowed = asyncio.Event()

    async def stubborn() -> None:
        try:
            await asyncio.sleep(3600)
        except asyncio.CancelledError:
            swallowed.set()  # carries on, as after a swallowed cancellation
        await asyncio.Event().wait()  # its next await: a plain cancel() was already spent

    task = asyncio.create_task(stubborn())
    await asyncio.sleep(0)
    async with asyncio.timeout(5):
        await cancel_and_wait(task, retry_s=0.05)
    assert swallowed.is_set()
    assert task.cancelled()


async def test_failed_and_finished_tasks_are_collected_quietly() -> None:
    async def boom() -> None:
        raise RuntimeError("stopped anyway")

    failed = asyncio.create_task(boom())
    done = asyncio.create_task(asyncio.sleep(0))
    await asyncio.sleep(0.01)
    await cancel_and_wait(failed, done, None)
    assert failed.done() and done.done()
