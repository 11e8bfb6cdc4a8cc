"""The operators' dashboard in a real browser: Debian's Chromium, headless, driven by
Playwright, against a real broker (uvicorn over TCP) with the emulated cars of the paper
building. Screenshots go to `.artifacts/screenshots/` (gitignored)."""

from __future__ import annotations

import time
from collections.abc import AsyncIterator
from contextlib import AsyncExitStack
from pathlib import Path

import pytest
from playwright.async_api import Page, async_playwright, expect

from site_model import load_site
from tests.broker.harness import (
    Broker,
    emulated_site,
    free_port,
    make_token,
    running_broker,
    wait_for,
)

ROOT = Path(__file__).resolve().parents[2]
SITE = load_site(ROOT / "examples/paper-building/site.yaml")
SHOTS = ROOT / ".artifacts" / "screenshots"
CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def _chromium() -> None:
    assert CHROMIUM.exists(), f"no {CHROMIUM}: `./dev test` installs it (apt-get install chromium)"


@pytest.fixture
async def site():
    async with emulated_site(SITE) as (_, bound):
        yield bound


@pytest.fixture
async def broker(empty_database_url, site) -> AsyncIterator[Broker]:
    async with running_broker(empty_database_url, site) as running:
        yield running


@pytest.fixture
async def browser_page(tmp_path) -> AsyncIterator[Page]:
    async with async_playwright() as playwright:
        context = await playwright.chromium.launch_persistent_context(
            str(tmp_path / "profile"),
            executable_path=str(CHROMIUM),
            headless=True,
            args=ARGS,
            viewport={"width": 1280, "height": 1000},
        )
        try:
            page = context.pages[0] if context.pages else await context.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda error: errors.append(str(error)))
            yield page
            assert not errors, errors
        finally:
            await context.close()


async def shot(page: Page, name: str) -> None:
    SHOTS.mkdir(parents=True, exist_ok=True)
    await page.screenshot(path=str(SHOTS / f"{name}.png"), full_page=True)


async def log_in(page: Page, broker: Broker, token: str) -> None:
    await page.goto(broker.url + "/")
    await page.fill("#token", token)
    await page.click("#login-form button[type=submit]")


async def live(page: Page, broker: Broker, role: str = "operator") -> str:
    token = await make_token(broker.database_url, role=role)
    await log_in(page, broker, token)
    await expect(page.locator("#connection")).to_have_text("live")
    return token


async def robot(broker: Broker, robot_id: str) -> str:
    async with broker.client(await make_token(broker.database_url)) as admin:
        answer = await admin.post("/api/v1/robots", json={"id": robot_id})
        assert answer.status_code == 201, answer.text
        return answer.json()["token"]


async def ask_ride(broker: Broker, token: str, **extra) -> dict:
    body = {"client_request_id": "c1", "origin": "2", "destination": "0", **extra}
    async with broker.client(token) as client:
        answer = await client.post("/api/v1/rides", json=body)
        assert answer.status_code == 201, answer.text
        return answer.json()


async def connected(broker: Broker) -> bool:
    async with broker.client(await make_token(broker.database_url)) as admin:
        return (await admin.get("/api/v1/elevators/E1")).json()["health"] == "connected"


async def confirm(page: Page) -> None:
    dialog = page.locator("#confirm")
    await expect(dialog).to_be_visible()
    await dialog.locator("#confirm-ok").click()


async def test_the_page_shows_every_car_and_a_new_ride_appears_within_a_second(
    broker, browser_page
) -> None:
    page = browser_page
    await live(page, broker)
    for car in SITE.elevators:
        await expect(page.locator(f"#car-{car.id}")).to_be_visible()
        await expect(page.locator(f'svg g.car[data-car="{car.id}"]')).to_have_count(1)
    assert "feb_" not in page.url
    token = await robot(broker, "amr-1")
    await wait_for(lambda: connected(broker))
    ride = await ask_ride(broker, token, at_hall=True)
    started = time.monotonic()
    row = page.locator(f'#queue-E1 [data-ride="{ride["id"]}"]')
    await expect(row).to_be_visible(timeout=1000)
    print(f"a new ride showed in the page {time.monotonic() - started:.3f} s after its answer")
    await expect(page.locator('svg .robot[data-robot="amr-1"]')).to_have_count(1)
    await expect(page.locator('#robots tr[data-robot="amr-1"]')).to_contain_text("car_called")
    await shot(page, "live-ride")


