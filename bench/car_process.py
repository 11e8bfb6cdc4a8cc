"""The benchmark's emulated cars in a process of their own, as a building's button devices are
on their own hardware: `bench/broker_load.py` starts it, so that neither the cars' simulation
nor their devices' TCP links share the interpreter's lock with the thousand robots it times.

Run as ``python -m bench.car_process SITE_FILE SEED``: the emulator of every car of the site
(`elevator_adapters.emulator.runner.Emulator`, each device on a free loopback port), talking
over its standard streams, one JSON line each way:

- out, once started: ``{"ports": {car id: port}}``;
- in ``measure`` / ``pause``: start or stop noting the changed door states the devices send;
- in ``stop`` (or the end of its input): out ``{"sent": [[car id, door, when], ...]}``, then
  it exits. ``when`` is `time.perf_counter()`, CLOCK_MONOTONIC on Linux: the same clock in
  every process of the machine, so the robots' process can match each change with the moment
  its publication reached a robot (`event_latencies`).
"""

from __future__ import annotations

import asyncio
import bisect
import json
import sys
import time
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType
from typing import Any

from elevator_adapters.emulator.runner import Emulator
from site_model import load_site

__all__ = ["CarProcess", "event_latencies"]

ROOT = Path(__file__).resolve().parents[1]

Stamp = tuple[str, str, float]  # car id, door, perf_counter() seconds


def event_latencies(sent: Iterable[Stamp], received: Iterable[Stamp]) -> list[float]:
    """Milliseconds from each door change a device sent to the first publication of that car
    showing that door, received before the car's next change (a change overtaken by the next
    before any robot saw it is not counted)."""
    seen: dict[str, list[tuple[float, str]]] = defaultdict(list)
    for car, door, at in received:
        seen[car].append((at, door))
    for times in seen.values():
        times.sort()
    changes: dict[str, list[tuple[float, str]]] = defaultdict(list)
    for car, door, at in sent:
        changes[car].append((at, door))
    latencies = []
    for car, timeline in changes.items():
        timeline.sort()
        arrivals = seen.get(car, [])
        for n, (at, door) in enumerate(timeline):
            until = timeline[n + 1][0] if n + 1 < len(timeline) else float("inf")
            i = bisect.bisect_left(arrivals, (at, ""))
            while i < len(arrivals) and arrivals[i][0] < until:
                if arrivals[i][1] == door:
                    latencies.append((arrivals[i][0] - at) * 1000)
                    break
                i += 1
    return latencies


class CarProcess:
    """The parent's side: ``async with CarProcess(site_file, seed) as cars:`` starts the child
    (`cars.ports`); `measure` switches its noting on and off; `stop` ends it and returns what
    it sent while measuring."""

    def __init__(self, site_file: Path, seed: int, stderr: Any) -> None:
        self._site_file, self._seed, self._stderr = site_file, seed, stderr
        self._child: asyncio.subprocess.Process | None = None
        self.ports: dict[str, int] = {}

    @property
    def pid(self) -> int:
        assert self._child is not None
        return self._child.pid

    async def __aenter__(self) -> CarProcess:
        self._child = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "bench.car_process", str(self._site_file), str(self._seed),
            stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, stderr=self._stderr,
            cwd=ROOT,
        )  # fmt: skip
        line = await self._read()
        self.ports = {str(k): int(v) for k, v in line["ports"].items()}
        return self

    async def measure(self, on: bool) -> None:
        await self._write("measure" if on else "pause")

    async def stop(self) -> list[Stamp]:
        await self._write("stop")
        sent = (await self._read())["sent"]
        return [(str(car), str(door), float(at)) for car, door, at in sent]

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        child = self._child
        if child is not None and child.returncode is None:
            if child.stdin is not None:
                child.stdin.close()
            try:
                await asyncio.wait_for(child.wait(), 10)
            except TimeoutError:
                child.kill()
                await child.wait()

    async def _write(self, command: str) -> None:
        assert self._child is not None and self._child.stdin is not None
        self._child.stdin.write(command.encode() + b"\n")
        await self._child.stdin.drain()

    async def _read(self) -> dict[str, Any]:
        assert self._child is not None and self._child.stdout is not None
        line = await self._child.stdout.readline()
        if not line:
            code = await self._child.wait()
            raise RuntimeError(f"the emulated cars' process ended (exit code {code})")
        answer: dict[str, Any] = json.loads(line)
        return answer


def _note_changes(emulator: Emulator, measuring: list[bool], sent: list[Stamp]) -> None:
    """Note each changed door state a device sends (its ``EVENT`` line), while measuring."""
    last = {car_id: str(emulated.car.door) for car_id, emulated in emulator.cars.items()}
    for car_id, emulated in emulator.cars.items():
        device = emulated.device
        emit = device.emit_event

        def timed_emit(car_id: str = car_id, device: Any = device, emit: Any = emit) -> None:
            before = device._last_event
            emit()
            if device._last_event != before:
                door = str(device.sim.car.door)
                if last[car_id] != door:
                    last[car_id] = door
                    if measuring[0]:
                        sent.append((car_id, door, time.perf_counter()))

        device.emit_event = timed_emit  # type: ignore[method-assign]


async def _serve(site_file: Path, seed: int) -> None:
    emulator = Emulator(load_site(site_file), bind_port_override=0, seed=seed)
    measuring: list[bool] = [False]
    sent: list[Stamp] = []
    async with emulator:
        _note_changes(emulator, measuring, sent)
        ports = {car_id: emulator.port(car_id) for car_id in emulator.cars}
        print(json.dumps({"ports": ports}), flush=True)
        while (command := (await asyncio.to_thread(sys.stdin.readline)).strip()) not in (
            "stop",
            "",
        ):
            measuring[0] = command == "measure"
        print(json.dumps({"sent": sent}), flush=True)


if __name__ == "__main__":
    asyncio.run(_serve(Path(sys.argv[1]), int(sys.argv[2])))
