"""Floor geometry files: the walls a floor's simulation casts laser rays against.

A small YAML file per floor (``examples/*/geometry/*.yaml``), specified in ``docs/maps.md``::

    format: fleet-elevator-broker/geometry
    version: 1
    frame: map
    walls:                        # polylines in the map frame, metres
      - {name: corridor-south, kind: wall, points: [[0, 0], [30, 0]]}
      - {name: office-front, kind: glass, points: [[5, 0], [7, 0]]}
    survey_path: [[1, 1.5], [29, 1.5]]   # where the map-building survey drives

``kind: glass`` walls are drawn for people but the laser does not see them. Elevator doors are
not drawn here: they are derived from the site's waypoints (`robot_agent.elevator_geometry`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from robot_agent.errors import GeometryError
from site_model import read_yaml

__all__ = ["GEOMETRY_FORMAT", "FloorGeometry", "load_geometry", "parse_geometry"]

FloatArray = NDArray[np.float64]
GEOMETRY_FORMAT = "fleet-elevator-broker/geometry"

Point = tuple[float, float]


class _Wall(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str = ""
    kind: Literal["wall", "glass"] = "wall"
    points: list[Point] = Field(min_length=2)

    @field_validator("points")
    @classmethod
    def _finite(cls, points: list[Point]) -> list[Point]:
        if not np.isfinite(np.asarray(points)).all():
            raise ValueError("wall points must be finite")
        return points


class _GeometryFile(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    format: Literal["fleet-elevator-broker/geometry"]
    version: Literal[1]
    frame: str = Field(default="map", min_length=1)
    walls: list[_Wall] = Field(min_length=1)
    survey_path: list[Point] = Field(default_factory=list)


@dataclass(frozen=True)
class FloorGeometry:
    """``walls``: opaque segments ``(S, 2, 2)`` (start, end); ``glass``: ``(G, 2, 2)``, invisible
    to the laser; ``survey_path``: ``(P, 2)`` polyline of the map survey."""

    walls: FloatArray
    glass: FloatArray
    survey_path: FloatArray
    frame: str = "map"


def _segments(polylines: list[list[Point]]) -> FloatArray:
    pieces = [np.stack((p[:-1], p[1:]), axis=1) for p in map(np.asarray, polylines)]
    return np.concatenate(pieces) if pieces else np.empty((0, 2, 2))


def parse_geometry(raw: object, *, where: str = "geometry") -> FloorGeometry:
    """Validate a parsed geometry document; `GeometryError` names `where` and the field."""
    try:
        doc = _GeometryFile.model_validate(raw)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(map(str, e['loc'])) or '(top level)'}: {e['msg']}"
            for e in exc.errors(include_url=False)
        )
        raise GeometryError(f"{where}: {problems}") from exc
    return FloorGeometry(
        walls=_segments([w.points for w in doc.walls if w.kind == "wall"]),
        glass=_segments([w.points for w in doc.walls if w.kind == "glass"]),
        survey_path=np.asarray(doc.survey_path, dtype=np.float64).reshape(-1, 2),
        frame=doc.frame,
    )


def load_geometry(path: str | Path) -> FloorGeometry:
    """Read and validate a floor geometry file."""
    path = Path(path)
    raw = read_yaml(path, what="geometry file", error=GeometryError)
    return parse_geometry(raw, where=str(path))
