"""Seedable link faults: loss, duplication, reordering, latency, an outage window, GPS noise.

Pure: :meth:`FaultInjector.schedule` takes a datagram and the vehicle time and returns when (and
how many times) it is delivered; nothing is sent here. Times are vehicle seconds, so a fault
scenario replays identically at any ``--speedup`` and under a fake clock.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from mission.errors import InvalidInput


@dataclass(frozen=True, kw_only=True)
class LinkFaults:
    """Fault rates of one link, applied to each direction separately."""

    loss: float = 0.0  # probability a datagram is dropped
    duplicate: float = 0.0  # probability a datagram is delivered twice
    reorder: float = 0.0  # probability a datagram is held back behind later ones
    latency_s: float = 0.0  # one-way delay, vehicle seconds
    reorder_delay_s: float = 0.05  # how long a reordered datagram is held back
    outage_s: tuple[float, float] | None = None  # (start, end): nothing passes

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            p = getattr(self, name)
            if not (math.isfinite(p) and 0.0 <= p <= 1.0):
                raise InvalidInput(f"--{name}", f"must be a probability in [0, 1], got {p}",
                                   "give e.g. 0.2")
        if not (math.isfinite(self.latency_s) and self.latency_s >= 0):
            raise InvalidInput("--latency-ms", f"must be >= 0, got {self.latency_s * 1e3}",
                               "give a delay in milliseconds")
        if self.outage_s is not None and not self.outage_s[0] <= self.outage_s[1]:
            raise InvalidInput("--outage", f"start {self.outage_s[0]} is after end "
                               f"{self.outage_s[1]}", "write --outage START,END in seconds")

    @property
    def is_clean(self) -> bool:
        return (self.loss == 0 and self.duplicate == 0 and self.reorder == 0
                and self.latency_s == 0 and self.outage_s is None)


NO_FAULTS = LinkFaults()


class FaultInjector:
    """Applies :class:`LinkFaults` to one direction of one link with its own seeded RNG."""

    def __init__(self, faults: LinkFaults, seed: int | str = 0) -> None:
        self.faults = faults
        self.rng = random.Random(seed)
        self.dropped = 0
        self.passed = 0

    def in_outage(self, now_s: float) -> bool:
        w = self.faults.outage_s
        return w is not None and w[0] <= now_s < w[1]

    def schedule(self, now_s: float) -> list[float]:
        """Delivery times for one datagram sent at ``now_s``: [] if lost, two if duplicated."""
        f = self.faults
        if f.is_clean:
            self.passed += 1
            return [now_s]
        if self.in_outage(now_s) or (f.loss and self.rng.random() < f.loss):
            self.dropped += 1
            return []
        self.passed += 1
        t = now_s + f.latency_s
        if f.reorder and self.rng.random() < f.reorder:
            t += f.reorder_delay_s * (1.0 + self.rng.random())
        out = [t]
        if f.duplicate and self.rng.random() < f.duplicate:
            out.append(t + 1e-4)
        return out


class GpsNoise:
    """Gaussian horizontal position noise (metres, 1 sigma) with a seeded RNG."""

    def __init__(self, sigma_m: float, seed: int | str = 0) -> None:
        if not (math.isfinite(sigma_m) and sigma_m >= 0):
            raise InvalidInput("--gps-noise-m", f"must be >= 0, got {sigma_m}",
                               "give a standard deviation in metres")
        self.sigma_m = sigma_m
        self.rng = random.Random(seed)

    def offset_m(self) -> tuple[float, float]:
        if self.sigma_m == 0:
            return (0.0, 0.0)
        return (self.rng.gauss(0.0, self.sigma_m), self.rng.gauss(0.0, self.sigma_m))
