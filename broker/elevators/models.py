"""The `elevators` and `car_models` tables: the durable part of an elevator's state.

The live state (car position, doors, holds) is in memory in the broker core; what survives a
restart is the operating mode an operator or a fire panel set, and why, and what the car's
floor estimator learnt (its timing, its last verified floor).
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import ForeignKey, String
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


class CarModelRow(Base):
    """What a car's floor estimator learnt (`broker.core.learnt.learnt`, JSON) and its last
    verified floor, kept so that a restarted broker does not learn the car again."""

    __tablename__ = "car_models"

    elevator_id: Mapped[str] = mapped_column(
        String(64), ForeignKey("elevators.id", ondelete="CASCADE"), primary_key=True
    )
    model: Mapped[dict[str, Any]]
    floor: Mapped[str | None] = mapped_column(String(64))
    verified_at: Mapped[datetime | None]
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)

    def __repr__(self) -> str:
        return f"CarModelRow(elevator_id={self.elevator_id!r}, floor={self.floor!r})"
