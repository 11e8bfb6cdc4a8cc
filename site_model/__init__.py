"""The site model: the schema and the loader of the site file that describes a building.

Every part of the project reads the building from here (the broker, the elevator adapters and
their emulator, the robot agent); it imports nothing else of ours, so a robot can install its
agent with this package and nothing of the broker.
"""

from site_model.errors import CommandError, SiteFileError
from site_model.loader import load_site, read_yaml
from site_model.schema import (
    AdapterSpec,
    Capacity,
    ElevatorSpec,
    FloorSpec,
    MqttAdapterSpec,
    NoAdapterSpec,
    Site,
    TcpAdapterSpec,
    Timing,
    Waypoint,
)
from site_model.vocabulary import DoorState

__all__ = [
    "AdapterSpec",
    "Capacity",
    "CommandError",
    "DoorState",
    "ElevatorSpec",
    "FloorSpec",
    "MqttAdapterSpec",
    "NoAdapterSpec",
    "Site",
    "SiteFileError",
    "TcpAdapterSpec",
    "Timing",
    "Waypoint",
    "load_site",
    "read_yaml",
]
