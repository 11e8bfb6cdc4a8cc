"""A real zenoh router process from deploy/zenoh/router.json5 on free loopback ports, with a
test CA and router certificate made by ``openssl`` in a temporary folder."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path

from tests.broker.harness import free_port, port_open, wait_for

from .compose import ROOT

ROUTER_CONFIG = ROOT / "deploy/zenoh/router.json5"


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=60)


def make_ca(folder: Path, name: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    key, cert = folder / "ca.key", folder / "ca.pem"
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj",
             f"/CN={name}", "-keyout", str(key), "-out", str(cert))  # fmt: skip
    return cert


def make_router_cert(ca_folder: Path) -> tuple[Path, Path]:
    """A certificate for localhost and 127.0.0.1 signed by the CA in `ca_folder`."""
    key, csr, cert = (ca_folder / n for n in ("router.key", "router.csr", "router.pem"))
    ext = ca_folder / "router.ext"
    ext.write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=localhost",
             "-keyout", str(key), "-out", str(csr))  # fmt: skip
    _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca_folder / "ca.pem"),
             "-CAkey", str(ca_folder / "ca.key"), "-CAcreateserial", "-days", "2",
             "-extfile", str(ext), "-out", str(cert))  # fmt: skip
    return cert, key


def client_tls_config(folder: Path, ca: Path) -> Path:
    """A robot's zenoh configuration trusting `ca` (like deploy/zenoh/robot-tls.json5)."""
    path = folder / f"robot-{ca.parent.name}.json5"
    tls = {"root_ca_certificate": str(ca), "verify_name_on_connect": True}
    path.write_text(json.dumps({"transport": {"link": {"tls": tls}}}))
    return path


@dataclass
class Router:
    tls: str  # the robots' endpoint
    tcp: str  # the services' endpoint
    ca: Path
    process: asyncio.subprocess.Process


@asynccontextmanager
async def running_router(folder: Path) -> AsyncIterator[Router]:
    ca = make_ca(folder / "site-ca", "test site CA")
    cert, key = make_router_cert(ca.parent)
    tls_port, tcp_port = free_port(), free_port()
    endpoints = [f"tls/127.0.0.1:{tls_port}", f"tcp/127.0.0.1:{tcp_port}"]
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "broker.cli", "zenoh-router", "--config", str(ROUTER_CONFIG),
        "--set", f"listen/endpoints={json.dumps(endpoints)}",
        "--set", f"transport/link/tls/listen_certificate={json.dumps(str(cert))}",
        "--set", f"transport/link/tls/listen_private_key={json.dumps(str(key))}",
        stderr=asyncio.subprocess.DEVNULL,
    )  # fmt: skip
    try:
        await wait_for(lambda: port_open(tcp_port), within_s=30)
        yield Router(f"tls/localhost:{tls_port}", f"tcp/127.0.0.1:{tcp_port}", ca, process)
    finally:
        if process.returncode is None:
            process.terminate()
            await process.wait()
