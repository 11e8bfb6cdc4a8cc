"""The operators' dashboard: static files (index.html, app.js, style.css), hand-written, no
build step. A package so that an installed broker finds them (`ROOT`) wherever it runs; the
broker serves them at `/` (docs/dashboard.md)."""

from pathlib import Path

ROOT = Path(__file__).parent
