"""Bridges that publish the broker's state to other systems (docs/mqtt-bridge.md)."""
