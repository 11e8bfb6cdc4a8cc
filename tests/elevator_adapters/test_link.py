"""Pure helpers of the client: backoff, and what a device's fields mean."""

from __future__ import annotations

import random

import pytest

from elevator_adapters.base import AdapterOptions, Capabilities, DoorState
from elevator_adapters.exceptions import ProtocolError
from elevator_adapters.link import (
    backoff_delay,
    capabilities_from_hello,
    hold_expiry,
    state_changes,
)
from elevator_adapters.protocol import Hello

FLOORS = ("-1", "0", "1")
WITH_FEEDBACK = Capabilities(floor_feedback=True, door_feedback=True, max_hold_s=30)
WITHOUT = Capabilities(floor_feedback=False, door_feedback=False, max_hold_s=30)


def test_backoff_doubles_up_to_its_cap_within_the_jitter() -> None:
    options = AdapterOptions(backoff_initial_s=0.1, backoff_max_s=5.0, backoff_jitter=0.2)
    rng = random.Random(4)
    for tries, nominal in [(0, 0.1), (1, 0.2), (3, 0.8), (6, 5.0), (100, 5.0)]:
        delays = [backoff_delay(tries, options, rng) for _ in range(50)]
        assert all(0.8 * nominal <= d <= 1.2 * nominal for d in delays)


def test_capabilities_come_from_the_greeting() -> None:
    hello = Hello({"versions": "1", "feedback": "1", "max_hold_s": "12.5"})
    assert capabilities_from_hello(hello, 30.0) == Capabilities(True, True, 12.5)
    assert capabilities_from_hello(Hello({"versions": "1"}), 30.0) == Capabilities(False, False, 30)
    with pytest.raises(ProtocolError):
        capabilities_from_hello(Hello({"max_hold_s": "soon"}), 30.0)


def test_hold_expiry() -> None:
    assert hold_expiry({"held": "1", "expires_s": "30"}) == 30.0
    assert hold_expiry({"held": "1"}) is None
    assert hold_expiry({"expires_s": "x"}) is None
    assert hold_expiry({"expires_s": "0"}) is None


def test_state_from_fields_with_and_without_feedback() -> None:
    fields = {"held": "1", "floor": "0", "door": "opening", "lit": "1,-1,7"}
    assert state_changes(fields, WITH_FEEDBACK, FLOORS) == {
        "door_held": True,
        "floor": "0",
        "door": DoorState.opening,
        "pressed_floors": frozenset({"1", "-1"}),  # 7 is not served: ignored
    }
    assert state_changes(fields, WITHOUT, FLOORS) == {"door_held": True}


def test_unknown_values_read_as_unknown() -> None:
    fields = {"floor": "-", "door": "ajar", "lit": "-"}
    assert state_changes(fields, WITH_FEEDBACK, FLOORS) == {
        "floor": None,
        "door": DoorState.unknown,
        "pressed_floors": frozenset(),
    }
