"""Control-center helpers that need no vehicle."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from gcs.commands_client import CommandTimeout
from gcs.control_center import TAKEOFF_ATTEMPTS, ControlCenter, swept_fraction

PATH = [(0.0, 0.0), (1000.0, 0.0), (1000.0, 500.0), (0.0, 500.0)]  # 2500 m


@pytest.mark.parametrize("index, position, expected", [
    (0, (0.0, -40.0), 0.0),          # still flying to the first waypoint
    (1, (250.0, 3.0), 0.1),          # a quarter of the first lane
    (2, (1000.0, 250.0), 0.5),       # half-way along the turn leg
    (3, (-50.0, 500.0), 1.0),        # beyond the last waypoint along its leg
    (4, None, 1.0),                  # mission complete
    (2, (1400.0, -100.0), 0.4),      # off the leg: projected and clipped to its start
])
def test_swept_share_is_the_path_length_flown(index, position, expected):
    assert swept_fraction(PATH, index, position) == pytest.approx(expected)


class _Vehicle:
    """Enough of gcs.vehicle.Vehicle for the take-off sequence: the first arm goes unanswered."""

    def __init__(self, *, unanswered: int, lost: bool = False) -> None:
        self.unanswered = unanswered
        self.is_lost = lost
        self.takeoffs = 0

    async def takeoff(self, alt_m, *, into_mission):
        self.takeoffs += 1
        if self.takeoffs <= self.unanswered:
            raise CommandTimeout("MAV_CMD_COMPONENT_ARM_DISARM on vehicle 1",
                                 "never answered (6 sends)", "check the link")

    async def set_current(self, seq):
        pass

    async def start_mission(self):
        pass

    async def wait_until(self, predicate, *, timeout_s, what):
        pass


def _center():
    notes: list[str] = []
    return SimpleNamespace(alt_m=30.0, notify=notes.append), notes


async def test_a_take_off_command_lost_on_every_retry_is_tried_again():
    center, notes = _center()
    v = _Vehicle(unanswered=1)
    await ControlCenter._take_off(center, 0, v)
    assert v.takeoffs == 2
    assert notes == ["drone 1: MAV_CMD_COMPONENT_ARM_DISARM on vehicle 1 never answered "
                     "(6 sends) (attempt 1); trying again"]


@pytest.mark.parametrize("vehicle", [_Vehicle(unanswered=1, lost=True),
                                     _Vehicle(unanswered=TAKEOFF_ATTEMPTS)],
                         ids=["heartbeat-lost", "every-attempt"])
async def test_a_silent_vehicle_still_fails_its_take_off(vehicle):
    center, _ = _center()
    with pytest.raises(CommandTimeout):
        await ControlCenter._take_off(center, 0, vehicle)
