"""The `robots` table: robots registered with the broker."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import String
from sqlalchemy.orm import Mapped, mapped_column

from broker.db import Base, utcnow

# a robot id: what the API, the CLI and the table (String(64)) all accept
ROBOT_ID_PATTERN = r"^[A-Za-z0-9_.\-]{1,64}$"


class RobotRow(Base):
    __tablename__ = "robots"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    footprint_m2: Mapped[float] = mapped_column(doc="floor area the robot takes in a car, m²")
    registered_at: Mapped[datetime] = mapped_column(default=utcnow)
    last_heartbeat_at: Mapped[datetime | None] = mapped_column()

    def __repr__(self) -> str:
        return f"RobotRow(id={self.id!r}, name={self.name!r})"
