"""The REST API fuzzed from its own OpenAPI document by schemathesis, with a robot's and an
admin's token, against a served broker with its elevators emulated (real TCP).

Fails on any 5xx, on an answer whose status or body the document does not describe, and on
a response of the wrong content type. Bounded: a fixed number of examples per operation and a
fixed seed, so a run is repeatable and takes about a minute.
"""

from __future__ import annotations

import asyncio
import shutil
import sys
from pathlib import Path

import httpx
import pytest

from site_model import load_site

from .broker.harness import emulated_site, make_token, running_broker

SITE = load_site(Path(__file__).resolve().parents[1] / "examples/paper-building/site.yaml")
CHECKS = ",".join(
    (
        "not_a_server_error",
        "status_code_conformance",
        "content_type_conformance",
        "response_schema_conformance",
    )
)
EXAMPLES = 25


def _schemathesis() -> str:
    found = shutil.which("st", path=str(Path(sys.executable).parent))
    assert found, "schemathesis is not installed (it is a dev dependency: ./dev setup)"
    return found


async def _fuzz(base_url: str, token: str, report: Path) -> tuple[int, str]:
    process = await asyncio.create_subprocess_exec(
        _schemathesis(), "run", f"{base_url}/openapi.json",
        "--header", f"Authorization: Bearer {token}",
        "--checks", CHECKS,
        "--max-examples", str(EXAMPLES), "--seed", "1", "--workers", "1",
        "--exclude-path", "/api/v1/events",  # an endless stream: tested in test_stream.py
        "--request-timeout", "10", "--no-color",
        "--report", "junit", "--report-dir", str(report),
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )  # fmt: skip
    output, _ = await process.communicate()
    return process.returncode or 0, output.decode(errors="replace")


@pytest.mark.slow
@pytest.mark.parametrize("who", ["robot", "admin"])
async def test_the_api_answers_every_generated_request_as_its_document_says(
    empty_database_url, tmp_path, who
) -> None:
    async with emulated_site(SITE) as (_, site), running_broker(empty_database_url, site) as b:
        admin = await make_token(b.database_url)
        token = admin
        if who == "robot":
            async with httpx.AsyncClient(base_url=b.url) as client:
                answer = await client.post(
                    "/api/v1/robots",
                    json={"id": "amr-fuzz", "footprint_m2": 0.4},
                    headers={"Authorization": f"Bearer {admin}"},
                )
                token = answer.json()["token"]
        code, output = await _fuzz(b.url, token, tmp_path / "report")
    assert code == 0, output[-6000:]
