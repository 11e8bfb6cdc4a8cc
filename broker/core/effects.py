"""The effects the core asks for: what the shells carry out after each input.

Every input method of the `Dispatcher` returns the effects it produced, in order: device
commands (`PressFloor`, `HoldDoor`, `ReleaseDoor`) for the car's adapter, and changes
(`RideChanged`, `CarChanged`) to save and announce. They are collected per call in an
`Outbox`, never kept between calls.
"""

from __future__ import annotations

from dataclasses import dataclass

from broker.core.ride import Ride


@dataclass(frozen=True, slots=True)
class PressFloor:
    elevator_id: str
    floor: str


@dataclass(frozen=True, slots=True)
class HoldDoor:
    elevator_id: str


@dataclass(frozen=True, slots=True)
class ReleaseDoor:
    elevator_id: str


@dataclass(frozen=True, slots=True)
class RideChanged:
    ride: Ride


@dataclass(frozen=True, slots=True)
class CarChanged:
    elevator_id: str


Effect = PressFloor | HoldDoor | ReleaseDoor | RideChanged | CarChanged
DeviceCommand = PressFloor | HoldDoor | ReleaseDoor
Outbox = list[Effect]  # the effects of one input, in the order they were made
