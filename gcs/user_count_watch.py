"""The control center's watch on the user counts: a payload that falls silent is said, not hidden.

Every drone's agent steps on USERS samples (NAMED_VALUE_INT from the base-station payload); with
none the sweep flies on blind and finds nothing. A drone with no sample for ``gap_s`` of its own
vehicle time while it flies gets one warning line (the live view's event list, the log) and a
gap in ``result.json`` (``user_counts.gaps``: drone, mission time from and to, the end None
while it lasts); a sample ends the gap. A run that never had a single sample ends with a
non-zero exit (:class:`gcs.control_center.ControlCenter`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


class UserCountWatch:
    def __init__(self, *, gap_s: float, notify: Callable[[str], None]) -> None:
        self.gap_s = gap_s
        self.notify = notify
        self.gaps: list[dict[str, Any]] = []
        self._open: dict[int, dict[str, Any]] = {}  # drone -> its gap under way

    def update(self, drone: int, *, t_s: float | None, last_sample_t_s: float | None,
               first_t_s: float | None, launch_t_s: float) -> None:
        """Drone ``drone`` (0-based) stepped at vehicle time ``t_s``; its last sample was at
        ``last_sample_t_s`` (None: none yet, counted from its first step ``first_t_s``);
        ``launch_t_s``: its vehicle time at launch, for the mission times reported."""
        if t_s is None:
            return
        since = last_sample_t_s if last_sample_t_s is not None else first_t_s
        if since is None:
            return
        gap = self._open.get(drone)
        if t_s - since > self.gap_s:
            if gap is None:
                gap = {"drone": drone + 1, "from_t": round(since - launch_t_s, 1), "to_t": None}
                self._open[drone] = gap
                self.gaps.append(gap)
                self.notify(f"drone {drone + 1}: no user count for {t_s - since:.0f} s; the "
                            "payload (the user-count emulator) may be down: the sweep goes on "
                            "but cannot find users there")
        elif gap is not None:
            gap["to_t"] = round(since - launch_t_s, 1)
            del self._open[drone]
            self.notify(f"drone {drone + 1}: user counts again")

    def summary(self) -> dict[str, Any]:
        return {"gap_warn_s": self.gap_s, "gaps": self.gaps}
