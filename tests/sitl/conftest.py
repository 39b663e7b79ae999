"""Fixtures for the tests against real SITL autopilots (ArduCopter SITL, PX4 SIH).

They run when ``ARDUPILOT_SITL`` names an ArduCopter SITL binary and ``PX4_SITL`` the
``px4-sitl`` launcher (``.ci/run`` sets both when the autopilots sit beside the repository),
and are skipped with the reason otherwise. :func:`real_fleet` starts a
:class:`~sitl_mock.real_sitl.RealFleet` and always stops it at teardown, failed test or not;
each instance keeps its log under the test's ``tmp_path``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from sitl_mock.real_sitl import RealFleet

LAUNCH_DEG = (-35.3632, 149.1652)  # ArduPilot's usual SITL home (Canberra model flying field)
HOME_ALT_M = 584.0


def _binary_from(var: str, what: str) -> Path:
    value = os.environ.get(var)
    if not value:
        pytest.skip(f"{var} is not set: point it at {what} to run the real-autopilot tests")
    path = Path(value)
    if not path.is_file() or not os.access(path, os.X_OK):
        pytest.skip(f"{var}={value} is not an executable file: point it at {what} to run the "
                    "real-autopilot tests")
    return path.absolute()


@pytest.fixture
def ardupilot_binary() -> Path:
    return _binary_from("ARDUPILOT_SITL", "an ArduCopter SITL binary")


@pytest.fixture
def px4_launcher() -> Path:
    return _binary_from("PX4_SITL", "the px4-sitl launcher (PX4 SITL with SIH)")


@pytest.fixture
def fault_runs() -> None:
    """The long fault runs (lossy links, kills, failsafes, restarts) run only when
    ``SWEEPSEARCH_SITL_FAULTS=1``: several minutes each on two cores."""
    if os.environ.get("SWEEPSEARCH_SITL_FAULTS") != "1":
        pytest.skip("real-SITL fault runs are long: set SWEEPSEARCH_SITL_FAULTS=1 to run them")


@pytest.fixture
def real_fleet(tmp_path: Path) -> Iterator[Callable[..., RealFleet]]:
    """``real_fleet(autopilot, binary, drones, **kwargs)``: a started RealFleet, stopped at
    teardown. Defaults: speedup 5, the launch point above, logs in ``tmp_path/sitl``."""
    fleets: list[RealFleet] = []

    def start(autopilot: str, binary: Path, drones: int, **kwargs: Any) -> RealFleet:
        kwargs.setdefault("speedup", 5.0)
        kwargs.setdefault("launch_deg", LAUNCH_DEG)
        kwargs.setdefault("home_alt_m", HOME_ALT_M)
        kwargs.setdefault("log_dir", tmp_path / f"sitl-{len(fleets) + 1}")
        fleet = RealFleet(autopilot, binary, drones, **kwargs)
        fleets.append(fleet)
        fleet.start()
        return fleet

    try:
        yield start
    finally:
        for fleet in fleets:
            fleet.stop()
