"""`open_adapter`: the adapter a site file names for one elevator.

``tcp`` -> `TcpAdapter`, ``mqtt`` -> `MqttAdapter`, ``none`` -> `NullAdapter` (always
``unavailable``: uniform handling of cars without a device, every command raises
`DeviceUnavailable`). Its own module, so that the interface (`base`) imports no transport.
"""

from __future__ import annotations

from elevator_adapters.base import AdapterOptions, ElevatorAdapter
from elevator_adapters.mqtt import MqttAdapter
from elevator_adapters.null import NullAdapter
from elevator_adapters.tcp import TcpAdapter
from site_model import ElevatorSpec, MqttAdapterSpec, TcpAdapterSpec

__all__ = ["open_adapter"]


def open_adapter(spec: ElevatorSpec, *, options: AdapterOptions | None = None) -> ElevatorAdapter:
    """The adapter of one elevator of the site file (not started: use ``async with``)."""
    options = options or AdapterOptions()
    floors = tuple(spec.floors)
    if isinstance(spec.adapter, TcpAdapterSpec):
        host, port = spec.adapter.host, spec.adapter.port
        return TcpAdapter(spec.id, host, port, floors, feedback=spec.feedback, options=options)
    if isinstance(spec.adapter, MqttAdapterSpec):
        return MqttAdapter(spec.id, spec.adapter, floors, feedback=spec.feedback, options=options)
    return NullAdapter(spec.id)
