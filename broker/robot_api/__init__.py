"""The robot API over zenoh (docs/robot-api.md): `service` answers a query whatever carried it
(the same ride actions, authorisation, input models and error codes as REST); `transport` is
the zenoh shell (the session, the queryable, the publications fed from the event bus)."""
