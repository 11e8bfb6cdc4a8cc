"""Robots in the database."""

from __future__ import annotations

from sqlalchemy.ext.asyncio import AsyncSession

from broker.errors import NotFound
from broker.robots.models import RobotRow


async def registered_robot(session: AsyncSession, robot_id: str) -> RobotRow:
    """The robot's row; `NotFound` (404) if it was never registered."""
    row = await session.get(RobotRow, robot_id)
    if row is None:
        raise NotFound("robot", robot_id)
    return row
