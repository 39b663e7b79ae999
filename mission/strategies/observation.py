"""What a strategy sees and what it asks for: the interface between the strategies and a vehicle.

The same strategy objects run in the fast simulator and in the onboard agent against a real
autopilot, so commands are what an autopilot executes:

- :class:`FollowMission` -- fly the uploaded sweep path in AUTO, from waypoint ``from_index`` of
  the path (the agent maps it to the mission item with
  :func:`mission.mission_items.nav_index_of_waypoint` and sets MISSION_CURRENT);
- :class:`GoTo` -- a GUIDED position target at a ground speed;
- :class:`Hold` -- stop and hover where the vehicle is;
- :class:`Land` -- land where the vehicle is (the recovery's last step, :mod:`mission.recovery`).

A :class:`Decision` carries the command and the spots to report to the control center.
Frame: the area's local metres, x east and y north; times from the vehicle clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from mission.avoidance import Track
from mission.deployment import Spot

Vec = tuple[float, float]


@dataclass(frozen=True, kw_only=True, slots=True)
class Observation:
    """One sample of the vehicle's state and the world, taken every T_s of vehicle time.

    ``users`` is the latest USERS sample, None when no new one arrived since the last step.
    ``path_index`` is the waypoint of the sweep path the autopilot is flying to in AUTO (the
    mission's current item); ``len(path)`` once the last waypoint has been reached.
    ``detected`` holds every spot labelled detected by anyone (the control center's registry);
    ``neighbours`` the shared tracks of the other drones that might come close;
    ``searching`` the searches other drones are flying now.
    """

    t_s: float
    position_m: Vec
    velocity_m_s: Vec
    users: int | None
    path_index: int
    detected: tuple[Spot, ...] = ()
    neighbours: tuple[Track, ...] = ()
    searching: tuple[SearchInFlight, ...] = ()


@dataclass(frozen=True, kw_only=True, slots=True)
class SearchInFlight:
    """Another drone's search under way: where its encounter was, and its heading there."""

    drone: int
    encounter_m: Vec
    heading_rad: float


@dataclass(frozen=True, kw_only=True, slots=True)
class FollowMission:
    """Fly the uploaded path in AUTO starting at path waypoint ``from_index``."""

    from_index: int


@dataclass(frozen=True, kw_only=True, slots=True)
class GoTo:
    """GUIDED position target in the local frame, flown at ``speed_m_s``; at ``alt_m`` above
    home when given (a deployment transit's layer), else at the mission's altitude."""

    position_m: Vec
    speed_m_s: float
    alt_m: float | None = None


@dataclass(frozen=True, kw_only=True, slots=True)
class Hold:
    """Stop and hover in place (GUIDED hold / LOITER)."""


@dataclass(frozen=True, kw_only=True, slots=True)
class Land:
    """Land where the vehicle is (LAND mode; the autopilot disarms once down)."""


Command = FollowMission | GoTo | Hold | Land


@dataclass(frozen=True, kw_only=True, slots=True)
class Decision:
    """The command to fly now, and spots to send to the control center (usually none).

    ``reports`` are detections: the control center labels them detected and broadcasts them.
    ``candidates`` are deployment candidates that label nothing (a sweep's best sample).
    """

    command: Command
    reports: tuple[Spot, ...] = ()
    candidates: tuple[Spot, ...] = ()


class Strategy(Protocol):
    """A pure state machine: observation in, decision out."""

    drone: int

    @property
    def phase(self) -> str:
        """A short name of the current state, e.g. ``"sweep"``, ``"arc"``, ``"done"``."""
        ...

    def step(self, obs: Observation) -> Decision: ...

    def deploy(self, position_m: Vec) -> None:
        """The control center's final order: fly to ``position_m`` and stay there."""
        ...
