"""The broker's sub-commands, run in-process through `broker.cli.main`."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from broker.auth.exceptions import InvalidToken
from broker.auth.service import authenticate
from broker.cli import main
from broker.db import create_engine, create_sessionmaker, current_revision, head_revision


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(argv)
    out, err = capsys.readouterr()
    return status, out, err


def _authenticates(url: str, token: str) -> bool:
    async def check() -> bool:
        engine = create_engine(url)
        try:
            async with create_sessionmaker(engine)() as session:
                principal = await authenticate(session, token=token)
                return principal.credential_id > 0
        finally:
            await engine.dispose()

    return asyncio.run(check())


def test_migrate(empty_database_url: str, capsys: pytest.CaptureFixture[str]) -> None:
    status, out, err = _run(["migrate", "--database-url", empty_database_url], capsys)
    assert (status, out) == (0, "")
    assert len(err.splitlines()) == 1 and "from empty to revision" in err
    assert asyncio.run(current_revision(empty_database_url)) == head_revision()

    status, out, err = _run(["migrate", "--database-url", empty_database_url], capsys)
    assert (status, out) == (0, "")
    assert "up to date" in err


def test_token_create_prints_the_token_alone(
    empty_database_url: str, capsys: pytest.CaptureFixture[str]
) -> None:
    db = ["--database-url", empty_database_url]
    status, out, _ = _run(["token", "create", "--robot", "r1", *db], capsys)
    assert status == 0
    lines = out.splitlines()
    assert len(lines) == 1 and lines[0].startswith("feb_") and out == lines[0] + "\n"
    assert _authenticates(empty_database_url, lines[0])

    status, out, _ = _run(
        ["token", "create", "--operator", "alice", "--role", "admin", *db], capsys
    )
    assert status == 0 and len(out.splitlines()) == 1
    assert _authenticates(empty_database_url, out.strip())


def test_token_create_needs_a_valid_role(
    empty_database_url: str, capsys: pytest.CaptureFixture[str]
) -> None:
    db = ["--database-url", empty_database_url]
    status, out, err = _run(["token", "create", "--operator", "bob", *db], capsys)
    assert (status, out) == (2, "") and "--role" in err
    status, out, err = _run(["token", "create", "--robot", "r1", "--role", "admin", *db], capsys)
    assert (status, out) == (2, "") and "--role" in err
    with pytest.raises(SystemExit):
        main(["token", "create", "--operator", "bob", "--role", "root", *db])


def test_token_list_and_revoke(empty_database_url: str, capsys: pytest.CaptureFixture[str]) -> None:
    db = ["--database-url", empty_database_url]
    _, robot_token, _ = _run(["token", "create", "--robot", "r1", *db], capsys)
    _, viewer_token, _ = _run(
        ["token", "create", "--operator", "vi", "--role", "viewer", *db], capsys
    )

    status, out, _ = _run(["token", "list", *db], capsys)
    assert status == 0
    header, *rows = out.splitlines()
    assert header.split()[:5] == ["ID", "PREFIX", "KIND", "SUBJECT", "ROLE"]
    assert [row.split()[:5] for row in rows] == [
        ["1", robot_token[:12], "robot", "r1", "robot"],
        ["2", viewer_token[:12], "operator", "vi", "viewer"],
    ]
    assert robot_token.strip() not in out and viewer_token.strip() not in out

    status, out, err = _run(["token", "revoke", "1", *db], capsys)
    assert (status, out) == (0, "") and "revoked" in err
    with pytest.raises(InvalidToken, match="revoked"):
        _authenticates(empty_database_url, robot_token.strip())
    assert _authenticates(empty_database_url, viewer_token.strip())
    _, out, _ = _run(["token", "list", *db], capsys)
    assert out.splitlines()[1].split()[6] != "-"  # REVOKED column is set

    status, _, err = _run(["token", "revoke", "99", *db], capsys)
    assert status == 2 and "99" in err


def test_serve_with_a_bad_site_file(
    tmp_path: Path, empty_database_url: str, capsys: pytest.CaptureFixture[str]
) -> None:
    site = tmp_path / "broken-site.yaml"
    site.write_text("name: lab\nfloors: []\n", encoding="utf-8")
    status, out, err = _run(
        ["serve", "--site", str(site), "--database-url", empty_database_url], capsys
    )
    assert (status, out) == (2, "")
    assert "broken-site.yaml" in err and "floors" in err
    # nothing was started, not even the migration
    assert asyncio.run(current_revision(empty_database_url)) is None

    status, _, err = _run(["serve", "--site", str(tmp_path / "missing.yaml")], capsys)
    assert status == 2 and "missing.yaml" in err


def test_unreachable_database_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    url = "postgresql+asyncpg://postgres@127.0.0.1:1/nothing"
    status, out, err = _run(["token", "list", "--database-url", url], capsys)
    assert (status, out) == (2, "")
    assert len(err.splitlines()) == 1 and "cannot use the database" in err


def test_tokens_created_and_revoked_are_audited(
    empty_database_url: str, capsys: pytest.CaptureFixture[str]
) -> None:
    db = ["--database-url", empty_database_url]
    assert _run(["token", "create", "--operator", "ana", "--role", "admin", *db], capsys)[0] == 0
    assert _run(["token", "create", "--robot", "amr-1", *db], capsys)[0] == 0
    assert _run(["token", "revoke", "1", *db], capsys)[0] == 0
    status, _, err = _run(["token", "create", "--robot", "bad id!", *db], capsys)
    assert status == 2 and "robot id 'bad id!'" in err

    async def audit() -> list[tuple[str, str, str]]:
        from sqlalchemy import select

        from broker.audit.models import AuditRow

        engine = create_engine(empty_database_url)
        try:
            async with create_sessionmaker(engine)() as session:
                rows = await session.scalars(select(AuditRow).order_by(AuditRow.id))
                return [(r.actor, r.action, r.target) for r in rows]
        finally:
            await engine.dispose()

    assert asyncio.run(audit()) == [
        ("cli", "token.create", "operator:ana"),
        ("cli", "token.create", "robot:amr-1"),
        ("cli", "token.revoke", "operator:ana"),
    ]
