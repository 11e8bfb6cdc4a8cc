"""The production zenoh router (deploy/zenoh/router.json5) as a real process: robots over TLS
with a certificate made for the test, the broker on the services' TCP port, and the router's
access control keeping robots to the robot API."""

from __future__ import annotations

import asyncio
import json
import threading
from pathlib import Path

import pytest
import zenoh

from broker.cli import main
from broker.config import ZenohSettings
from robot_agent.link import BrokerLink, BrokerUnreachable
from site_model import keys, load_site
from tests.broker.harness import emulated_site, make_token, running_broker, wait_for

from .compose import ROOT
from .zenoh_router import client_tls_config, make_ca, running_router

SITE = load_site(ROOT / "examples/paper-building/site.yaml")


def session(endpoint: str, config_file: Path | None = None) -> zenoh.Session:
    config = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


@pytest.mark.slow
async def test_robots_ride_over_tls_and_only_the_robot_api_is_theirs(tmp_path) -> None:
    database_url = f"sqlite+aiosqlite:///{tmp_path / 'tls.db'}"
    async with running_router(tmp_path) as router:
        robot_config = client_tls_config(tmp_path, router.ca)
        broker_zenoh = ZenohSettings(mode="client", connect=[router.tcp])
        async with (
            emulated_site(SITE) as (_, site),
            running_broker(database_url, site, zenoh=broker_zenoh),
        ):
            token = await make_token(database_url, robot="amr-1")
            link = await BrokerLink.open(
                SITE.name, token, connect=[router.tls], robot_id="amr-1",
                config_file=robot_config,
            )  # fmt: skip
            try:
                async with link.rides() as feed:
                    await asyncio.sleep(0.5)  # the subscription reaches the broker
                    ride, created = await link.request_ride("tls-1", origin="2", destination="0")
                    assert created and ride.robot_id == "amr-1"
                    async with asyncio.timeout(10):
                        published = await anext(feed)
                    assert published.id == ride.id
                    assert (await link.ride(ride.id)).id == ride.id
                    assert (await link.cancel(ride.id)).state == "cancelled"
            finally:
                await link.aclose()
            await _robots_cannot_leave_the_robot_api(router.tls, router.tcp, robot_config)


async def _robots_cannot_leave_the_robot_api(tls: str, tcp: str, robot_config: Path) -> None:
    service = await asyncio.to_thread(session, tcp)
    robot = await asyncio.to_thread(session, tls, robot_config)
    try:
        # a service's queryable outside the robot API is out of a robot's reach
        service.declare_queryable("sim/**", lambda q: q.reply(q.key_expr, b"truth"))
        # a robot cannot stand in for the broker, nor forge a car's state
        robot.declare_queryable(
            keys.ride_request_key(SITE.name), lambda q: q.reply(q.key_expr, b"x")
        )
        forged = threading.Event()
        car_key = keys.elevator_key(SITE.name, "E1")
        service.declare_subscriber(car_key, lambda s: forged.set())
        await asyncio.sleep(0.5)

        def replies(sess: zenoh.Session, key: str) -> list[bytes]:
            return [r.ok.payload.to_bytes() for r in sess.get(key, timeout=2.0) if r.ok]

        assert await asyncio.to_thread(replies, service, "sim/x/truth") == [b"truth"]
        assert await asyncio.to_thread(replies, robot, "sim/x/truth") == []
        assert await asyncio.to_thread(replies, service, keys.ride_request_key(SITE.name)) == []
        robot.put(car_key, b"{}")
        await asyncio.sleep(1.0)
        assert not forged.is_set()
        service.put(car_key, b"{}")  # the subscriber is there: a service's put reaches it
        await wait_for(lambda: _is_set(forged), within_s=5)
    finally:
        robot.close()
        service.close()


async def _is_set(event: threading.Event) -> bool:
    return event.is_set()


async def test_plain_tcp_and_an_untrusted_certificate_are_refused(tmp_path) -> None:
    async with running_router(tmp_path) as router:
        plain = router.tls.replace("tls/", "tcp/")
        with pytest.raises(BrokerUnreachable):
            await BrokerLink.open(SITE.name, "t", connect=[plain], robot_id="amr-1", timeout_s=2)
        other_ca = make_ca(tmp_path / "other-ca", "someone else's CA")
        with pytest.raises(BrokerUnreachable):
            await BrokerLink.open(
                SITE.name, "t", connect=[router.tls], robot_id="amr-1", timeout_s=2,
                config_file=client_tls_config(tmp_path, other_ca),
            )  # fmt: skip
        # the right CA gets in (no broker here: the link opens, that is all)
        link = await BrokerLink.open(
            SITE.name, "t", connect=[router.tls], robot_id="amr-1",
            config_file=client_tls_config(tmp_path, router.ca),
        )  # fmt: skip
        await link.aclose()


def test_the_router_command_says_what_is_wrong(tmp_path, capsys) -> None:
    assert main(["zenoh-router", "--config", str(tmp_path / "missing.json5")]) == 2
    assert "cannot start the zenoh router from" in capsys.readouterr().err
    config = ROOT / "deploy/zenoh/router.json5"
    assert main(["zenoh-router", "--config", str(config), "--set", "listen"]) == 2
    assert "--set takes KEY=JSON5, not 'listen'" in capsys.readouterr().err
