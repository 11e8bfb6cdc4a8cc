"""Take the README's picture of the dashboard (docs/img/dashboard.png) from a short demo run:
the broker with emulated cars, people and simulated robots (`elevator-broker demo`), an
operator's token, and Debian's Chromium.

    .venv/bin/python -m tests.web.readme_screenshot [--seconds 90] [--out docs/img/dashboard.png]
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

from tests.broker.harness import free_port
from tests.web.test_dashboard import ARGS, CHROMIUM

ROOT = Path(__file__).resolve().parents[2]
CLI = str(Path(sys.executable).with_name("elevator-broker"))


def wait_port(port: int) -> None:
    for _ in range(300):
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.1)
    raise SystemExit(f"the demo does not answer on port {port}")


def main(seconds: float, out: Path) -> None:
    folder = Path(tempfile.mkdtemp(prefix="dashboard-shot-"))
    database = f"sqlite+aiosqlite:///{folder / 'broker.db'}"
    port = free_port()
    demo = subprocess.Popen(
        [CLI, "demo", "--headless", "--port", str(port), "--database-url", database,
         "--robots", "4", "--speedup", "3", "--people-rate", "2", "--duration", "3600",
         "--zenoh-listen", f"tcp/127.0.0.1:{free_port()}"],
        cwd=ROOT, stdout=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        wait_port(port)
        token = subprocess.run(
            [CLI, "token", "create", "--operator", "ann", "--role", "operator",
             "--database-url", database],
            check=True, capture_output=True, text=True,
        ).stdout.strip()  # fmt: skip
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(
                executable_path=str(CHROMIUM), headless=True, args=ARGS
            )
            page = browser.new_page(viewport={"width": 1280, "height": 1400})
            page.goto(f"http://127.0.0.1:{port}/")
            page.fill("#token", token)
            page.click("#login-form button[type=submit]")
            page.wait_for_selector("#connection[data-state=live]")
            time.sleep(seconds)
            out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(out))
            browser.close()
        print(f"{out}: {out.stat().st_size // 1024} KiB")
    finally:
        demo.terminate()
        demo.wait(timeout=30)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=90.0, help="of the demo before the shot")
    parser.add_argument("--out", type=Path, default=ROOT / "docs/img/dashboard.png")
    options = parser.parse_args()
    main(options.seconds, options.out)
