"""``elevator-broker emulate`` as a user runs it: a real process, a real TCP client, Ctrl-C."""

from __future__ import annotations

import asyncio
import signal
import sys
from pathlib import Path

import pytest

from broker.cli import build_parser
from site_model import CommandError
from tests.elevator_adapters.conftest import SITE_FILE, free_port


def test_emulate_is_registered_with_its_options() -> None:
    args = build_parser().parse_args(
        ["emulate", "--site", "x.yaml", "--people-rate", "2", "--seed", "3", "--speedup", "10"]
    )
    assert (args.people_rate, args.seed, args.speedup, args.zenoh) == (2.0, 3, 10.0, "peer")
    assert callable(args.func)


def test_the_device_limits_are_options() -> None:
    argv = ["emulate", "--site", str(SITE_FILE), "--max-clients", "2", "--idle-timeout", "9"]
    args = build_parser().parse_args(argv)
    assert (args.max_clients, args.idle_timeout) == (2, 9.0)
    args = build_parser().parse_args(["emulate", "--site", str(SITE_FILE), "--max-clients", "0"])
    with pytest.raises(CommandError, match="max-clients"):
        args.func(args)


def test_bad_site_is_a_user_error(tmp_path: Path) -> None:
    args = build_parser().parse_args(["emulate", "--site", str(tmp_path / "missing.yaml")])
    with pytest.raises(CommandError, match="cannot read the site file"):
        args.func(args)


def test_bad_speedup_is_a_user_error() -> None:
    args = build_parser().parse_args(["emulate", "--site", str(SITE_FILE), "--speedup", "0"])
    with pytest.raises(CommandError, match="speedup"):
        args.func(args)


async def test_emulate_serves_the_device_until_interrupted(tmp_path: Path) -> None:
    port = free_port()
    site_file = tmp_path / "site.yaml"
    site_file.write_text(SITE_FILE.read_text().replace("port: 7101", f"port: {port}"))
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "broker.cli", "emulate", "--site", str(site_file),
        "--zenoh", "off", "--people-rate", "5", "--seed", "2", "--speedup", "10",
        stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    assert process.stderr is not None
    try:
        async with asyncio.timeout(20):
            while b"Ctrl-C to stop" not in await process.stderr.readline():
                pass
            reader, writer = await asyncio.open_connection("127.0.0.1", port)
            try:
                assert (await reader.readline()).startswith(b"HELLO versions=1 device=E1")
                writer.write(b"1 HELLO 1\n2 FLOOR 3\n")
                replies = [await reader.readline() for _ in range(3)]  # 2 replies, 1 event
                assert [r.split()[:2] for r in replies if not r.startswith(b"EVENT")] == [
                    [b"1", b"ACK"], [b"2", b"ACK"],
                ]  # fmt: skip
            finally:
                writer.close()
                await writer.wait_closed()
            process.send_signal(signal.SIGINT)
            assert await process.wait() == 130
    finally:
        if process.returncode is None:
            process.kill()
            await process.wait()
