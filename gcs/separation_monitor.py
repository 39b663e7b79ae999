"""The control center's separation monitor: every pair's separation from the shared tracks.

Fed every drone's latest track (:class:`gcs.agent.DroneTrack`, refreshed at each agent step),
it counts the pairs that lose separation and those predicted to
(:func:`mission.separation.pair_separations`), each once per episode, says so in one line
(the live view's event list, the log), and keeps the closest pair with the phases the two
drones were in, for ``result.json``. It watches; the agents' PCA detours act.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from mission.separation import DroneState, pair_separations

PREDICTION_HORIZON_S = 10.0
"""Losses predicted further ahead are not warned of: constant-velocity predictions over a lane
end's turn are mostly wrong, and PCA acts on conflicts within its own horizon anyway."""


class SeparationMonitor:
    def __init__(self, *, d_safe_m: float, vertical_separation_m: float, home_zone_m: float,
                 notify: Callable[[str], None]) -> None:
        self.d_safe_m = d_safe_m
        self.vertical_separation_m = vertical_separation_m
        self.home_zone_m = home_zone_m
        self.notify = notify
        self.losses = 0
        self.warnings = 0
        self.closest: dict[str, Any] | None = None
        self._lost: set[tuple[int, int]] = set()
        self._predicted: set[tuple[int, int]] = set()
        self._seen: dict[int, float] = {}

    def update(self, t_s: float, tracks: Mapping[int, Any], homes_m: Mapping[int, Any],
               phases: Mapping[int, str]) -> None:
        """``tracks``: drone -> its latest track; ``homes_m``: drone -> home (local metres);
        only the drones in ``phases`` (the flying ones) are judged."""
        seen = {k: tr.t_s for k, tr in tracks.items() if k in phases}
        if seen == self._seen:
            return  # nothing new since the last pass
        self._seen = seen
        states = [DroneState(drone=k, position_m=tr.position_m, velocity_m_s=tr.velocity_m_s,
                             alt_m=tr.alt_m, phase=phases[k],
                             near_home=homes_m.get(k) is None or math.dist(
                                 tr.position_m, homes_m[k]) <= self.home_zone_m)
                  for k, tr in sorted(tracks.items()) if k in phases]
        pairs = pair_separations(states, d_safe_m=self.d_safe_m,
                                 vertical_separation_m=self.vertical_separation_m,
                                 horizon_s=PREDICTION_HORIZON_S)
        lost, predicted = set(), set()
        for p in pairs:
            a, b = p.drones
            if self.closest is None or p.horizontal_m < self.closest["horizontal_m"]:
                self.closest = {"horizontal_m": round(p.horizontal_m, 1),
                                "vertical_m": None if p.vertical_m is None
                                else round(p.vertical_m, 1),
                                "drones": [a + 1, b + 1], "phases": list(p.phases),
                                "t": round(t_s, 1)}
            if p.lost:
                lost.add(p.drones)
                if p.drones not in self._lost:
                    self.losses += 1
                    self.notify(f"separation lost: drones {a + 1} and {b + 1} "
                                f"{p.horizontal_m:.0f} m apart ({p.phases[0]}, {p.phases[1]})")
            elif p.predicted:
                predicted.add(p.drones)
                if p.drones not in self._predicted:
                    self.warnings += 1
                    self.notify(f"separation: drones {a + 1} and {b + 1} predicted "
                                f"{p.pass_m:.0f} m apart in {p.tau_s:.0f} s "
                                f"({p.phases[0]}, {p.phases[1]})")
        self._lost, self._predicted = lost, predicted

    def summary(self) -> dict[str, Any]:
        return {"d_safe_m": self.d_safe_m, "vertical_separation_m": self.vertical_separation_m,
                "losses": self.losses, "warnings": self.warnings, "closest": self.closest}
