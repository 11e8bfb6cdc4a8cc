"""The broker's pure domain core: no I/O, no clocks, no asyncio.

It imports the standard library, numpy and `site_model` only.

- `ride`: the ride lifecycle state machine (one table of named transitions).
- `holds`: door holds as a union of holders with hard caps.
- `floors`: floor estimation from independent evidence and the arrival predicate.
- `planner`: the stop plan of a car: inserting rides, capacity, estimated times.
- `car`: a car's live state, and `CarSpec`, what the core needs of the site file's elevator.
- `config`: `DispatchConfig` and the assignment `Policy`.
- `inputs`, `effects`: what comes in (progress, observations, health, door) and what the
  dispatcher asks the shells to do (presses, holds, ride and car changes).
- `dispatcher`: the whole fleet's state; takes inputs with an explicit `now` and
  returns the effects for the shells to carry out. Its work is done by
  `fleet` (the state, and a per-input `Turn` with the ride bookkeeping), `assignment`
  (ranking and insertion), `stops` (the stop and door protocol) and `modes` (evacuating
  and diverting a car that leaves normal service).
"""
