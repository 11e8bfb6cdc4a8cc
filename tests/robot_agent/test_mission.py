"""Mission files: the examples valid and expanded into legs; every mistake named by its step
and field; rides in the nearest commandable elevator serving both floors."""

from __future__ import annotations

from itertools import islice
from pathlib import Path
from typing import Any

import pytest

from robot_agent.errors import MissionError
from robot_agent.mission import (
    Drive,
    Ride,
    Wait,
    iter_legs,
    load_mission,
    parse_mission,
    plan_legs,
)
from site_model import Site

MISSIONS = Path(__file__).resolve().parents[2] / "examples" / "paper-building" / "missions"
START = {"start_at": {"floor": "1", "waypoint": "WP-OFFICE"}}


def doc(*steps: dict[str, Any]) -> dict[str, Any]:
    return {"format": "fleet-elevator-broker/mission", "version": 1, "steps": [START, *steps]}


def test_the_table_5_mission(site: Site) -> None:
    mission = load_mission(MISSIONS / "table5.yaml", site)
    assert mission.robot == "R1"
    assert plan_legs(site, mission) == [
        Drive("0", "WP-E1"),
        Ride("0", "2", ("E1",)),
        Drive("2", "WP-LAB1"),
        Wait(10.0),
        Drive("2", "WP-E1"),
        Ride("2", "0", ("E1",)),
        Drive("0", "WP-OFFICE"),
    ]


def test_the_patrol_repeats_from_where_it_ended(site: Site) -> None:
    mission = load_mission(MISSIONS / "patrol.yaml", site)
    legs = plan_legs(site, mission)
    one_pass = [
        Drive("1", "WP-LAB1"),
        Drive("1", "WP-LAB2"),
        Drive("1", "WP-E1"),
        Ride("1", "2", ("E1",)),
        Drive("2", "WP-LAB2"),
        Wait(5.0),
        Drive("2", "WP-E1"),
        Ride("2", "3", ("E1",)),
        Ride("3", "1", ("E1",)),  # already at floor 3's hall: no drive to it
        Drive("1", "WP-OFFICE"),
    ]
    assert legs == one_pass * 3


def test_forever(site: Site) -> None:
    there_and_back = ({"move_to": {"waypoint": "WP-LAB1"}}, {"move_to": {"waypoint": "WP-OFFICE"}})
    mission = parse_mission(doc(*there_and_back, {"repeat": "forever"}), site)
    legs = list(islice(iter_legs(site, mission), 50))
    assert legs == [Drive("1", "WP-LAB1"), Drive("1", "WP-OFFICE")] * 25
    with pytest.raises(MissionError, match="repeats forever") as err:
        plan_legs(site, mission)
    assert (err.value.step, err.value.field) == (3, "repeat")


def test_a_mission_with_nothing_to_repeat_ends(site: Site) -> None:
    assert list(iter_legs(site, parse_mission(doc({"repeat": "forever"}), site))) == []
    # the second pass starts at LAB1, where the robot already is: nothing more to do
    once = parse_mission(doc({"move_to": {"waypoint": "WP-LAB1"}}, {"repeat": "forever"}), site)
    assert list(iter_legs(site, once)) == [Drive("1", "WP-LAB1")]


@pytest.mark.parametrize(
    ("steps", "message", "step", "field"),
    [
        (
            [{"move_to": {"waypoint": "WP-NOWHERE"}}],
            "waypoint 'WP-NOWHERE' is not on floor '1'",
            1,
            "move_to.waypoint",
        ),
        (
            [{"move_to": {"floor": "1"}}],
            "steps.1.move_to.waypoint: Field required",
            1,
            "move_to.waypoint",
        ),
        (
            [{"move_to": {"waypoint": "WP-LAB1", "floor": "7"}}],
            "floor '7' is not in the site",
            1,
            "move_to.floor",
        ),
        (
            [{"move_to": {"waypoint": "WP-LAB2", "floor": "0"}}],
            "waypoint 'WP-LAB2' is not on floor '0'",
            1,
            "move_to.waypoint",
        ),
        ([{"goto_floor": "1"}], "the robot is already on floor '1'", 1, "goto_floor"),
        ([{"wait": 0}], "steps.1.wait: Input should be greater than 0", 1, "wait"),
        ([{"repeat": 0}], "a number of passes (1 to 1000000) or 'forever', not 0", 1, "repeat"),
        ([{"repeat": True}], "not True", 1, "repeat"),
        ([{"repeat": 2}, {"wait": 1}], "repeat must be the last step", 1, "repeat"),
        ([START], "only the first step may be start_at", 1, "start_at"),
        ([{"fly": 3}], "a step is a mapping with one key of start_at, move_to", 1, None),
        ([{"wait": 1, "repeat": 2}], "a step is a mapping with one key", 1, None),
        (
            [
                {"goto_floor": "2"},
                {"move_to": {"waypoint": "WP-E1"}},
                {"goto_floor": "1"},
                {"goto_floor": "1"},
            ],
            "already on floor '1'",
            4,
            "goto_floor",
        ),
        # a mistake met only on the second pass, which starts on floor 2
        (
            [{"move_to": {"waypoint": "WP-LAB1"}}, {"goto_floor": "2"}, {"repeat": 2}],
            "already on floor '2'",
            2,
            "goto_floor",
        ),
    ],
)
def test_mistakes_name_their_step_and_field(
    site: Site, steps: list[dict[str, Any]], message: str, step: int, field: str | None
) -> None:
    with pytest.raises(MissionError) as err:
        parse_mission(doc(*steps), site, where="m.yaml")
    assert message in str(err.value) and str(err.value).startswith("m.yaml: ")
    assert (err.value.step, err.value.field) == (step, field)


