"""The `rides` and `ride_transitions` tables: every ride and the full history of its states.

A ride is unique per (robot, client request id), which makes a re-sent request idempotent.
`RideRow.version` is SQLAlchemy's optimistic-concurrency counter (``version_id_col``): every
UPDATE of a ride increments it and checks the old value, so two writers racing on the same ride
cannot both win (the loser gets `sqlalchemy.orm.exc.StaleDataError`). Do not set it by hand.
Transitions are appended through the relationship (``ride.transitions.append(...)``); ``seq`` is
the index in the history of `broker.core.ride.Ride` (0 for the creation, whose ``event`` is
None). ``target`` is the floor the car is taking the robot to when it differs from the
destination (a diverted ride), as in the core.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import ForeignKey, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column, relationship

from broker.db import Base, utcnow


class RideRow(Base):
    __tablename__ = "rides"
    __table_args__ = (UniqueConstraint("robot_id", "client_request_id"),)

    id: Mapped[str] = mapped_column(String(36), primary_key=True, doc="uuid4 string")
    robot_id: Mapped[str] = mapped_column(ForeignKey("robots.id"))
    client_request_id: Mapped[str] = mapped_column(String(128))
    origin: Mapped[str] = mapped_column(String(64))
    destination: Mapped[str] = mapped_column(String(64))
    target: Mapped[str | None] = mapped_column(String(64), doc="set when diverted")
    elevator_id: Mapped[str | None] = mapped_column(ForeignKey("elevators.id", ondelete="SET NULL"))
    state: Mapped[str] = mapped_column(String(32), index=True)
    priority: Mapped[int] = mapped_column(default=0)
    footprint_m2: Mapped[float] = mapped_column()
    failure_reason: Mapped[str | None] = mapped_column(String(500))
    robot_at_hall: Mapped[bool] = mapped_column(default=False, doc="the robot waits at the door")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    version: Mapped[int] = mapped_column()

    transitions: Mapped[list[RideTransitionRow]] = relationship(
        back_populates="ride",
        order_by="RideTransitionRow.seq",
        lazy="selectin",
        cascade="all, delete-orphan",
        passive_deletes=True,
    )

    __mapper_args__ = {"version_id_col": version}  # noqa: RUF012

    def __repr__(self) -> str:
        return f"RideRow(id={self.id!r}, robot_id={self.robot_id!r}, state={self.state!r})"


class RideTransitionRow(Base):
    __tablename__ = "ride_transitions"
    __table_args__ = (UniqueConstraint("ride_id", "seq"),)

    id: Mapped[int] = mapped_column(primary_key=True, autoincrement=True)
    ride_id: Mapped[str] = mapped_column(ForeignKey("rides.id", ondelete="CASCADE"), index=True)
    seq: Mapped[int] = mapped_column()
    from_state: Mapped[str | None] = mapped_column(String(32))
    to_state: Mapped[str] = mapped_column(String(32))
    event: Mapped[str | None] = mapped_column(String(64), doc="None for the creation")
    cause: Mapped[str] = mapped_column(String(500))
    actor: Mapped[str] = mapped_column(String(200))
    at: Mapped[datetime] = mapped_column(default=utcnow)
    detail: Mapped[dict[str, Any]] = mapped_column(default=dict)

    ride: Mapped[RideRow] = relationship(back_populates="transitions")

    def __repr__(self) -> str:
        return (
            f"RideTransitionRow(ride_id={self.ride_id!r}, seq={self.seq}, "
            f"{self.from_state!r} -> {self.to_state!r})"
        )
