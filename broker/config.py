"""Broker settings: one `Settings` with nested groups, read from the environment.

Variables are prefixed ``BROKER_`` and nested groups use ``__``: ``BROKER_DATABASE__URL``,
``BROKER_DISPATCH__POLICY=fcfs_exclusive``, ``BROKER_LEASES__TTL_S=15``,
``BROKER_ADAPTERS__COMMAND_TIMEOUT_S=3``. Every setting is documented in ``docs/api.md`` (Settings).
Nothing is built here: the FastAPI lifespan and the CLI read `get_settings()` and build engines
and clients from it; `dispatch_config` and `adapter_options` map the groups onto what the core
and the adapters take, in one place each.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict
from sqlalchemy.engine import make_url

from broker.core.config import DispatchConfig, Policy
from broker.core.holds import HoldCaps
from elevator_adapters.base import AdapterOptions

DEFAULT_DATA_DIR = Path("data")
# a zenoh endpoint, e.g. tcp/127.0.0.1:7447 (protocol/address)
Endpoint = Annotated[str, Field(pattern=r"^[a-z0-9]+/[^\s]+$", max_length=256)]


class _Group(BaseModel):
    model_config = {"extra": "forbid"}


class DatabaseSettings(_Group):
    url: str = Field(
        default=f"sqlite+aiosqlite:///{DEFAULT_DATA_DIR / 'broker.db'}",
        description="SQLAlchemy async URL: sqlite+aiosqlite:///path or postgresql+asyncpg://...",
    )
    password_file: Path | None = Field(
        default=None,
        description="a file holding the database password (a compose secret), put into `url`",
    )
    echo: bool = False
    pool_size: int = Field(
        default=10, ge=1, le=200, description="PostgreSQL connections kept (SQLite: one)"
    )
    max_overflow: int = Field(
        default=10, ge=0, le=200, description="PostgreSQL connections beyond pool_size"
    )
    pre_ping: bool = Field(
        default=False,
        description="PostgreSQL: test a pooled connection before each transaction (three "
        "round trips with asyncpg); off, a connection the database dropped fails its one "
        "use (a 503, or the outbox retries) and the pool discards it and every older one",
    )
    pool_timeout_s: float = Field(
        default=2.0,
        gt=0,
        le=60,
        description="a request that gets no connection this long is answered 503",
    )
    ack_timeout_s: float = Field(
        default=5.0,
        gt=0,
        le=60,
        description="how long a request waits for its change to be stored before it is "
        "answered 503 (the change is kept and stored once the database answers again)",
    )

    @model_validator(mode="after")
    def _password_from_file(self) -> DatabaseSettings:
        if self.password_file is not None:
            try:
                password = self.password_file.read_text(encoding="utf-8").rstrip("\r\n")
            except OSError as exc:
                raise ValueError(f"cannot read the password file: {exc}") from None
            url = make_url(self.url).set(password=password)
            self.url = url.render_as_string(hide_password=False)
        return self


class LiveSettings(_Group):
    redis_url: str | None = Field(
        default=None,
        description="redis://host:port/db to mirror the cars' live views into Redis, where "
        "other processes read them; default: only in this process",
    )
    redis_prefix: str = Field(default="fleet-broker", min_length=1)


class DispatchSettings(_Group):
    """The dispatcher's tunables (`broker.core.dispatcher.DispatchConfig`)."""

    policy: Literal["shared", "fcfs_exclusive"] = "shared"
    tick_s: float = Field(default=0.2, gt=0, le=5, description="period of the scheduler loop")
    ageing_per_s: float = Field(
        default=0.05, ge=0, description="priority points a waiting ride gains per second"
    )
    max_delay_s: float = Field(
        default=90.0,
        gt=0,
        description="most the later shared rides may delay a ride already planned, in all",
    )
    queue_timeout_s: float = Field(
        default=600.0, gt=0, description="a ride that finds no car this long fails"
    )
    call_timeout_s: float = Field(
        default=240.0, gt=0, description="a called car that does not come this long fails it"
    )
    arrival_confidence: float = Field(
        default=0.99, gt=0.5, lt=1, description="belief in the target floor to let robots out"
    )
    repress_s: float = Field(
        default=10.0, gt=0, description="press the awaited floor again this often"
    )
    crowded_avoid_s: float = Field(
        default=60.0, ge=0, description="a ride that found a car crowded avoids it this long"
    )
    transfer_s: float = Field(
        default=8.0, gt=0, description="planning time for a robot to drive in or out"
    )
    assign_tries: int = Field(
        default=16, ge=1, le=1000, description="waiting rides searched for a car per input"
    )
    max_plan_rides: int = Field(
        default=16, ge=1, le=200, description="rides a car's plan holds; the rest wait queued"
    )


