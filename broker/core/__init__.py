"""The broker's pure domain core: no I/O, no clocks, no asyncio.

- `ride`: the ride lifecycle state machine (one table of named transitions).
- `holds`: door holds as a union of holders with hard caps.
- `floors`: floor estimation from independent evidence and the arrival predicate.
- `planner`: the stop plan of a car: inserting rides, capacity, estimated times.
- `dispatcher`: the whole fleet's state; takes inputs with an explicit `now` and
  returns the effects (button presses, ride changes) for the shells to carry out.
"""
