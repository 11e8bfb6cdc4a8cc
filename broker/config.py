"""Broker settings: one `Settings` with nested groups, read from the environment.

Variables are prefixed ``BROKER_`` and nested groups use ``__``: ``BROKER_DATABASE__URL``,
``BROKER_SCHEDULER__POLICY=fcfs_exclusive``, ``BROKER_LEASES__TTL_S=15``. Nothing is built here:
the FastAPI lifespan reads `get_settings()` and builds engines and clients from it.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, Field
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_DATA_DIR = Path("data")


class DatabaseSettings(BaseModel):
    url: str = Field(
        default=f"sqlite+aiosqlite:///{DEFAULT_DATA_DIR / 'broker.db'}",
        description="SQLAlchemy async URL: sqlite+aiosqlite:///path or postgresql+asyncpg://...",
    )
    echo: bool = False


class LiveSettings(BaseModel):
    redis_url: str | None = Field(
        default=None,
        description="redis://host:port/db to keep the live state (cars, robots) in Redis, where "
        "other processes read it; default: in this process",
    )
    redis_prefix: str = Field(default="fleet-broker", min_length=1)


class SchedulerSettings(BaseModel):
    policy: Literal["shared", "fcfs_exclusive"] = "shared"
    ageing_per_s: float = Field(
        default=0.05, ge=0, description="priority points a waiting ride gains per second"
    )
    tick_s: float = Field(default=0.2, gt=0, le=5, description="period of the scheduler loop")


class HoldSettings(BaseModel):
    request_s: float = Field(default=10.0, gt=0, le=60, description="cap of one hold request")
    stop_total_s: float = Field(
        default=60.0, gt=0, le=600, description="cap of all holds together at one stop"
    )


class LeaseSettings(BaseModel):
    ttl_s: float = Field(default=10.0, gt=0.5, le=300, description="heartbeat lease of a robot")


class Settings(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix="BROKER_", env_nested_delimiter="__", extra="ignore"
    )

    site_file: Path | None = None
    database: DatabaseSettings = Field(default_factory=DatabaseSettings)
    live: LiveSettings = Field(default_factory=LiveSettings)
    scheduler: SchedulerSettings = Field(default_factory=SchedulerSettings)
    holds: HoldSettings = Field(default_factory=HoldSettings)
    leases: LeaseSettings = Field(default_factory=LeaseSettings)


@lru_cache
def get_settings() -> Settings:
    return Settings()