class HoldSettings(_Group):
    request_s: float = Field(default=10.0, gt=0, le=60, description="cap of one hold request")
    stop_total_s: float = Field(
        default=60.0, gt=0, le=600, description="cap of all holds together at one stop"
    )


class LeaseSettings(_Group):
    ttl_s: float = Field(default=10.0, gt=0.5, le=300, description="heartbeat lease of a robot")


class AdapterSettings(_Group):
    """How the broker's adapters talk to the button devices (`AdapterOptions`)."""

    connect_timeout_s: float = Field(default=3.0, gt=0, le=60)
    command_timeout_s: float = Field(default=2.0, gt=0, le=60)
    keepalive_s: float = Field(default=5.0, gt=0, le=300)
    unavailable_after_s: float = Field(default=5.0, gt=0, le=600)
    backoff_initial_s: float = Field(default=0.1, gt=0, le=60)
    backoff_max_s: float = Field(default=5.0, gt=0, le=600)
    queue_size: int = Field(default=32, ge=1, le=10_000)


class EmulatorSettings(_Group):
    """``serve --emulate``: the site's cars emulated in the broker's process."""

    seed: int = Field(default=1, ge=0, description="seed of the emulated people")
    people_rate: float = Field(default=1.0, ge=0, description="people calling a car per minute")


class EventSettings(_Group):
    """The event stream, ``GET /api/v1/events``."""

    keepalive_s: float = Field(
        default=15.0, gt=0, le=300, description="a keepalive once nothing was sent this long"
    )
    replay_size: int = Field(
        default=10_000, ge=0, le=1_000_000, description="events kept for Last-Event-ID replay"
    )
    queue_size: int = Field(
        default=1000, ge=1, le=100_000, description="events waiting for one reader at most"
    )


class ZenohSettings(_Group):
    """The robot API over zenoh (docs/robot-api.md): the broker's own zenoh session."""

    enabled: bool = Field(default=True, description="serve the robot API on zenoh")
    mode: Literal["peer", "client"] = Field(
        default="peer", description="peer: an embedded peer robots connect to; client: via a router"
    )
    listen: list[Endpoint] = Field(
        default_factory=lambda: ["tcp/127.0.0.1:7447"],
        description="endpoints the peer listens on (unused in client mode)",
    )
    connect: list[Endpoint] = Field(
        default_factory=list, description="endpoints to connect to (a zenoh router's)"
    )
    multicast_scouting: bool = Field(default=False, description="find peers by multicast")
    max_payload_bytes: int = Field(
        default=64 * 1024, ge=1024, le=16 * 1024 * 1024, description="a larger query is refused"
    )
    config_file: Path | None = Field(
        default=None,
        description="a zenoh JSON5 configuration (TLS, ...) the session starts from; mode, "
        "listen, connect and scouting are set over it from these settings",
    )


class MqttBridgeSettings(_Group):
    """The MQTT state bridge for building systems (docs/mqtt-bridge.md)."""

    url: str | None = Field(
        default=None,
        pattern=r"^mqtt://([^:@/\s]+(:[^@/\s]*)?@)?[^:/\s]+(:\d+)?/?$",
        description="mqtt://[user[:password]@]host[:port] of the MQTT broker to publish the "
        "cars' and rides' state on; default: no bridge",
    )
    prefix: str = Field(
        default="fleet-broker", pattern=r"^[^#+\s]+$", description="topic prefix (no + or #)"
    )
    client_id: str | None = Field(
        default=None,
        max_length=64,
        description="MQTT client id (default: fleet-broker-bridge:<prefix>/<site>, one per site: "
        "the next bridge, a replica's after a takeover, takes over the session)",
    )
    keepalive_s: int = Field(default=10, ge=1, le=3600, description="MQTT keepalive")
    terminal_retain_s: float = Field(
        default=3600.0,
        ge=0,
        description="an ended ride's retained message is cleared this long after it ended",
    )


