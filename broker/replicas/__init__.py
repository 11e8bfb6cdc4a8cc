"""Several broker replicas, one arbiter per site (docs/design.md, Replicas).

- `lease`: the arbiter's lease, a row in PostgreSQL, on the database's clock;
- `fanout`: the arbiter's events into a Redis stream, and from it into every replica's bus;
- `replica`: one replica's life: acquire or renew the lease, run the engine while it holds it,
  step down before it can expire; forward REST requests to the arbiter while it does not.
"""
