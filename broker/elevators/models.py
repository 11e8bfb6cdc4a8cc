"""The `elevators` table: the durable part of an elevator's state (its mode).

The live state (car position, doors, holds) is in memory in the broker core; what survives a
restart is the operating mode an operator or a fire panel set, and why.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import String
from sqlalchemy.orm import Mapped, mapped_column

from broker.db import Base, utcnow


class ElevatorRow(Base):
    __tablename__ = "elevators"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    mode: Mapped[str] = mapped_column(String(32), default="normal")
    mode_reason: Mapped[str | None] = mapped_column(String(500))
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)

    def __repr__(self) -> str:
        return f"ElevatorRow(id={self.id!r}, mode={self.mode!r})"
