"""Background tasks: stopped for sure, failures logged, crashed tasks restarted with backoff."""

from __future__ import annotations

import asyncio
import logging

import pytest

from fleet_tasks import Supervisor, TaskState, cancel_and_wait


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


async def test_a_task_that_had_failed_is_collected_and_its_error_logged(
    caplog: pytest.LogCaptureFixture,
) -> None:
    async def boom() -> None:
        raise RuntimeError("stopped anyway")

    failed = asyncio.create_task(boom(), name="boom")
    done = asyncio.create_task(asyncio.sleep(0))
    await asyncio.sleep(0.01)
    with caplog.at_level(logging.ERROR, logger="fleet_tasks"):
        await cancel_and_wait(failed, done, None)
    assert failed.done() and done.done()
    assert "task boom had failed: RuntimeError('stopped anyway')" in caplog.text


async def test_the_supervisor_restarts_a_crashed_task_with_backoff_and_reports_it(
    caplog: pytest.LogCaptureFixture,
) -> None:
    runs: list[int] = []
    third_run = asyncio.Event()

    async def flaky() -> None:
        runs.append(len(runs))
        if len(runs) < 3:
            raise ConnectionError(f"store down (run {len(runs)})")
        third_run.set()
        await asyncio.Event().wait()

    supervisor = Supervisor(backoff_initial_s=0.01, backoff_max_s=0.02)
    with caplog.at_level(logging.ERROR, logger="fleet_tasks"):
        supervisor.spawn("watch-E1", flaky)
        async with asyncio.timeout(5):
            await third_run.wait()
    status = supervisor.status()["watch-E1"]
    assert (status.state, status.restarts) == (TaskState.running, 2)
    assert status.last_error == "ConnectionError: store down (run 2)"
    assert caplog.text.count("task watch-E1 failed; restarting") == 2
    await supervisor.aclose()


async def test_a_task_that_returns_is_done_and_names_are_unique() -> None:
    supervisor = Supervisor()

    async def once() -> None:
        return None

    supervisor.spawn("once", once)
    with pytest.raises(ValueError, match="supervised already"):
        supervisor.spawn("once", once)
    await asyncio.sleep(0.01)
    assert supervisor.status()["once"].state is TaskState.done
    await supervisor.aclose()