class ReplicaSettings(_Group):
    """Several broker replicas on one PostgreSQL database and one Redis (docs/design.md,
    Replicas): one of them, the site's arbiter, drives the cars; the others forward to it."""

    enabled: bool = Field(default=False, description="run as one of several replicas")
    id: str = Field(
        default="", max_length=128, description="this replica's name, unique among replicas"
    )
    advertise_url: str = Field(
        default="",
        max_length=512,
        description="http://host:port where the other replicas reach this one's REST API",
    )
    lease_ttl_s: float = Field(
        default=5.0, gt=0, le=300, description="the arbiter's lease lasts this long unrenewed"
    )
    renew_s: float = Field(default=1.0, gt=0, le=60, description="the lease is renewed this often")
    forward_timeout_s: float = Field(
        default=10.0, gt=0, le=120, description="a request forwarded to the arbiter waits this long"
    )
    stream_size: int = Field(
        default=10_000, ge=100, le=1_000_000, description="events the Redis stream keeps"
    )

    @model_validator(mode="after")
    def _consistent(self) -> ReplicaSettings:
        if self.enabled and not (self.id and self.advertise_url):
            raise ValueError("replicas need an id and an advertise_url")
        if self.lease_ttl_s < 4 * self.renew_s:
            raise ValueError(
                "lease_ttl_s must be at least 4 renew_s (the arbiter steps down "
                "lease_ttl_s - 2 renew_s after its last renewal)"
            )
        return self


class Settings(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix="BROKER_", env_nested_delimiter="__", extra="ignore"
    )

    site_file: Path | None = None
    access_log: bool = Field(
        default=False,
        description="log every HTTP request: off by default, since at a fleet's rate a line "
        "per request costs about a sixth of the broker's throughput (errors are logged anyway)",
    )
    database: DatabaseSettings = Field(default_factory=DatabaseSettings)
    live: LiveSettings = Field(default_factory=LiveSettings)
    dispatch: DispatchSettings = Field(default_factory=DispatchSettings)
    holds: HoldSettings = Field(default_factory=HoldSettings)
    leases: LeaseSettings = Field(default_factory=LeaseSettings)
    adapters: AdapterSettings = Field(default_factory=AdapterSettings)
    emulator: EmulatorSettings = Field(default_factory=EmulatorSettings)
    events: EventSettings = Field(default_factory=EventSettings)
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)
    replica: ReplicaSettings = Field(default_factory=ReplicaSettings)
    mqtt_bridge: MqttBridgeSettings = Field(default_factory=MqttBridgeSettings)


@lru_cache
def get_settings() -> Settings:
    return Settings()


def dispatch_config(settings: Settings) -> DispatchConfig:
    d = settings.dispatch
    return DispatchConfig(
        policy=Policy(d.policy),
        holds=HoldCaps(
            request_s=settings.holds.request_s, stop_total_s=settings.holds.stop_total_s
        ),
        lease_ttl_s=settings.leases.ttl_s,
        ageing_per_s=d.ageing_per_s,
        max_delay_s=d.max_delay_s,
        queue_timeout_s=d.queue_timeout_s,
        call_timeout_s=d.call_timeout_s,
        arrival_confidence=d.arrival_confidence,
        repress_s=d.repress_s,
        crowded_avoid_s=d.crowded_avoid_s,
        transfer_s=d.transfer_s,
        assign_tries=d.assign_tries,
        max_plan_rides=d.max_plan_rides,
    )


def replica_problem(settings: Settings) -> str | None:
    """Why these settings cannot run as a replica (None: they can, or replicas are off)."""
    if not settings.replica.enabled:
        return None
    if not settings.database.url.startswith("postgresql"):
        return "broker replicas need PostgreSQL: set BROKER_DATABASE__URL=postgresql+asyncpg://..."
    if not settings.live.redis_url:
        return "broker replicas need Redis for their events: set BROKER_LIVE__REDIS_URL"
    return None


def adapter_options(settings: Settings) -> AdapterOptions:
    return AdapterOptions(**settings.adapters.model_dump())
