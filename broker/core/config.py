"""How the dispatcher dispatches: its policy, caps and time-outs."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from broker.core.holds import HoldCaps


class Policy(StrEnum):
    """How rides are given places in a car's stop plan (see `planner`)."""

    shared = "shared"  # rides going the same way share a car, each delayed `max_delay_s` at most
    fcfs_exclusive = "fcfs_exclusive"  # Open-RMF's baseline: one ride at a time, in order


@dataclass(frozen=True, slots=True)
class DispatchConfig:
    policy: Policy = Policy.shared
    holds: HoldCaps = field(default_factory=HoldCaps)
    lease_ttl_s: float = 10.0
    ageing_per_s: float = 0.05
    max_delay_s: float = 90.0
    queue_timeout_s: float = 600.0
    call_timeout_s: float = 240.0
    arrival_confidence: float = 0.99
    repress_s: float = 10.0  # press the awaited floor again while the car has not come
    crowded_avoid_s: float = 60.0  # a ride that found a car crowded is not given it again soon
    transfer_s: float = 8.0
    assign_tries: int = 16  # waiting rides searched per input, in rank order; more wait a tick
    # the planning horizon: a car's plan holds at most this many rides; the others wait in the
    # queue (the insertion search is cubic in the plan's length, and a plan hours deep promises
    # nothing anyway)
    max_plan_rides: int = 16
