"""The `credentials` table: bearer tokens of robots and operators, stored as hashes only."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import CheckConstraint, String
from sqlalchemy.orm import Mapped, mapped_column

from broker.db import Base, utcnow

KINDS = ("robot", "operator")
ROLES = ("robot", "viewer", "operator", "admin")


class CredentialRow(Base):
    __tablename__ = "credentials"
    __table_args__ = (
        CheckConstraint("kind IN ('robot', 'operator')", name="kind"),
        CheckConstraint("role IN ('robot', 'viewer', 'operator', 'admin')", name="role"),
        CheckConstraint("(kind = 'robot') = (role = 'robot')", name="robot_role_matches_kind"),
    )

    id: Mapped[int] = mapped_column(primary_key=True, autoincrement=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True, doc="sha256 hex of token")
    token_prefix: Mapped[str] = mapped_column(
        String(12), doc="first characters of the token, for operators to recognise it"
    )
    kind: Mapped[str] = mapped_column(String(16))
    subject: Mapped[str] = mapped_column(String(200), doc="robot id or operator name")
    role: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column()
    last_used_at: Mapped[datetime | None] = mapped_column()

    def __repr__(self) -> str:
        return (
            f"CredentialRow(id={self.id}, prefix={self.token_prefix!r}, kind={self.kind!r}, "
            f"subject={self.subject!r}, role={self.role!r})"
        )
