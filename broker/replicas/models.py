"""The `replica_leases` table: one row per site, naming its arbiter until `expires_at`."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import BigInteger, String
from sqlalchemy.orm import Mapped, mapped_column

from broker.db import Base


class LeaseRow(Base):
    """`epoch` grows by one with every new term (a new holder, or the same one again after it
    let the lease lapse): the fencing token the arbiter's writes are checked against."""

    __tablename__ = "replica_leases"

    name: Mapped[str] = mapped_column(String(128), primary_key=True)
    holder: Mapped[str] = mapped_column(String(128))
    url: Mapped[str] = mapped_column(String(512))
    epoch: Mapped[int] = mapped_column(BigInteger)
    expires_at: Mapped[datetime]
