"""docker-compose.yml as Debian's ``docker-compose config`` reads it (interpolated, merged), for
the tests that check it and for the native topology test, which runs its services' settings."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[2]
COMPOSE_FILE = ROOT / "docker-compose.yml"


def compose_config(*profiles: str) -> dict[str, Any]:
    """The resolved compose file, with the services of `profiles` too."""
    tool = shutil.which("docker-compose")
    assert tool is not None, "docker-compose is not installed (./dev test installs it)"
    args = [tool, "-f", str(COMPOSE_FILE)]
    for profile in profiles:
        args += ["--profile", profile]
    done = subprocess.run([*args, "config"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, f"docker-compose config failed:\n{done.stderr}"
    config: dict[str, Any] = yaml.safe_load(done.stdout)
    return config


def service_env(service: str) -> dict[str, str]:
    """The environment the compose file gives `service`."""
    env = compose_config("demo")["services"][service].get("environment") or {}
    return {k: "" if v is None else str(v) for k, v in env.items()}
