"""Search strategies as pure state machines: :class:`Observation` in, :class:`Decision` out.

The fast simulator and the onboard agent run these same objects.

- :class:`SweepSearch` -- the proposed sweep and search (seed section 3.2);
- :class:`RandomSearch`, :class:`AttractiveSearch` -- the baselines of seed section 4.
"""

from mission.strategies.attractive import AttractiveSearch
from mission.strategies.observation import (
    Command,
    Decision,
    FollowMission,
    GoTo,
    Hold,
    Land,
    Observation,
    Strategy,
)
from mission.strategies.random_search import RandomSearch
from mission.strategies.sweep_search import SweepSearch

ALGORITHMS = ("sweep-search", "random", "attractive")

__all__ = [
    "ALGORITHMS",
    "AttractiveSearch",
    "Command",
    "Decision",
    "FollowMission",
    "GoTo",
    "Hold",
    "Land",
    "Observation",
    "RandomSearch",
    "Strategy",
    "SweepSearch",
]
