"""The elevator emulator: car model, simulated people, the button device and its transports."""
