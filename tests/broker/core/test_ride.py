from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from broker.core.errors import IllegalTransition
from broker.core.ride import (
    TERMINAL,
    TRANSITIONS,
    Ride,
    RideEvent,
    RideState,
    advance,
    can,
    new_ride,
    replay,
)


def _ride() -> Ride:
    return new_ride(
        ride_id="r1",
        robot_id="robot-1",
        client_request_id="c1",
        origin="2",
        destination="0",
        footprint_m2=0.5,
        priority=0,
        at=0.0,
    )


HAPPY = [
    RideEvent.accept,
    RideEvent.assign,
    RideEvent.call_car,
    RideEvent.board,
    RideEvent.depart,
    RideEvent.stay_in_car,
    RideEvent.arrive,
    RideEvent.alight,
    RideEvent.complete,
]


def test_happy_path_walks_the_design_lifecycle() -> None:
    ride = _ride()
    states = [ride.state]
    for i, event in enumerate(HAPPY, start=1):
        ride = advance(ride, event, at=float(i), actor="broker", cause=str(event))
        states.append(ride.state)
    assert states == [
        RideState.requested,
        RideState.queued,
        RideState.assigned,
        RideState.car_called,
        RideState.boarding,
        RideState.riding,
        RideState.riding,
        RideState.arrived,
        RideState.alighting,
        RideState.completed,
    ]
    assert ride.terminal
    assert [t.seq for t in ride.history] == list(range(len(HAPPY) + 1))
    assert ride.history[-1].at == float(len(HAPPY))


def test_illegal_transition_names_state_and_event() -> None:
    ride = _ride()
    with pytest.raises(IllegalTransition, match="is requested: event 'arrive'"):
        advance(ride, RideEvent.arrive, at=1.0, actor="broker", cause="x")


def test_terminal_states_accept_no_event() -> None:
    for state in TERMINAL:
        assert not any((state, event) in TRANSITIONS for event in RideEvent)


def test_a_robot_in_the_car_cannot_be_cancelled_out_of_it() -> None:
    for state in (RideState.riding, RideState.arrived, RideState.alighting):
        assert (state, RideEvent.cancel) not in TRANSITIONS
        assert state.robot_in_car


def test_fail_records_its_reason() -> None:
    ride = advance(_ride(), RideEvent.fail, at=1.0, actor="broker", cause="no car")
    assert ride.state is RideState.failed
    assert ride.failure_reason == "no car"


@given(st.lists(st.sampled_from(list(RideEvent)), max_size=40))
def test_history_replays_to_the_current_state(events: list[RideEvent]) -> None:
    ride = _ride()
    for i, event in enumerate(events):
        if can(ride, event):
            ride = advance(ride, event, at=float(i), actor="a", cause="c")
        else:
            with pytest.raises(IllegalTransition):
                advance(ride, event, at=float(i), actor="a", cause="c")
    assert replay(ride.history) is ride.state


def test_replay_rejects_a_forged_history() -> None:
    ride = advance(_ride(), RideEvent.accept, at=1.0, actor="a", cause="c")
    forged = (
        *ride.history[:1],
        ride.history[1].__class__(
            1, RideState.requested, RideState.riding, RideEvent.accept, 1.0, "a", "c"
        ),
    )
    with pytest.raises(IllegalTransition):
        replay(forged)
