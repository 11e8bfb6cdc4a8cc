"""docker-compose.yml and the Dockerfile: valid for ``docker-compose config``, and built the way
docs/deploy.md says (healthchecks, pinned images, secrets out of the file, named volumes)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import pytest
from pydantic import ValidationError
from sqlalchemy.engine import make_url

from broker.config import DatabaseSettings, Settings, replica_problem

from .compose import ROOT, compose_config, service_env

SECRET_NAME = re.compile(r"PASSWORD|SECRET|TOKEN|KEY", re.IGNORECASE)


def test_the_compose_file_is_valid_and_every_service_is_checked() -> None:
    services = compose_config("demo")["services"]
    assert {n for n, s in services.items() if s.get("profiles")} == {"emulator", "robots"}
    assert services["emulator"]["profiles"] == services["robots"]["profiles"] == ["demo"]
    assert set(services) >= {
        "postgres", "redis", "mosquitto", "zenoh-router", "migrate", "broker", "emulator", "robots"
    }  # fmt: skip
    for name, service in services.items():
        if service.get("restart") == "no":  # a one-shot job: waited for, not health-checked
            assert services["broker"]["depends_on"][name] == {
                "condition": "service_completed_successfully"
            }
            continue
        check = service.get("healthcheck", {})
        assert check.get("test") and not check.get("disable"), f"{name} has no healthcheck"
    assert services["migrate"]["depends_on"]["postgres"] == {"condition": "service_healthy"}


def test_images_are_pinned_and_data_is_on_named_volumes() -> None:
    config = compose_config("demo")
    for name, service in config["services"].items():
        image = service["image"]
        assert re.search(r":\d+\.\d+", image), f"{name}: {image} is not pinned to a version"
    volumes = set(config["volumes"])
    mounts = {
        name: {
            str(v).split(":")[0] if isinstance(v, str) else v.get("source")
            for v in s.get("volumes", [])
        }
        for name, s in config["services"].items()
    }
    assert "pgdata" in mounts["postgres"] and "redisdata" in mounts["redis"]
    assert "mosquitto-data" in mounts["mosquitto"]
    assert {"pgdata", "redisdata", "mosquitto-data"} <= volumes


def test_no_secret_is_written_in_the_file() -> None:
    config = compose_config("demo")
    for name, service in config["services"].items():
        for key, value in (service.get("environment") or {}).items():
            if SECRET_NAME.search(key):
                assert key.endswith("_FILE"), f"{name}: {key} holds a secret in the file"
                assert str(value).startswith("/run/secrets/")
            if "://" in str(value) and not str(value).startswith("["):
                assert make_url(str(value)).password is None, f"{name}: {key} has a password"
    assert set(config["secrets"]) == {"postgres_password", "zenoh_tls_cert", "zenoh_tls_key"}
    ignored = (ROOT / "deploy/secrets/.gitignore").read_text().split()
    assert ignored[:1] != [] and "*" in ignored


def brokers(services: dict) -> dict[str, dict]:
    """The services that run `serve`: the broker replicas."""
    return {n: s for n, s in services.items() if (s.get("command") or [None])[0] == "serve"}


def test_two_broker_replicas_share_the_services_each_its_own_id_and_url() -> None:
    services = compose_config("demo")["services"]
    replicas = brokers(services)
    assert set(replicas) == {"broker", "broker-2"}
    envs = {name: service_env(name) for name in replicas}
    common = service_env("migrate")
    for name, service in replicas.items():
        env = envs[name]
        assert env["BROKER_REPLICA__ENABLED"] == "true"
        # where the other replica reaches it: its service name and the port it serves on
        port = service["command"][service["command"].index("--port") + 1]
        assert env["BROKER_REPLICA__ADVERTISE_URL"] == f"http://{name}:{port}"
        assert env["BROKER_REPLICA__ID"] == name
        assert {k: env[k] for k in common} == common  # one database, Redis, zenoh router
        assert service["depends_on"] == {
            "migrate": {"condition": "service_completed_successfully"},
            **{s: {"condition": "service_healthy"} for s in ("redis", "mosquitto", "zenoh-router")},
        }
        assert "/readyz" in " ".join(service["healthcheck"]["test"])
        assert service["secrets"] and service["restart"] == "unless-stopped"
    one, two = (
        {
            k: v
            for k, v in env.items()
            if not k.startswith("BROKER_REPLICA__") or k.endswith("ENABLED")
        }
        for env in envs.values()
    )
    assert one == two  # the same settings but their own id and URL
    assert len({e["BROKER_REPLICA__ID"] for e in envs.values()}) == 2
    published = [p["published"] for s in replicas.values() for p in s["ports"]]
    assert len(set(published)) == len(published) == 2
    data = [str(v).split(":")[0] for s in replicas.values() for v in s["volumes"]]
    assert len(set(data)) == 2  # each replica's own data volume
    # the MQTT bridge belongs to the brokers (the arbiter's runs), not to the other processes
    for name in ("migrate", "robots"):
        assert not [k for k in service_env(name) if k.startswith("BROKER_MQTT_BRIDGE__")]
    assert set(services["robots"]["depends_on"]) >= set(replicas)


@pytest.mark.parametrize("replica", ["broker", "broker-2"])
def test_each_brokers_environment_is_valid_replica_settings(replica: str, monkeypatch) -> None:
    env = service_env(replica)
    env.pop("BROKER_DATABASE__PASSWORD_FILE")  # a compose secret: only in the container
    for key in [k for k in os.environ if k.startswith("BROKER_")]:
        monkeypatch.delenv(key)
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    settings = Settings()
    assert settings.zenoh.mode == "client" and settings.zenoh.connect
    assert settings.mqtt_bridge.url is not None and settings.live.redis_url is not None
    assert settings.replica.enabled and settings.replica.id == replica
    assert replica_problem(settings) is None  # PostgreSQL and Redis


def test_the_dockerfile_is_multi_stage_pinned_non_root_and_health_checked() -> None:
    text = (ROOT / "Dockerfile").read_text()
    assert re.search(r"^ARG PYTHON_IMAGE=python:3\.11\.\d+-slim-bookworm$", text, re.M)
    assert len(re.findall(r"^FROM ", text, re.M)) == 2
    assert "COPY --from=builder" in text
    users = re.findall(r"^USER (\S+)$", text, re.M)
    assert users and users[-1] not in ("root", "0")
    assert re.search(r"^HEALTHCHECK ", text, re.M)
    assert not re.search(r"(?i)(password|secret|token)\s*=", text)


def test_the_database_password_comes_from_its_secret_file(tmp_path) -> None:
    secret = tmp_path / "postgres_password"
    secret.write_text("p@ss:w/rd\n")  # as `openssl rand` or an editor leaves it
    database = DatabaseSettings(
        url="postgresql+asyncpg://broker@postgres:5432/broker", password_file=secret
    )
    url = make_url(database.url)
    assert (url.username, url.password, url.host) == ("broker", "p@ss:w/rd", "postgres")
    with pytest.raises(ValidationError, match="cannot read the password file"):
        DatabaseSettings(url=database.url, password_file=tmp_path / "missing")


def test_make_secrets_makes_what_the_compose_file_reads_and_keeps_it(tmp_path) -> None:
    script = tmp_path / "deploy/make-secrets.sh"
    script.parent.mkdir()
    shutil.copy(ROOT / "deploy/make-secrets.sh", script)
    secrets = tmp_path / "deploy/secrets"
    secrets.mkdir()
    subprocess.run(["bash", str(script), "router.site.example"], check=True, capture_output=True)
    made = {p.name: p.read_bytes() for p in secrets.iterdir()}
    assert set(compose_config()["secrets"]) <= set(made)
    verified = subprocess.run(
        ["openssl", "verify", "-CAfile", "site-ca.pem", "zenoh_tls_cert"],
        cwd=secrets, capture_output=True, text=True,
    )  # fmt: skip
    assert verified.returncode == 0, verified.stderr
    names = subprocess.run(
        ["openssl", "x509", "-in", "zenoh_tls_cert", "-noout", "-ext", "subjectAltName"],
        cwd=secrets, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert "DNS:router.site.example" in names and "DNS:zenoh-router" in names
    subprocess.run(["bash", str(script)], check=True, capture_output=True)
    assert {p.name: p.read_bytes() for p in secrets.iterdir()} == made  # kept, not remade
