"""/api/v1/site: the building's floors and cars from the site file (any caller). The devices'
addresses are left out: a client draws the building, it does not talk to the devices."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Request
from pydantic import BaseModel, Field

from broker.auth.dependencies import require_robot_or_operator
from broker.auth.service import Principal
from broker.errors import ERROR_RESPONSES
from site_model import Site

router = APIRouter(tags=["site"], responses=ERROR_RESPONSES)


class FloorOut(BaseModel):
    name: str
    elevation: float = Field(description="height of the floor level, m")
    waypoints: list[str] = Field(description="the floor's waypoint names")


class CarOut(BaseModel):
    id: str
    floors: list[str] = Field(description="floors served")
    adapter: str = Field(description="tcp, mqtt or none")
    feedback: bool = Field(description="the device reports the car's floor and door")
    car_width_m: float
    car_depth_m: float
    door_width_m: float
    robots: int | None = Field(description="robots the car takes at once")
    area_m2: float | None = Field(description="floor area for robots, m²")


class SiteOut(BaseModel):
    name: str
    floors: list[FloorOut] = Field(description="bottom to top")
    elevators: list[CarOut]


@router.get("/site", response_model=SiteOut)
async def get_site(
    request: Request, _: Annotated[Principal, Depends(require_robot_or_operator("viewer"))]
) -> SiteOut:
    site: Site = request.app.state.site
    floors = sorted(site.floors, key=lambda f: f.elevation)
    return SiteOut(
        name=site.name,
        floors=[
            FloorOut(name=f.name, elevation=f.elevation, waypoints=list(f.waypoints))
            for f in floors
        ],
        elevators=[
            CarOut(
                id=e.id,
                floors=list(e.floors),
                adapter=e.adapter.type,
                feedback=e.feedback,
                car_width_m=e.car_width_m,
                car_depth_m=e.car_depth_m,
                door_width_m=e.door_width_m,
                robots=e.capacity.robots,
                area_m2=e.capacity.area_m2,
            )
            for e in site.elevators
        ],
    )
