"""Vehicle clocks: every rate and timeout of the mock runs in vehicle time, as ArduPilot SITL does.

:class:`ScaledClock` runs ``speedup`` times faster than a monotonic wall clock; :class:`FakeClock`
is advanced by hand in unit tests. Nothing here reads ``time.time()``: the Unix time a vehicle
reports in SYSTEM_TIME is its boot epoch plus vehicle time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

from mission.errors import InvalidInput


class Clock(Protocol):
    def now_s(self) -> float:
        """Seconds of vehicle time since the clock started (its 'boot')."""
        ...


class ScaledClock:
    """Vehicle time = ``speedup`` x monotonic wall time since construction."""

    def __init__(self, speedup: float = 1.0, *,
                 wall_s: Callable[[], float] = time.monotonic) -> None:
        if not speedup > 0:
            raise InvalidInput("--speedup", f"must be > 0, got {speedup}", "give e.g. 1, 5 or 10")
        self.speedup = float(speedup)
        self._wall_s = wall_s
        self._wall0_s = wall_s()

    def now_s(self) -> float:
        return (self._wall_s() - self._wall0_s) * self.speedup

    def wall_for_s(self, vehicle_s: float) -> float:
        """Wall seconds that ``vehicle_s`` of vehicle time take."""
        return vehicle_s / self.speedup


class FakeClock:
    """A clock that only moves when told to (unit tests)."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.t_s = float(start_s)
        self.speedup = 1.0

    def now_s(self) -> float:
        return self.t_s

    def advance(self, dt_s: float) -> float:
        self.t_s += dt_s
        return self.t_s
