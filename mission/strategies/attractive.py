"""Attractive search, the second baseline of seed section 4.

Movement is guided by inertia and by the drone's own best-known position (the sample where it
saw the most users), like a particle swarm without the social term:

    d <- normalise(INERTIA * d + ATTRACTION * r * g * u_best + JITTER * xi)

with u_best the unit vector to the best-known position, r uniform in [0, 1], xi a random unit
vector and g = (n_best - n) / n_best the share of the best count lost here, applied only when
more than eps_th users were lost (in the sparse background the drones wander; once they met a
cluster, leaving it pulls them back). Then the bounces of random search off the border and
other drones' coverage disks. The attraction keeps a drone near a cluster it met, at the price
of exploring less. The heading is updated every :data:`STEER_PERIOD_S` (a multicopter turns,
then flies straight), bounces happen whenever they are due.
"""

from __future__ import annotations

import math

from mission.strategies.observation import Observation, Vec
from mission.strategies.random_search import HeadingWalker

INERTIA = 1.0
ATTRACTION = 1.0
JITTER = 0.3
STEER_PERIOD_S = 10.0


class AttractiveSearch(HeadingWalker):
    _next_steer_s: float = 0.0

    def steers_at(self, t_s: float) -> bool:
        return t_s >= self._next_steer_s

    def quiet_horizon_s(self, t_s: float) -> float:
        return self._next_steer_s - t_s

    def steer(self, obs: Observation) -> Vec:
        hx, hy = self.heading
        if not self.steers_at(obs.t_s):
            return self.heading
        self._next_steer_s = obs.t_s + STEER_PERIOD_S
        dx, dy = INERTIA * hx, INERTIA * hy
        best = self.reporter.overall
        now = self.last_users
        if best is not None and now is not None and best[0] - now > self.reporter.threshold_users:
            bx = best[1][0] - obs.position_m[0]
            by = best[1][1] - obs.position_m[1]
            dist = math.hypot(bx, by)
            if dist > 0:
                pull = ATTRACTION * self.rng.random() * (best[0] - now) / best[0] / dist
                dx += pull * bx
                dy += pull * by
        a = self.rng.uniform(0.0, 2.0 * math.pi)
        dx += JITTER * math.cos(a)
        dy += JITTER * math.sin(a)
        norm = math.hypot(dx, dy)
        return (dx / norm, dy / norm) if norm > 0 else (hx, hy)
