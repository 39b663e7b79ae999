"""Control-center helpers that need no vehicle."""

from __future__ import annotations

import pytest

from gcs.control_center import swept_fraction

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
