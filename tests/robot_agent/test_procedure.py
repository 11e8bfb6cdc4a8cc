"""The robot's ride procedure on its own: every phase, every instruction, every sighting."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given
from hypothesis import strategies as st

from robot_agent.procedure import (
    DriveTo,
    Instruction,
    ObservationKind,
    Observe,
    Output,
    Phase,
    Progress,
    ProgressReport,
    RideProcedure,
    RideView,
    Seen,
    TurnToDoor,
    Waypoint,
)

I = Instruction  # noqa: E741


def view(instruction: Instruction, state: str = "") -> RideView:
    return RideView(instruction, state or instruction.value)


def reports(output: Output) -> list:
    return list(output.reports)


def test_a_robot_not_at_the_hall_drives_there_and_says_so() -> None:
    p, out = RideProcedure.start(at_hall=False)
    assert (p.phase, out.actions) == (Phase.to_hall, (DriveTo(Waypoint.outside),))
    p, out = p.step(view(I.go_to_hall, "queued"), Seen())
    assert (p.phase, out) == (Phase.to_hall, Output())  # still driving
    p, out = p.step(view(I.go_to_hall, "queued"), Seen(arrived=True, door_open=False))
    assert p.phase is Phase.at_hall
    assert reports(out) == [ProgressReport(Progress.at_hall)]


def test_the_papers_ride_with_the_broker_in_the_middle() -> None:
    """Tables 2-3: wait, see the door open, enter, turn, ride (stay in at a stop on the way),
    and leave only when told to."""
    p, out = RideProcedure.start(at_hall=True)
    assert (p.phase, out) == (Phase.at_hall, Output())
    p, out = p.step(view(I.wait_at_hall, "car_called"), Seen(door_open=False))
    assert out == Output()
    p, out = p.step(view(I.wait_at_hall, "car_called"), Seen(door_open=True))  # step 3
    assert reports(out) == [Observe(ObservationKind.door_open)]
    p, out = p.step(view(I.enter), Seen(door_open=True))  # the broker holds it (step 4)
    assert (p.phase, out.actions) == (Phase.entering, (DriveTo(Waypoint.inside),))
    p, out = p.step(view(I.enter), Seen(door_open=True))
    assert out == Output()  # driving in
    p, out = p.step(view(I.enter), Seen(door_open=True, arrived=True))
    assert p.phase is Phase.inside
    assert out == Output(actions=(TurnToDoor(),), reports=(ProgressReport(Progress.entered),))
    ride = view(I.stay_in_car, "riding")
    p, out = p.step(ride, Seen(door_open=False))  # step 10
    assert reports(out) == [Observe(ObservationKind.door_closed)]
    p, out = p.step(ride, Seen(door_open=False))
    assert out == Output()  # reported once
    p, out = p.step(ride, Seen(door_open=True))  # a stop for people: the paper's robot left
    assert reports(out) == [Observe(ObservationKind.door_opening)]
    assert p.phase is Phase.inside  # ... this one stays
    p, out = p.step(ride, Seen(door_open=False))
    p, out = p.step(ride, Seen(door_open=True))
    assert reports(out) == [Observe(ObservationKind.door_opening)]
    p, out = p.step(view(I.exit, "alighting"), Seen(door_open=True))
    assert (p.phase, out.actions) == (Phase.exiting, (DriveTo(Waypoint.outside),))
    p, out = p.step(view(I.exit, "alighting"), Seen(door_open=True, arrived=True))
    assert (p.phase, reports(out)) == (Phase.out, [ProgressReport(Progress.exited)])
    p, out = p.step(view(I.done, "completed"), Seen())
    assert (p.phase, p.stranded, out) == (Phase.over, False, Output())


def test_a_height_sensor_reports_the_displacement_of_each_trip_before_the_opening() -> None:
    p = RideProcedure(Phase.inside, door_open=True)
    ride = view(I.stay_in_car, "riding")
    p, out = p.step(ride, Seen(door_open=False, height_m=100.0))
    assert reports(out) == [Observe(ObservationKind.door_closed)]
    p, out = p.step(ride, Seen(door_open=True, height_m=93.0))
    assert reports(out) == [
        Observe(ObservationKind.displacement, -7.0),
        Observe(ObservationKind.door_opening),
    ]


def test_a_door_already_open_is_reported_again_when_the_ride_changes() -> None:
    """The car stands open at the robot's floor before the broker assigned it: the sighting is
    sent again once the ride is car_called (the broker ignores it before)."""
    p = RideProcedure(Phase.at_hall)
    p, out = p.step(view(I.wait_at_hall, "queued"), Seen(door_open=True))
    assert reports(out) == [Observe(ObservationKind.door_open)]
    p, out = p.step(view(I.wait_at_hall, "queued"), Seen(door_open=True))
    assert out == Output()
    p, out = p.step(view(I.wait_at_hall, "car_called"), Seen(door_open=True))
    assert reports(out) == [Observe(ObservationKind.door_open)]


def test_a_crowded_car_is_reported_once_per_state_and_not_entered() -> None:
    p = RideProcedure(Phase.at_hall)
    p, out = p.step(view(I.enter, "boarding"), Seen(door_open=True, crowded=True))
    assert (p.phase, reports(out)) == (Phase.at_hall, [ProgressReport(Progress.crowded)])
    p, out = p.step(view(I.enter, "boarding"), Seen(door_open=True, crowded=True))
    assert (p.phase, out.actions) == (Phase.entering, (DriveTo(Waypoint.inside),))


def test_a_late_view_while_inside_keeps_the_door_change_for_the_next_one() -> None:
    """Entered, but the ride still reads `enter`: the door closing is not lost."""
    p = RideProcedure(Phase.inside, door_open=True)
    p, out = p.step(view(I.enter, "boarding"), Seen(door_open=False))
    assert out == Output()
    p, out = p.step(view(I.stay_in_car, "riding"), Seen(door_open=False))
    assert reports(out) == [Observe(ObservationKind.door_closed)]


@pytest.mark.parametrize("phase", [Phase.entering, Phase.inside])
def test_an_abort_in_the_car_leaves_the_robot_stranded_not_driving_out(phase) -> None:
    p, out = RideProcedure(phase, door_open=True).step(view(I.abort, "expired"), Seen())
    assert (p.phase, p.stranded, out) == (Phase.over, True, Output())


@pytest.mark.parametrize("phase", [Phase.to_hall, Phase.at_hall, Phase.out])
def test_an_abort_outside_the_car_just_ends(phase) -> None:
    p, out = RideProcedure(phase).step(view(I.abort, "cancelled"), Seen())
    assert (p.phase, p.stranded, out) == (Phase.over, False, Output())


def test_over_is_final() -> None:
    p = RideProcedure(Phase.over)
    for instruction in Instruction:
        assert p.step(view(instruction), Seen(door_open=True, arrived=True)) == (p, Output())


seens = st.builds(
    Seen,
    door_open=st.sampled_from([None, True, False]),
    arrived=st.booleans(),
    crowded=st.booleans(),
    height_m=st.sampled_from([None, 0.0, 3.5]),
)
views = st.builds(
    RideView, instruction=st.sampled_from(list(Instruction)), state=st.sampled_from(["a", "b"])
)


@given(steps=st.lists(st.tuples(views, seens), max_size=40))
def test_the_robot_never_leaves_the_car_unless_told_to_exit(steps) -> None:
    """Whatever the broker says and the robot sees: it drives out of the car only on `exit`,
    reports `exited` only after driving out, and `entered` only after driving in on `enter`."""
    p, _ = RideProcedure.start(at_hall=True)
    last_drive: tuple[Waypoint, Instruction] | None = None
    for ride, seen in steps:
        before = p.phase
        p, out = p.step(ride, seen)
        for action in out.actions:
            if isinstance(action, DriveTo):
                last_drive = (action.waypoint, ride.instruction)
                if before in (Phase.entering, Phase.inside):
                    assert action == DriveTo(Waypoint.outside)
                    assert ride.instruction is I.exit
        for report in out.reports:
            if report == ProgressReport(Progress.exited):
                assert last_drive == (Waypoint.outside, I.exit)
                assert seen.arrived
            if report == ProgressReport(Progress.entered):
                assert last_drive == (Waypoint.inside, I.enter)
                assert seen.arrived


def test_every_phase_and_instruction_has_an_answer() -> None:
    """Exhaustively: no (phase, instruction, door) pair raises, and only the documented
    phases follow."""
    allowed = {
        Phase.to_hall: {Phase.to_hall, Phase.at_hall, Phase.over},
        Phase.at_hall: {Phase.at_hall, Phase.entering, Phase.over},
        Phase.entering: {Phase.entering, Phase.inside, Phase.over},
        Phase.inside: {Phase.inside, Phase.exiting, Phase.over},
        Phase.exiting: {Phase.exiting, Phase.out, Phase.over},
        Phase.out: {Phase.out, Phase.over},
        Phase.over: {Phase.over},
    }
    for phase, instruction, door, was, arrived in itertools.product(
        Phase, Instruction, [None, True, False], [None, True, False], [True, False]
    ):
        p, _ = RideProcedure(phase, door_open=was).step(
            view(instruction), Seen(door_open=door, arrived=arrived)
        )
        assert p.phase in allowed[phase], (phase, instruction, door, arrived)
