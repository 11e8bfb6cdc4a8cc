"""The arbiter's lease: a row of `replica_leases`, taken and renewed on the database's clock.

Every statement compares ``expires_at`` with PostgreSQL's ``clock_timestamp()``, so the
replicas' own clocks never decide who holds the lease. A term starts with `acquire` (only a
lapsed or never-held lease is taken; its `epoch` grows by one) and lasts as long as `renew`
succeeds before ``expires_at``. `fence` checks, inside a transaction that writes, that the term
still holds the lease and takes the lease's advisory lock, shared, until that transaction ends
(`pg_try_advisory_xact_lock_shared`: it does not wait; held by a successor, the write is
fenced). A successor's `acquire` of a lapsed lease takes that lock exclusively first, so it
waits for the writes in flight: nothing of an old term is committed after a new term began. An
advisory lock rather than a lock on the row: the arbiter's writes then change nothing of the
row (a share lock on it is written to the row, and two at once make a multixact) and hold up
neither the renewals nor each other, and a standby's `acquire` of a live lease locks nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import text
from sqlalchemy.ext.asyncio import AsyncEngine, AsyncSession

from broker.outbox import Fenced

__all__ = ["Holder", "Lease"]

_ACQUIRE = text("""
INSERT INTO replica_leases AS l (name, holder, url, epoch, expires_at)
VALUES (:name, :me, :url, 1, clock_timestamp() + make_interval(secs => :ttl))
ON CONFLICT (name) DO UPDATE
SET holder = :me, url = :url, epoch = l.epoch + 1, expires_at = EXCLUDED.expires_at
WHERE l.expires_at <= clock_timestamp()
RETURNING epoch
""")
_RENEW = text("""
UPDATE replica_leases SET expires_at = clock_timestamp() + make_interval(secs => :ttl)
WHERE name = :name AND holder = :me AND epoch = :epoch AND expires_at > clock_timestamp()
RETURNING epoch
""")
_RELEASE = text("""
UPDATE replica_leases SET expires_at = clock_timestamp()
WHERE name = :name AND holder = :me AND epoch = :epoch
""")
_LOCK_SPACE = 1279870548  # the first key of the leases' advisory locks ("LIFT"); the second:
# hashtext(name)
_TAKE_OVER = text(f"SELECT pg_advisory_xact_lock({_LOCK_SPACE}, hashtext(:name))")
_LIVE = text("SELECT expires_at > clock_timestamp() FROM replica_leases WHERE name = :name")
_CURRENT = text("""
SELECT holder, url, epoch, expires_at, expires_at > clock_timestamp() AS live
FROM replica_leases WHERE name = :name
""")
_FENCE = text(f"""
SELECT 1 FROM replica_leases
WHERE name = :name AND holder = :me AND epoch = :epoch AND expires_at > clock_timestamp()
AND pg_try_advisory_xact_lock_shared({_LOCK_SPACE}, hashtext(:name))
""")


@dataclass(frozen=True, slots=True)
class Holder:
    holder: str
    url: str
    epoch: int
    expires_at: datetime
    live: bool  # not expired by the database's clock


class Lease:
    """The lease `name` (a site's), as replica `me` (reachable at `url`) sees it."""

    def __init__(self, engine: AsyncEngine, *, name: str, me: str, url: str, ttl_s: float):
        if engine.dialect.name != "postgresql":
            raise ValueError("broker replicas need PostgreSQL (BROKER_DATABASE__URL)")
        self._engine = engine
        self.name, self.me, self.url, self.ttl_s = name, me, url, ttl_s

    async def acquire(self) -> int | None:
        """Start a term if the lease is free: its epoch, else None."""
        params = {"name": self.name, "me": self.me, "url": self.url, "ttl": self.ttl_s}
        async with self._engine.begin() as connection:
            if (await connection.execute(_LIVE, params)).scalar_one_or_none():
                return None  # held: nothing locked, no write of its holder waits
            await connection.execute(_TAKE_OVER, params)  # the old term's writes end first
            return (await connection.execute(_ACQUIRE, params)).scalar_one_or_none()

    async def renew(self, epoch: int) -> bool:
        """Extend term `epoch` by the TTL from now; False if it is over (lapsed or taken)."""
        params = {"name": self.name, "me": self.me, "epoch": epoch, "ttl": self.ttl_s}
        async with self._engine.begin() as connection:
            return (await connection.execute(_RENEW, params)).scalar_one_or_none() is not None

    async def release(self, epoch: int) -> None:
        """End term `epoch` now, so that another replica may take over at once."""
        async with self._engine.begin() as connection:
            await connection.execute(_RELEASE, {"name": self.name, "me": self.me, "epoch": epoch})

    async def current(self) -> Holder | None:
        async with self._engine.connect() as connection:
            row = (await connection.execute(_CURRENT, {"name": self.name})).one_or_none()
        return None if row is None else Holder(*row)

    def fence(self, epoch: int) -> _Fence:
        return _Fence(self, epoch)


class _Fence:
    """`await fence(session)` in a writing transaction: raise `Fenced` unless term `epoch`
    still holds the lease; else its advisory lock stays held, shared, until the transaction
    ends."""

    sql = _FENCE.text  # for a statement that writes only while it yields a row

    def __init__(self, lease: Lease, epoch: int) -> None:
        self.params = {"name": lease.name, "me": lease.me, "epoch": epoch}
        self.over = f"replica {lease.me}: term {epoch} of {lease.name} is over"

    async def __call__(self, session: AsyncSession) -> None:
        if (await session.execute(_FENCE, self.params)).first() is None:
            raise Fenced(self.over)
