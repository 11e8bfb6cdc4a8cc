"""The site file: the example loads, and every kind of mistake names the file and the field."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from site_model import MqttAdapterSpec, SiteFileError, TcpAdapterSpec, load_site

EXAMPLE = Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml"


def test_the_paper_building_loads() -> None:
    site = load_site(EXAMPLE)
    assert [f.name for f in site.floors] == ["-1", "0", "1", "2", "3"]
    assert [e.id for e in site.elevators] == ["E1", "E2"]
    assert isinstance(site.elevator("E1").adapter, TcpAdapterSpec)
    assert site.elevator("E2").adapter.type == "none"
    for floor in site.floors:  # the hall's waypoints on every floor, from the YAML anchor
        assert {"WP-E1", "WP-E1I", "WP-E2", "WP-E2I", "WP-OFFICE"} <= set(floor.waypoints)
    assert "WP-LAB1" in site.floor("2").waypoints
    assert site.resolve(site.floor("2").map or "") == EXAMPLE.parent / "maps/typical.npz"


def _write(tmp_path: Path, raw: dict) -> Path:
    path = tmp_path / "site.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.fixture
def raw() -> dict:
    return yaml.safe_load(EXAMPLE.read_text())


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda r: r["elevators"][0]["floors"].append("7"),
            "elevators.0.floors: floor '7' is not declared",
        ),
        (
            lambda r: r["floors"][0]["waypoints"].pop("WP-E1"),
            "elevators.0: waypoint 'WP-E1' is missing on floor '-1'",
        ),
        (
            lambda r: r["elevators"][0].update(capacity={"robots": 0}),
            "elevators.0.capacity.robots: Input should be greater than or equal to 1",
        ),
        (
            lambda r: r["elevators"][0].update(capacity={}),
            "elevators.0.capacity: give robots, area_m2 or both",
        ),
        (lambda r: r["elevators"][0].update(adapter={"type": "bluetooth"}), "elevators.0.adapter"),
        (lambda r: r["elevators"][0]["adapter"].update(port=70000), "elevators.0.adapter.tcp.port"),
        (lambda r: r["floors"].append(dict(r["floors"][0])), "floors: a floor name is used twice"),
        (lambda r: r["elevators"][1].update(id="E1"), "elevators: an elevator id is used twice"),
        (
            lambda r: r["elevators"][0].update(speed=3),
            "elevators.0.speed: Extra inputs are not permitted",
        ),
        (
            lambda r: r["floors"][0]["waypoints"]["WP-E1"].update(x=float("nan")),
            "floors.0.waypoints.WP-E1.x",
        ),
        (
            lambda r: r["floors"][0]["waypoints"]["WP-E1"].update(y=3.2),
            "elevators.0: WP-E1 and WP-E1I on floor '-1' are 0.55 m apart",
        ),
    ],
)
def test_mistakes_name_the_file_and_the_field(tmp_path, raw, change, message) -> None:
    for floor in raw["floors"]:  # undo the anchors so that one floor can be changed alone
        floor["waypoints"] = {k: dict(v) for k, v in floor["waypoints"].items()}
    change(raw)
    path = _write(tmp_path, raw)
    with pytest.raises(SiteFileError) as caught:
        load_site(path)
    assert str(caught.value).startswith(f"{path}: ")
    assert message in str(caught.value)


def test_unreadable_and_malformed_files(tmp_path) -> None:
    with pytest.raises(SiteFileError, match="cannot read the site file"):
        load_site(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("floors: [\n")
    with pytest.raises(SiteFileError, match="not valid YAML"):
        load_site(bad)
    bad.write_text("- just\n- a list\n")
    with pytest.raises(SiteFileError, match="must be a mapping"):
        load_site(bad)


def test_an_mqtt_device_and_x_keys(tmp_path, raw) -> None:
    raw["elevators"][1]["adapter"] = {"type": "mqtt", "device_id": "E2"}
    raw["x-notes"] = {"anything": "goes"}
    site = load_site(_write(tmp_path, raw))
    adapter = site.elevator("E2").adapter
    assert isinstance(adapter, MqttAdapterSpec)
    assert (adapter.host, adapter.port, adapter.topic_prefix) == ("127.0.0.1", 1883, "elevators")
