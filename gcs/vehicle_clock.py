"""A vehicle's clock as the control center sees it: wall time times the measured rate.

A simulator asked to run S times real time does so only while it has the CPU: ArduPilot's
SITL ``--speedup`` and PX4's speed factor are targets, and four instances on two cores fall
well short of them (a booting instance runs slower still). Protocol timeouts and the agents'
waits are meant in the vehicle's seconds, as the autopilot's own timers are, so the clock
here advances at the rate the vehicle's ``time_boot_ms`` is seen to advance, measured over a
few wall seconds. Until there is a measurement, and whenever the vehicle falls silent (a
dead vehicle must still time out), it keeps the last rate, starting from the nominal one.
"""

from __future__ import annotations

from collections.abc import Callable

RATE_WINDOW_S = 2.0
"""Wall seconds of ``time_boot_ms`` samples behind one rate measurement."""
MIN_RATE_FRACTION = 0.05
"""The measured rate is kept within [this, 2] times the nominal one (a stall or a burst of
queued messages is not a clock)."""


class VehicleClock:
    """Monotonic vehicle seconds: ``clock()``; ``rate`` is vehicle seconds per wall second."""

    def __init__(self, nominal_rate: float, wall: Callable[[], float]) -> None:
        self.nominal_rate = nominal_rate
        self.rate = nominal_rate
        self._wall = wall
        self._wall_last = wall()
        self._now_s = 0.0
        self._window: tuple[float, float] | None = None  # (wall s, boot s) at its start

    def __call__(self) -> float:
        wall = self._wall()
        self._now_s += max(wall - self._wall_last, 0.0) * self.rate
        self._wall_last = wall
        return self._now_s

    def observe(self, time_boot_ms: int) -> None:
        """A message stamped ``time_boot_ms`` by the vehicle arrived now."""
        wall, boot_s = self._wall(), time_boot_ms / 1000.0
        if self._window is None or boot_s < self._window[1]:  # first sample, or a reboot
            self._window = (wall, boot_s)
            return
        wall0, boot0 = self._window
        if wall - wall0 < RATE_WINDOW_S:
            return
        self()  # bank the time run at the old rate
        measured = (boot_s - boot0) / (wall - wall0)
        self.rate = min(max(measured, MIN_RATE_FRACTION * self.nominal_rate),
                        2.0 * self.nominal_rate)
        self._window = (wall, boot_s)
