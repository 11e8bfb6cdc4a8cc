"""Elevator adapters: how the broker presses the buttons of a car, and the emulator of one.

- `elevator_adapters.base`: the interface (`ElevatorAdapter`, `DeviceState`).
- `elevator_adapters.factory`: `open_adapter`, the adapter the site file names.
- `elevator_adapters.tcp`, `elevator_adapters.mqtt`: the button device over TCP or MQTT.
- `elevator_adapters.exceptions`: the one exception tree.
- `elevator_adapters.protocol`: the device's wire protocol (``docs/device-protocol.md``).
- `elevator_adapters.emulator`: a car with people and its button device, for the demo, the
  tests and the benchmarks (``elevator-broker emulate``).

Importing the package imports nothing else: pick the module you need.
"""
