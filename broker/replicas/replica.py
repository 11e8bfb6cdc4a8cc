"""One replica's life: standby until it takes the lease, then arbiter until it steps down.

`Replica.run` renews (or tries to take) the lease every `renew_s`, each database call bounded
by `renew_s`. A term starts (`start_term(epoch)`: the engine on the database, the adapters,
the zenoh queryables) once the lease is taken, and ends (`Term.stop`) when a renewal is refused
or, by the watchdog, when no renewal succeeded for ``lease_ttl_s - 2 renew_s`` by this
process's monotonic clock, measured from when the last successful renewal was *sent*: the
database set that renewal's expiry later than that, so the term has ended before the lease
can expire and any other replica take it (fencing by time; it assumes the two clocks' rates
differ by less than the margin). The ride writes of a term are also fenced by its epoch
(`Lease.fence`).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable, Coroutine
from typing import Any, Protocol, TypeVar

from sqlalchemy.exc import SQLAlchemyError

from broker.config import ReplicaSettings
from broker.replicas.lease import Holder, Lease

__all__ = ["Replica", "Term"]

log = logging.getLogger(__name__)

T = TypeVar("T")


class Term(Protocol):
    async def stop(self) -> None:
        """Stop driving the cars at once (nothing more is sent to a device)."""


class Replica:
    def __init__(
        self,
        *,
        lease: Lease,
        settings: ReplicaSettings,
        start_term: Callable[[int], Awaitable[Term]],
    ) -> None:
        self._lease, self._settings, self._start_term = lease, settings, start_term
        self.hold_s = settings.lease_ttl_s - 2 * settings.renew_s  # a term outlives no renewal
        self.epoch: int | None = None  # the term this replica is the arbiter of
        self.arbiter: Holder | None = None  # the lease as last read
        self.last_error: str | None = None
        self.terms = 0  # terms begun
        self._term: Term | None = None
        self._renewed = -float("inf")  # monotonic time the last successful renewal was sent

    @property
    def id(self) -> str:
        return self._lease.me

    @property
    def is_arbiter(self) -> bool:
        return self._term is not None

    @property
    def arbiter_url(self) -> str | None:
        """Where the arbiter is, if another replica holds a live lease."""
        holder = self.arbiter
        if holder is None or not holder.live or holder.holder == self.id:
            return None
        return holder.url

    def status(self) -> dict[str, Any]:
        holder = self.arbiter
        return {
            "id": self.id,
            "role": "arbiter" if self.is_arbiter else "standby",
            "epoch": self.epoch,
            "renewed_s_ago": round(time.monotonic() - self._renewed, 3)
            if self.is_arbiter
            else None,
            "arbiter": None
            if holder is None or not holder.live
            else {"id": holder.holder, "url": holder.url, "epoch": holder.epoch},
            "last_error": self.last_error,
        }

    async def run(self) -> None:
        """Until cancelled; a term still running then ends and its lease is released."""
        watchdog = asyncio.create_task(self._watchdog(), name="replica-watchdog")
        try:
            while True:
                await self._round()
                await asyncio.sleep(self._settings.renew_s)
        finally:
            watchdog.cancel()
            epoch = self.epoch
            if self._term is not None:
                await self._end("the replica stops")
            if epoch is not None:
                try:
                    await self._bounded(self._lease.release(epoch))
                except (TimeoutError, SQLAlchemyError, OSError) as exc:
                    log.warning("lease not released (it lapses by itself): %s", exc)

    async def _round(self) -> None:
        sent = time.monotonic()
        try:
            if self.epoch is None:
                epoch = await self._bounded(self._lease.acquire())
                if epoch is not None:
                    self._renewed = sent
                    await self._begin(epoch)
            elif await self._bounded(self._lease.renew(self.epoch)):
                self._renewed = sent
            else:
                await self._end("the lease was lost")
            self.arbiter = await self._bounded(self._lease.current())
            self.last_error = None
        except (TimeoutError, SQLAlchemyError, OSError) as exc:
            self.arbiter = None  # not known now: forward nothing to a guess
            self.last_error = f"{type(exc).__name__}: {exc}".strip()
            log.warning("replica %s: lease: %s", self.id, self.last_error)

    async def _begin(self, epoch: int) -> None:
        self.epoch = epoch
        log.info("replica %s: arbiter, term %d", self.id, epoch)
        remaining = self._renewed + self.hold_s - time.monotonic()
        try:
            self._term = await asyncio.wait_for(self._start_term(epoch), remaining)
        except TimeoutError:
            self.epoch = None
            raise
        except Exception as exc:  # a term that cannot start: another replica may try
            self.epoch = None
            log.exception("replica %s: term %d did not start", self.id, epoch)
            self.last_error = f"term {epoch} did not start: {type(exc).__name__}: {exc}"
            await self._bounded(self._lease.release(epoch))
            return
        except BaseException:
            self.epoch = None
            raise
        self.terms += 1

    async def _end(self, why: str) -> None:
        term, self._term = self._term, None
        log.warning("replica %s: steps down from term %s: %s", self.id, self.epoch, why)
        self.epoch = None
        if term is not None:
            await term.stop()

    async def _watchdog(self) -> None:
        while True:
            await asyncio.sleep(0.05)
            if self._term is not None and time.monotonic() - self._renewed >= self.hold_s:
                await self._end(f"the lease was not renewed for {self.hold_s:g} s")

    async def _bounded(self, call: Coroutine[Any, Any, T]) -> T:
        return await asyncio.wait_for(call, self._settings.renew_s)
