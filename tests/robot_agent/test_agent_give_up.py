"""A ride the agent gives up at the door says what the robot saw: the door as its detector read
it, where it stood, and what the broker said (the reason goes to the broker's ride history and
to operators)."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import pytest

from robot_agent import procedure as proc
from robot_agent.agent import Agent, Bounds, GaveUp, _Ride
from robot_agent.procedure import Instruction


@dataclass
class View:
    id: str = "ride-1"
    state: str = "boarding"
    instruction: str = Instruction.enter  # the link's views carry the enum
    elevator_id: str | None = "E1"
    destination: str = "2"
    target: str | None = None
    updated_at: datetime = datetime(2026, 1, 1, tzinfo=UTC)


@dataclass
class Sight:
    open: bool
    ajar: bool | None
    crowded: bool = False


class Body:
    def __init__(self, sight: Sight | None, at: str | None) -> None:
        self.sight, self.at_waypoint = sight, at

    def door(self, elevator_id: str) -> Sight | None:
        return self.sight if elevator_id == "E1" else None


def entering(view: View) -> _Ride:
    procedure = proc.RideProcedure(proc.Phase.entering)
    return _Ride(view, procedure, phase_since=0.0, waiting_since=0.0, pending=object())  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("sight", "at", "view", "said"),
    [
        (Sight(False, False), "E1_out", View(),
         "E1: the door closed, at E1_out; the broker says 'enter', ride boarding"),
        (Sight(False, None), "E1_out", View(),
         "E1: the door partly open, at E1_out; the broker says 'enter', ride boarding"),
        (None, "E2_out", View(),
         "E1: the door none in view, at E2_out; the broker says 'enter', ride boarding"),
        (None, None, View(elevator_id=None, instruction=Instruction.wait_at_hall, state="queued"),
         "no car: the door none in view, at None; the broker says 'wait_at_hall', ride queued"),
    ],
)  # fmt: skip
async def test_the_door_give_up_says_what_the_robot_saw(
    sight: Sight | None, at: str | None, view: View, said: str
) -> None:
    body: Any = Body(sight, at)
    agent = Agent("amr-1", broker=None, body=body, clock=None, bounds=Bounds(door_wait_s=5))  # type: ignore[arg-type]
    ride = entering(view)
    await agent._bounds(ride, now=4.0)  # within the bound: it waits on
    with pytest.raises(GaveUp) as gave_up:
        await agent._bounds(ride, now=5.5)
    assert str(gave_up.value) == f"door not seen open in 5 s ({said})"
