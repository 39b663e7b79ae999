"""The control center's separation monitor: every pair's separation from the shared tracks.

Fed every drone's latest track (:class:`gcs.agent.DroneTrack`, refreshed at each agent step),
it counts the pairs that lose separation and those predicted to
(:func:`mission.separation.pair_separations`), each once per episode, says so in one line
(the live view's event list, the log), and keeps the closest pair with the phases the two
drones were in, for ``result.json``. The agents' PCA detours act first; a loss predicted within
:data:`mission.separation.ACT_WITHIN_S` anyway gets a hold with a climb
(:func:`mission.separation.separation_orders`), handed to ``act`` and counted.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from mission.separation import (
    ACT_WITHIN_S,
    DroneState,
    SeparationOrder,
    changed_orders,
    pair_separations,
    separation_orders,
)

PREDICTION_HORIZON_S = ACT_WITHIN_S
"""Losses predicted further ahead are not warned of (see :data:`ACT_WITHIN_S`)."""


class SeparationMonitor:
    def __init__(self, *, d_safe_m: float, vertical_separation_m: float, home_zone_m: float,
                 notify: Callable[[str], None], clearance_m: float | None = None,
                 alt_m: float = 0.0,
                 act: Callable[[int, SeparationOrder | None], None] | None = None) -> None:
        """``act(drone, order)``: hold ``drone`` as ``order`` says, or release it (None)."""
        self.d_safe_m = d_safe_m
        self.vertical_separation_m = vertical_separation_m
        self.home_zone_m = home_zone_m
        self.notify = notify
        self.clearance_m = d_safe_m if clearance_m is None else clearance_m
        self.alt_m = alt_m
        self.act = act
        self.holds: dict[int, SeparationOrder] = {}
        self.holds_given = 0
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
        if self.act is not None:
            self._keep_apart(states)

    def _keep_apart(self, states: list[DroneState]) -> None:
        assert self.act is not None
        new = separation_orders(states, self.holds, d_safe_m=self.d_safe_m,
                                clearance_m=self.clearance_m,
                                vertical_separation_m=self.vertical_separation_m,
                                act_within_s=ACT_WITHIN_S, alt_m=self.alt_m)
        released, given = changed_orders(self.holds, new)
        for k in released:
            self.act(k, None)
        for order in given:
            self.holds_given += 1
            self.notify(f"separation: drone {order.drone + 1} holds and climbs to "
                        f"{order.alt_m:.0f} m, clear of drone {order.other + 1}")
            self.act(order.drone, order)
        self.holds = new

    def summary(self) -> dict[str, Any]:
        return {"d_safe_m": self.d_safe_m, "vertical_separation_m": self.vertical_separation_m,
                "losses": self.losses, "warnings": self.warnings, "holds": self.holds_given,
                "closest": self.closest}