async def test_an_operators_actions_take_effect_and_are_audited(broker, browser_page) -> None:
    page = browser_page
    await live(page, broker)
    admin = broker.client(await make_token(broker.database_url))

    # release a door hold: a robot told to enter loses its ride
    token = await robot(broker, "amr-1")
    await wait_for(lambda: connected(broker))
    ride = await ask_ride(broker, token, at_hall=True)
    async with broker.client(token) as client:
        seen = await client.post(
            f"/api/v1/rides/{ride['id']}/observations", json={"observation": "door_open"}
        )
        assert seen.json()["state"] == "boarding"
    release = page.locator("#car-E1 button.release")
    await expect(release).to_be_enabled()
    await release.click()
    await confirm(page)
    await expect(page.locator("#result")).to_have_text("E1's door is released")
    async with admin:
        ended = (await admin.get(f"/api/v1/rides/{ride['id']}")).json()
        assert ended["state"] == "failed"
        await expect(page.locator('#alerts [data-kind="failed"]')).to_contain_text("released")
        released = page.locator('#audit tr[data-action="elevator.release_holds"]')
        await expect(released).to_have_count(1)

        # cancel a queued ride
        other = await robot(broker, "amr-2")
        queued = await ask_ride(broker, other)
        row = page.locator(f'#queue-E1 [data-ride="{queued["id"]}"]')
        await row.locator("button.cancel").click()
        await confirm(page)
        await expect(page.locator("#result")).to_contain_text("cancelled")
        assert (await admin.get(f"/api/v1/rides/{queued['id']}")).json()["state"] == "cancelled"
        await expect(page.locator(f'#audit tr[data-target="{queued["id"]}"]')).to_contain_text(
            "ride.cancel"
        )

        # a mode: asked, then done, then shown and audited
        await page.select_option("#mode-E1", "fire")
        await page.fill("#reason-E1", "drill")
        await page.click("#car-E1 button.set-mode")
        await page.locator("#confirm button[value=cancel]").click()
        await expect(page.locator("#result")).to_have_text("nothing changed")
        assert (await admin.get("/api/v1/elevators/E1")).json()["mode"] == "normal"
        await page.click("#car-E1 button.set-mode")
        await confirm(page)
        await expect(page.locator("#result")).to_have_text("E1 is now fire")
        assert (await admin.get("/api/v1/elevators/E1")).json()["mode"] == "fire"
        audited = page.locator('#audit tr[data-action="elevator.mode"]')
        await expect(audited).to_contain_text("drill")
        await expect(page.locator('#alerts [data-kind="mode"]')).to_contain_text("E1 is fire")
        await expect(page.locator("#car-E1")).to_have_attribute("data-mode", "fire")
    await shot(page, "operator-actions")


async def test_a_viewer_sees_everything_and_can_change_nothing(broker, browser_page) -> None:
    page = browser_page
    token = await live(page, broker, role="viewer")
    await expect(page.locator("#whoami")).to_contain_text("read only")
    for button in await page.locator("#cars button").all():
        await expect(button).to_be_disabled()
    await expect(page.locator("#mode-E1")).to_be_disabled()
    robot_token = await robot(broker, "amr-1")
    ride = await ask_ride(broker, robot_token)
    row = page.locator(f'#queue-E1 [data-ride="{ride["id"]}"]')
    await expect(row.locator("button.cancel")).to_be_disabled()
    # and the API refuses what the page does not offer
    async with broker.client(token) as viewer:
        mode = await viewer.put("/api/v1/elevators/E1/mode", json={"mode": "fire"})
        assert mode.status_code == 403
        cancel = await viewer.post(f"/api/v1/rides/{ride['id']}/cancel", json={})
        assert cancel.status_code == 403
        assert (await viewer.post("/api/v1/elevators/E1/holds/release")).status_code == 403
    await shot(page, "viewer")


async def test_a_tablet_and_a_keyboard_are_enough(broker, browser_page) -> None:
    page = browser_page
    await page.set_viewport_size({"width": 768, "height": 1024})  # a tablet held upright
    await page.goto(broker.url + "/")
    await page.focus("#token")
    await page.keyboard.type(await make_token(broker.database_url, role="operator"))
    await page.keyboard.press("Enter")
    await expect(page.locator("#connection")).to_have_text("live")
    assert await page.evaluate("document.documentElement.scrollWidth <= innerWidth")
    await page.focus("#mode-E1")
    await page.keyboard.press("Tab")  # the reason
    await page.keyboard.type("inspection")
    await page.keyboard.press("Tab")  # Set mode
    assert await page.evaluate("document.activeElement.classList.contains('set-mode')")
    await page.keyboard.press("Enter")
    await expect(page.locator("#confirm")).to_be_visible()
    await page.keyboard.press("Escape")  # the dialog asks, Esc says no
    await expect(page.locator("#result")).to_have_text("nothing changed")
    await page.focus("#mode-E1")
    await page.keyboard.press("End")  # the last mode: operator_hold
    await page.focus("#car-E1 button.set-mode")
    await page.keyboard.press("Enter")
    await page.keyboard.press("Enter")  # "Yes, do it" has the focus
    await expect(page.locator("#result")).to_have_text("E1 is now operator_hold")
    await shot(page, "tablet")


async def test_a_robot_token_is_refused_at_login(broker, browser_page) -> None:
    page = browser_page
    token = await robot(broker, "amr-1")
    await log_in(page, broker, token)
    await expect(page.locator("#login-error")).to_contain_text("robot")
    await expect(page.locator("#dashboard")).to_be_hidden()
    assert await page.evaluate("sessionStorage.length") == 0
    await log_in(page, broker, "feb_" + "x" * 43)
    await expect(page.locator("#login-error")).to_have_text("unknown or revoked token")


async def test_the_page_survives_a_broker_restart(empty_database_url, site, browser_page) -> None:
    page = browser_page
    port = free_port()
    async with AsyncExitStack() as stack:
        first = await stack.enter_async_context(running_broker(empty_database_url, site, port=port))
        await live(page, first)
        token = await robot(first, "amr-1")
    # the broker is down: the page says so
    await expect(page.locator("#connection")).to_have_attribute("data-state", "reconnecting")
    await expect(page.locator("#connection")).to_contain_text("disconnected")
    await shot(page, "disconnected")
    async with running_broker(empty_database_url, site, port=port) as second:
        await expect(page.locator("#connection")).to_have_text("live", timeout=10_000)
        ride = await ask_ride(second, token)
        row = page.locator(f'#queue-E1 [data-ride="{ride["id"]}"]')
        await expect(row).to_be_visible(timeout=1000)
        await page.reload()  # a reload keeps the session (no new login) and shows the same
        await expect(page.locator("#connection")).to_have_text("live")
        await expect(row).to_be_visible()
    await shot(page, "after-restart")
