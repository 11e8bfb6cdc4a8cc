"""Drop rides.boarded_floor: never written (a ride's history says where it boarded).

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-15
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


# plain ALTER TABLE on both back-ends (SQLite has DROP COLUMN since 3.35), so that the
# migration also renders as SQL offline (`alembic upgrade --sql`)
def upgrade() -> None:
    op.drop_column("rides", "boarded_floor")


def downgrade() -> None:
    op.add_column("rides", sa.Column("boarded_floor", sa.String(length=64), nullable=True))
