"""`elevator-broker demo`, as the README runs it: the broker, the emulated cars and a simulated
robot in one process; its last line is the report; bad options are refused in one line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.broker.harness import free_port

BIN = Path(sys.executable).parent / "elevator-broker"


def run(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(BIN), *args], capture_output=True, text=True, timeout=timeout, check=False
    )


@pytest.mark.slow
def test_the_demo_runs_robots_to_their_floors_and_reports() -> None:
    done = run(
        "demo", "--headless", "--robots", "1", "--duration", "240", "--speedup", "8",
        "--port", "0", "--zenoh-listen", f"tcp/127.0.0.1:{free_port()}",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    last = done.stdout.strip().splitlines()[-1]
    report = dict(pair.split("=", 1) for pair in last.split())
    assert {"rides", "completed", "wrong_floor", "stuck"} <= report.keys()
    assert int(report["rides"]) >= 1 and report["completed"] == report["rides"], last
    assert (report["wrong_floor"], report["stuck"], report["robots"]) == ("0", "0", "1")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("demo", "--robots", "0"), "--robots must be 1..50"),
        (("demo", "--duration", "-5"), "--duration must be > 0"),
        (("demo", "--site", "/nonexistent/site.yaml"), "site.yaml"),
    ],
)
def test_bad_options_are_refused_in_one_line(args: tuple[str, ...], message: str) -> None:
    done = run(*args, timeout=60)
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
