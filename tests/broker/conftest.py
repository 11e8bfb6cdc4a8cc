"""Fixtures of the broker's tests that several files share."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import _Databases


@pytest.fixture
def pg_url(tmp_path: Path) -> Iterator[str]:
    """A new PostgreSQL database for this test alone (the replica tests)."""
    databases = _Databases("postgresql", tmp_path)
    url = databases.new()
    try:
        yield url
    finally:
        databases.drop_all()
