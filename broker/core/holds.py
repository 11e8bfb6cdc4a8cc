"""Door holds: a union of holders with hard caps.

While a car stands at a stop, every ride boarding or alighting there may hold its door open.
The door is held while at least one holder's grant runs; a grant lasts at most
`request_s` (renewable), and no grant ever runs past `stop_total_s` after the stop began,
whatever the holders do. A new stop (the door closed and the car left) starts the total cap
anew. KONE caps a hold at 10 s hard; Open-RMF has no cap at all and users report cars held
forever by dead sessions.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class HoldCaps:
    request_s: float = 10.0
    stop_total_s: float = 60.0


@dataclass(slots=True)
class HoldBook:
    """The holds of one car at its current stop. Times are seconds on the dispatcher clock."""

    caps: HoldCaps
    stop_started_at: float | None = None
    grants: dict[str, float] = field(default_factory=dict)  # holder -> expires_at

    def begin_stop(self, now: float) -> None:
        self.stop_started_at = now
        self.grants.clear()

    @property
    def cap_at(self) -> float | None:
        if self.stop_started_at is None:
            return None
        return self.stop_started_at + self.caps.stop_total_s

    def request(self, holder: str, now: float) -> float | None:
        """Grant or renew `holder`'s hold; returns its expiry, or None once the cap is reached."""
        if self.stop_started_at is None:
            self.begin_stop(now)
        cap_at = self.cap_at
        assert cap_at is not None
        if now >= cap_at:
            self.grants.pop(holder, None)
            return None
        expires = min(now + self.caps.request_s, cap_at)
        self.grants[holder] = expires
        return expires

    def release(self, holder: str) -> None:
        self.grants.pop(holder, None)

    def expire(self, now: float) -> list[str]:
        """Drop the grants that ran out; returns their holders."""
        gone = [holder for holder, until in self.grants.items() if until <= now]
        for holder in gone:
            del self.grants[holder]
        return gone

    def held(self, now: float) -> bool:
        return any(until > now for until in self.grants.values())

    def end_stop(self) -> None:
        self.stop_started_at = None
        self.grants.clear()
