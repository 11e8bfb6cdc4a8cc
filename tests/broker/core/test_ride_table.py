"""`RideTable` answers as a plain dict read whole would, whatever is stored and removed."""

from __future__ import annotations

from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from broker.core.ride import Ride, RideState, new_ride
from broker.core.ride_table import RideTable

STATES = list(RideState)
ROBOTS = ["r0", "r1", "r2"]


def ride(ride_id: str, robot: str, state: RideState, at_hall: bool = False) -> Ride:
    base = new_ride(
        ride_id=ride_id, robot_id=robot, client_request_id=ride_id, origin="0",
        destination="2", footprint_m2=0.3, priority=0, at=0.0,
    )  # fmt: skip
    return replace(base, state=state, robot_at_hall=at_hall)


operations = st.lists(
    st.tuples(
        st.sampled_from(["set", "pop", "del"]),
        st.sampled_from([f"ride{i}" for i in range(6)]),
        st.sampled_from(ROBOTS),
        st.sampled_from(STATES),
        st.booleans(),
    ),
    max_size=60,
)


@settings(max_examples=300, deadline=None)
@given(operations)
def test_the_indexes_agree_with_reading_every_ride(
    ops: list[tuple[str, str, str, RideState]],
) -> None:
    table, plain = RideTable(), {}
    robot_of: dict[str, str] = {}
    for op, ride_id, robot, state, hall in ops:
        if op == "set":
            robot = robot_of.setdefault(ride_id, robot)  # a ride keeps its robot
            table[ride_id] = plain[ride_id] = ride(ride_id, robot, state, hall)
        elif ride_id in plain:
            if op == "pop":
                assert table.pop(ride_id) is plain.pop(ride_id)
            else:
                del table[ride_id], plain[ride_id]
            robot_of.pop(ride_id)
        else:
            assert table.pop(ride_id, None) is None
            with pytest.raises(KeyError):
                del table[ride_id]
        assert dict(table) == plain and list(table) == list(plain)
        for states in ([s] for s in STATES):
            assert table.in_states(*states) == [r for r in plain.values() if r.state in states]
            for hall in (False, True):
                assert table.in_states(*states, at_hall=hall) == [
                    r for r in plain.values() if r.state in states and r.robot_at_hall is hall
                ]
        aboard = (RideState.riding, RideState.arrived, RideState.alighting)
        assert table.in_states(*aboard) == [r for r in plain.values() if r.state in aboard]
        for robot in ROBOTS:
            assert table.of_robot(robot) == [r for r in plain.values() if r.robot_id == robot]


def test_a_ride_is_stored_under_its_own_id_and_the_dict_shortcuts_are_refused() -> None:
    table = RideTable()
    with pytest.raises(KeyError, match="stored as"):
        table["other"] = ride("ride0", "r0", RideState.queued)
    for refused in (lambda: table.update({}), table.clear, table.popitem,
                    lambda: table.setdefault("x", ride("x", "r0", RideState.queued))):  # fmt: skip
        with pytest.raises(TypeError, match="only by item assignment"):
            refused()
