"""The model registry: importing this module puts every table on `Base.metadata`.

Alembic (``migrations/env.py``) and the tests import it; application code imports the
per-domain modules it needs directly.
"""

from __future__ import annotations

from broker.audit.models import AuditRow
from broker.auth.models import CredentialRow
from broker.db import Base
from broker.elevators.models import CarModelRow, ElevatorRow
from broker.replicas.models import LeaseRow
from broker.rides.models import RideRow, RideTransitionRow
from broker.robots.models import RobotRow

__all__ = [
    "AuditRow",
    "Base",
    "CarModelRow",
    "CredentialRow",
    "ElevatorRow",
    "LeaseRow",
    "RideRow",
    "RideTransitionRow",
    "RobotRow",
]
