"""The fleet in simulated time: the dispatcher, emulated cars with their people, and robots.

Pure and deterministic for a seed: the emulator's car model and seeded people
(`elevator_adapters.emulator`), the broker's `Dispatcher` (`broker.core`) and robots that follow
their ride with the robot agent's own procedure (`robot_agent.procedure`) and see the door as
their LIDAR detector would (the door's opening fraction past `OPEN`). No I/O, no clocks: hours
of a building run in seconds. `bench/dispatch.py` compares policies with it; the tests check
the dispatcher's promises on it.

`simulate(site, policy, ...)` with `policy`:

- ``shared``: this broker (group assignment, shared rides, verified arrival);
- ``fcfs_exclusive``: the same broker with Open-RMF's lift policy: one ride at a time per car,
  first come first served;
- ``oracle``: ``shared`` told each car's true floor at every stop (floor feedback), the lower
  bound of what verification costs;
- ``paper``: the paper's procedure with no broker: each robot presses the buttons itself and
  takes the first door opening after the door closed as its arrival (Palacín et al. 2023,
  Tables 2-3; robots wait for a car no other robot uses).

`barometer` gives the brokered robots a vertical displacement sensor with that noise (m).
`speed_factor` (and `accel_factor`, by default the same) makes the emulated cars that much
faster than the site file says, which is all the broker knows of them.

Modules: `model` (the building, missions, results), `run` (`simulate`), `brokered` (the
broker's loop),
`paper` (the paper's loop).
"""

from bench.fleet.model import DT, OPEN, Result, Robot, missions, tower
from bench.fleet.run import simulate

__all__ = ["DT", "OPEN", "Result", "Robot", "missions", "simulate", "tower"]
