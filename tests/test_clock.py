"""The control clock: monotonic (a wall-clock step moves nothing), scaled, and convertible."""

from __future__ import annotations

import pytest

from fleet_tasks import Clock


class Fake:
    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_a_wall_clock_step_does_not_move_control_time() -> None:
    mono, wall = Fake(100.0), Fake(1_700_000_000.0)
    clock = Clock(monotonic=mono, wall=wall)
    start = clock.now()
    wall.t -= 3600.0  # NTP steps the wall clock an hour back
    mono.t += 5.0
    assert clock.now() == pytest.approx(start + 5.0)


def test_speedup_scales_control_time_and_wall_conversion_round_trips() -> None:
    mono, wall = Fake(100.0), Fake(1_700_000_000.0)
    clock = Clock(speedup=12.0, monotonic=mono, wall=wall)
    start = clock.now()
    mono.t += 2.0
    assert clock.now() == pytest.approx(start + 24.0)
    assert clock.to_wall(start) == pytest.approx(1_700_000_000.0)
    assert clock.from_wall(clock.to_wall(clock.now())) == pytest.approx(clock.now())


def test_speedup_must_be_positive() -> None:
    with pytest.raises(ValueError, match="speedup must be positive"):
        Clock(speedup=0.0)


def test_a_time_saved_by_a_faster_run_is_in_the_past_of_the_next() -> None:
    mono, wall = Fake(100.0), Fake(1_700_000_000.0)
    first = Clock(speedup=10.0, monotonic=mono, wall=wall)
    mono.t += 30.0
    wall.t += 30.0
    saved = first.to_wall(first.now())  # 300 control seconds on, 30 real seconds on
    assert saved == pytest.approx(wall.t)
    mono.t += 5.0
    wall.t += 5.0  # a restart, 5 s later
    second = Clock(speedup=10.0, monotonic=mono, wall=wall)
    assert second.now() - second.from_wall(saved) == pytest.approx(50.0)  # 5 s at 10x ago
