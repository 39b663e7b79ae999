"""The scripted client session against the real autopilot, recorded again and held to the mock.

Runs when ``ARDUPILOT_SITL`` / ``PX4_SITL`` name the binaries (skipped with the reason
otherwise): one instance in its own temporary working directory, stopped afterwards. The fresh
recording must agree with the mock's flavour (what ``tests/unit/sitl_mock/test_transcript.py``
checks against the stored fixture) and with the stored fixture itself (a new autopilot build
that answers differently shows up here first: record the fixture again).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl_mock.transcript import compare, load, record_mock, record_real

pytestmark = pytest.mark.sitl
FIXTURES = Path(__file__).resolve().parent / "transcripts"


def _check(autopilot: str, binary: Path) -> None:
    real = record_real(autopilot, str(binary), speedup=10.0)
    against_mock = compare(real, record_mock(autopilot))
    against_fixture = compare(load(FIXTURES / f"{autopilot}.json"), real)
    assert not against_mock, "mock differs from the live " + autopilot + ":\n" + "\n".join(
        against_mock)
    assert not against_fixture, "the live " + autopilot + " differs from its fixture:\n" + \
        "\n".join(against_fixture)


@pytest.mark.timeout(900)
def test_ardupilot_answers_as_recorded_and_as_the_mock(ardupilot_binary):
    _check("ardupilot", ardupilot_binary)


@pytest.mark.timeout(900)
def test_px4_answers_as_recorded_and_as_the_mock(px4_launcher):
    _check("px4", px4_launcher)