def test_the_first_step_and_the_document(site: Site) -> None:
    with pytest.raises(MissionError, match=r"steps\.0\.move_to: the first step must be start_at"):
        parse_mission({**doc(), "steps": [{"move_to": {"waypoint": "WP-LAB1"}}]}, site)
    with pytest.raises(MissionError, match=r"steps\.0\.start_at\.waypoint: waypoint 'X' is not on"):
        parse_mission({**doc(), "steps": [{"start_at": {"floor": "1", "waypoint": "X"}}]}, site)
    with pytest.raises(MissionError, match="format: Input should be 'fleet-elevator-broker/"):
        parse_mission({**doc(), "format": "other"}, site)
    with pytest.raises(MissionError, match="steps: List should have at least 1 item"):
        parse_mission({**doc(), "steps": []}, site)
    with pytest.raises(MissionError, match="robot: String should match pattern") as err:
        parse_mission({**doc(), "robot": "a robot"}, site)
    assert (err.value.step, err.value.field) == (None, "robot")


def test_files_that_cannot_be_read(site: Site, tmp_path: Path) -> None:
    with pytest.raises(MissionError, match="cannot read the mission file"):
        load_mission(tmp_path / "missing.yaml", site)
    bad = tmp_path / "bad.yaml"
    bad.write_text("steps: [", encoding="utf-8")
    with pytest.raises(MissionError, match=r"bad\.yaml: not valid YAML"):
        load_mission(bad, site)


def _with_adapters(site: Site, e2: dict[str, Any], e1: dict[str, Any] | None = None) -> Site:
    raw = site.model_dump()
    raw["elevators"][1]["adapter"] = e2
    if e1 is not None:
        raw["elevators"][0]["adapter"] = e1
    return Site.model_validate({**raw, "base_dir": site.base_dir})


def test_the_nearest_commandable_elevator_is_taken(site: Site) -> None:
    both = _with_adapters(site, {"type": "tcp", "host": "127.0.0.1", "port": 7102})
    from_office = parse_mission(doc({"goto_floor": "2"}), both)  # office x 4: E2 (x 13) nearer
    assert plan_legs(both, from_office) == [Drive("1", "WP-E2"), Ride("1", "2", ("E2", "E1"))]
    lab = {"start_at": {"floor": "1", "waypoint": "WP-LAB1"}}  # LAB1 x 22: E1 (x 16) nearer
    from_lab = parse_mission({**doc(), "steps": [lab, {"goto_floor": "2"}]}, both)
    assert plan_legs(both, from_lab) == [Drive("1", "WP-E1"), Ride("1", "2", ("E1", "E2"))]
    # on the real site E2 has no device: E1, though farther from the office
    assert plan_legs(site, parse_mission(doc({"goto_floor": "2"}), site))[0] == Drive("1", "WP-E1")


def test_no_elevator_to_take(site: Site) -> None:
    none = _with_adapters(site, {"type": "none"}, {"type": "none"})
    with pytest.raises(
        MissionError, match="no commandable elevator serves both floor '1' and"
    ) as err:
        parse_mission(doc({"move_to": {"waypoint": "WP-LAB1", "floor": "2"}}), none)
    assert (err.value.step, err.value.field) == (1, "move_to.floor")
