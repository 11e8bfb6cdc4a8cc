"""Reading a site file: `load_site`, and `read_yaml` for every YAML file of ours.

`load_site` validates the whole file and raises `SiteFileError` whose message names the file and
the field (``site.yaml: elevators.0.capacity.robots: Input should be greater than or equal to
1``; checks across fields read ``site.yaml: elevators.0.floors: floor '7' is not declared``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from site_model.errors import SiteFileError
from site_model.schema import Site

__all__ = ["load_site", "read_yaml"]


def _problem(err: Any) -> str:
    """One validation error as ``field.path: message``; checks across fields name their own
    path in their message."""
    message = str(err["msg"]).removeprefix("Value error, ")
    location = ".".join(str(part) for part in err["loc"])
    return f"{location}: {message}" if location else message


def read_yaml(path: Path, *, what: str, error: type[Exception]) -> Any:
    """The parsed YAML document of `path`; `error` naming the file when it cannot be read
    (``site.yaml: cannot read the site file: No such file or directory``) or parsed."""
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise error(f"{path}: cannot read the {what}: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {exc}") from exc


def load_site(path: str | Path) -> Site:
    """Read and validate a site file. Raises `SiteFileError` naming the file and the field."""
    path = Path(path)
    raw = read_yaml(path, what="site file", error=SiteFileError)
    if not isinstance(raw, dict):
        raise SiteFileError(f"{path}: the site file must be a mapping at the top level")
    # top-level keys starting with "x-" are free for YAML anchors, as in docker-compose files
    raw = {k: v for k, v in raw.items() if not str(k).startswith("x-") and k != "base_dir"}
    try:
        return Site.model_validate({**raw, "base_dir": path.parent.resolve()})
    except ValidationError as exc:
        problems = "; ".join(_problem(err) for err in exc.errors(include_url=False))
        raise SiteFileError(f"{path}: {problems}") from exc
