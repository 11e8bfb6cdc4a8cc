"""The one control clock (broker and robot agent): monotonic seconds for control, wall time
only to save and show.

Leases, door holds, time-outs and the floor estimator's trip times all run on `Clock.now()`,
which never steps (an NTP correction moves wall time, not this). A ride's timestamps are
converted with `to_wall` when they are saved or shown, and with `from_wall` when a restarted
broker reads back what an earlier process saved.

`speedup` runs control time faster than real time, together with an emulator running at the
same speedup (tests, demo, benchmarks): `now()` advances `speedup` seconds per real second and
`sleep(s)` waits `s` control seconds.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

__all__ = ["Clock"]


class Clock:
    def __init__(
        self,
        *,
        speedup: float = 1.0,
        monotonic: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be positive, got {speedup}")
        self.speedup = speedup
        self._monotonic = monotonic
        self._origin = monotonic()
        self._wall_origin = wall()

    def now(self) -> float:
        """Control time in seconds: monotonic, scaled by `speedup`."""
        return self._origin + (self._monotonic() - self._origin) * self.speedup

    def to_wall(self, t: float) -> float:
        """Unix time of control time `t` (for saving and showing): when, in real time, control
        time reaches `t`, so that a time saved by a faster run is never in a later run's
        future."""
        return self._wall_origin + (t - self._origin) / self.speedup

    def from_wall(self, unix: float) -> float:
        """Control time of Unix time `unix` (a timestamp saved by this or an earlier run)."""
        return self._origin + (unix - self._wall_origin) * self.speedup

    async def sleep(self, seconds: float) -> None:
        """Wait `seconds` of control time."""
        await asyncio.sleep(seconds / self.speedup)
