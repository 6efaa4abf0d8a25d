"""The one map between the engine's level numbers and the stored level names."""
from __future__ import annotations

from schemas.alarms import AlarmLevel, level_name, level_number


def test_level_map_round_trips_and_orders() -> None:
    assert [level_name(n) for n in (0, 1, 2)] == [None, AlarmLevel.alert.value, AlarmLevel.danger.value]
    assert all(level_number(level_name(n)) == n for n in (0, 1, 2))
    assert level_number("danger") > level_number("alert") > level_number(None) == level_number("bogus") == 0
