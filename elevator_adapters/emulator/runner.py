"""The emulator: for every car of a site with a device, the car, its people and its device.

``async with Emulator(site, seed=1, people_rate=2.0, bind_port_override=0) as emu:`` starts one
`CarSimulation`, one `Device` and its transport per elevator whose adapter is ``tcp`` (a
`DeviceServer` on the adapter's host and port, or on a free port with
``bind_port_override=0``: read `Emulator.port`) or ``mqtt`` (a `MqttDevice` on the broker the
site names). A tick task advances simulated time (``speedup`` x wall time), lapses holds,
emits device events and publishes the ground truth on zenoh when a session is given.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from types import TracebackType
from typing import Any

from elevator_adapters.emulator.car import Car, CarParams
from elevator_adapters.emulator.device import Device, DeviceOptions
from elevator_adapters.emulator.mqtt_device import MqttDevice
from elevator_adapters.emulator.simulation import CarSimulation
from elevator_adapters.emulator.tcp_server import DeviceServer
from elevator_adapters.emulator.truth import TruthPublisher
from elevator_adapters.exceptions import EmulatorError
from fleet_tasks import cancel_and_wait
from site_model import ElevatorSpec, MqttAdapterSpec, Site, TcpAdapterSpec

__all__ = ["EmulatedCar", "Emulator", "car_params"]

PERSON_AREA_M2 = 0.25  # floor area one standing person takes


def car_params(site: Site, spec: ElevatorSpec) -> CarParams:
    """The car model of an elevator: its floors' elevations and the site's timing hints."""
    floors = sorted(spec.floors, key=lambda name: site.floor(name).elevation)
    elevations = tuple(site.floor(name).elevation for name in floors)
    start = min(range(len(floors)), key=lambda i: abs(elevations[i]))  # the street floor
    area = spec.capacity.area_m2
    t = spec.timing
    return CarParams(
        floors=tuple(floors),
        elevations=elevations,
        door_open_s=t.door_open_s,
        door_close_s=t.door_close_s,
        door_dwell_s=t.door_dwell_s,
        speed_mps=t.speed_mps,
        accel_mps2=t.accel_mps2,
        capacity_people=max(1, int(area / PERSON_AREA_M2)) if area else 8,
        start_floor=start,
    )


@dataclass
class EmulatedCar:
    spec: ElevatorSpec
    sim: CarSimulation
    device: Device
    truth: TruthPublisher
    server: DeviceServer | None = None
    mqtt: MqttDevice | None = None

    @property
    def car(self) -> Car:
        return self.sim.car


class Emulator:
    def __init__(
        self,
        site: Site,
        *,
        seed: int = 0,
        people_rate: float = 0.0,
        speedup: float = 1.0,
        device_options: DeviceOptions | None = None,
        bind_port_override: int | None = None,
        mqtt_override: tuple[str, int] | None = None,
        zenoh_session: Any = None,
        tick_s: float = 0.05,
        truth_hz: float = 20.0,
    ) -> None:
        if speedup <= 0 or people_rate < 0:
            raise EmulatorError("speedup must be > 0 and people_rate >= 0")
        self.site = site
        self.speedup, self.tick_s = speedup, tick_s
        self._seed, self._people_rate = seed, people_rate
        self._options = device_options or DeviceOptions()
        self._port_override = bind_port_override
        self._mqtt_override = mqtt_override
        self._zenoh, self._truth_hz = zenoh_session, truth_hz
        self.cars: dict[str, EmulatedCar] = {}
        self._ticker: asyncio.Task[None] | None = None

    async def __aenter__(self) -> Emulator:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    def bound_site(self) -> Site:
        """The site with each emulated TCP device at the port it is bound to (with
        ``bind_port_override=0``: free ports), for the broker to connect to."""
        elevators = []
        for spec in self.site.elevators:
            if isinstance(spec.adapter, TcpAdapterSpec) and spec.id in self.cars:
                adapter = spec.adapter.model_copy(update={"port": self.port(spec.id)})
                spec = spec.model_copy(update={"adapter": adapter})
            elevators.append(spec)
        return self.site.model_copy(update={"elevators": elevators})

    def port(self, elevator_id: str) -> int:
        server = self.cars[elevator_id].server
        if server is None:
            raise EmulatorError(f"{elevator_id} has no TCP device")
        return server.port

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        for n, spec in enumerate(self.site.elevators):
            if not isinstance(spec.adapter, TcpAdapterSpec | MqttAdapterSpec):
                continue
            sim = CarSimulation(
                Car(car_params(self.site, spec)),
                rate_per_min=self._people_rate,
                seed=self._seed * 1000 + n,
            )
            try:
                device = Device(spec.id, sim, loop.time, spec.feedback, self._options)
            except ValueError as exc:
                await self.aclose()
                raise EmulatorError(str(exc)) from exc
            truth = TruthPublisher(self._zenoh, self.site.name, spec.id, self._truth_hz)
            emulated = EmulatedCar(spec, sim, device, truth)
            self.cars[spec.id] = emulated
            try:
                await self._start_transport(emulated)
            except OSError as exc:
                await self.aclose()
                raise EmulatorError(f"{spec.id}: cannot start its device: {exc}") from exc
        if not self.cars:
            raise EmulatorError(
                f"site {self.site.name!r} has no elevator with a tcp or mqtt device"
            )
        self._ticker = asyncio.create_task(self._tick_loop(), name="emulator-tick")

    async def _start_transport(self, emulated: EmulatedCar) -> None:
        adapter = emulated.spec.adapter
        if isinstance(adapter, TcpAdapterSpec):
            port = adapter.port if self._port_override is None else self._port_override
            emulated.server = DeviceServer(emulated.device, adapter.host, port)
            await emulated.server.start()
        elif isinstance(adapter, MqttAdapterSpec):
            host, port = self._mqtt_override or (adapter.host, adapter.port)
            emulated.mqtt = MqttDevice(emulated.device, adapter, host=host, port=port)
            await emulated.mqtt.start()

    async def _tick_loop(self) -> None:
        loop = asyncio.get_running_loop()
        last = loop.time()
        while True:
            await asyncio.sleep(self.tick_s)
            now = loop.time()
            dt, last = (now - last) * self.speedup, now
            for emulated in self.cars.values():
                emulated.sim.advance(dt)
                emulated.device.tick()  # hangs up on idle clients, sends EVENT on a change
                emulated.truth.update(emulated.car, now)

    async def aclose(self) -> None:
        if self._ticker is not None:
            await cancel_and_wait(self._ticker)
            self._ticker = None
        for emulated in self.cars.values():
            if emulated.server is not None:
                await emulated.server.aclose()
            if emulated.mqtt is not None:
                await emulated.mqtt.aclose()
            emulated.truth.close()

    async def run_forever(self) -> None:
        assert self._ticker is not None, "start() first"
        await self._ticker
