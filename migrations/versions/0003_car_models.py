"""car_models: what each car's floor estimator learnt (timing, last verified floor).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-16
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "car_models",
        sa.Column("elevator_id", sa.String(length=64), nullable=False),
        sa.Column("model", sa.JSON(), nullable=False),
        sa.Column("floor", sa.String(length=64), nullable=True),
        sa.Column("verified_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["elevator_id"],
            ["elevators.id"],
            name=op.f("fk_car_models_elevator_id_elevators"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("elevator_id", name=op.f("pk_car_models")),
    )


def downgrade() -> None:
    op.drop_table("car_models")
