"""The exceptions of `elevator_adapters`: one root, every failure mapped once.

Transport errors (``OSError``, ``TimeoutError``, ``aiomqtt.MqttError``, bad bytes) never leave
an adapter as they are: the one ``_request()`` choke point of each client maps them into this
tree with ``raise ... from exc``, so the broker catches `AdapterError` and nothing else::

    ElevatorAdaptersError            root of the package
    ├── AdapterError                 a command to a car's button device failed
    │   ├── DeviceUnavailable        not connected now (reconnecting, or given up for now)
    │   │   └── AdapterClosed        `aclose()` was called; the adapter will not reconnect
    │   ├── CommandTimeout           no acknowledgement within the command timeout
    │   ├── ConnectionLost           the connection dropped while the command was in flight
    │   ├── SendQueueFull            too many commands waiting for a connection
    │   ├── CommandRejected          the device answered ``ERR code message`` (has ``.code``)
    │   │   └── InvalidFloor         the floor is not served by this car (checked before sending)
    │   └── ProtocolError            the device sent bytes that break the protocol
    └── EmulatorError                the emulator cannot start (bad site, port in use, ...)

Whether a command that failed with `CommandTimeout` or `ConnectionLost` reached the device is
unknown; pressing a floor button twice is harmless, and holds are intent-based (see
`elevator_adapters.base.ElevatorAdapter.hold_door`).
"""

from __future__ import annotations

__all__ = [
    "AdapterClosed",
    "AdapterError",
    "CommandRejected",
    "CommandTimeout",
    "ConnectionLost",
    "DeviceUnavailable",
    "ElevatorAdaptersError",
    "EmulatorError",
    "InvalidFloor",
    "ProtocolError",
    "SendQueueFull",
]


class ElevatorAdaptersError(Exception):
    """Root of every exception raised by `elevator_adapters`."""


class AdapterError(ElevatorAdaptersError):
    """A command to an elevator's button device failed; the message says why."""


class DeviceUnavailable(AdapterError):
    """The device is not connected; the adapter keeps reconnecting in the background."""


class AdapterClosed(DeviceUnavailable):
    """The adapter was closed and will never reconnect."""


class CommandTimeout(AdapterError):
    """The device did not acknowledge the command in time; the connection is renewed."""


class ConnectionLost(AdapterError):
    """The connection dropped while the command was waiting for its acknowledgement."""


class SendQueueFull(AdapterError):
    """Too many commands are waiting to be sent (the bound is `AdapterOptions.queue_size`)."""


class CommandRejected(AdapterError):
    """The device answered ``ERR <code> <message>``."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"device rejected the command: {code} {message}".rstrip())
        self.code = code
        self.device_message = message


class InvalidFloor(CommandRejected):
    """The floor is not one this car serves; raised before anything is sent."""

    def __init__(self, floor: str, served: tuple[str, ...]) -> None:
        super().__init__("BAD_FLOOR", f"{floor!r} is not served (floors: {', '.join(served)})")
        self.floor = floor


class ProtocolError(AdapterError):
    """The device broke the wire protocol (garbage, oversized line, unknown version)."""


class EmulatorError(ElevatorAdaptersError):
    """The emulator cannot start or run as asked."""
