"""The mock answers the scripted client session as the real autopilots did.

``tests/sitl/transcripts/{ardupilot,px4}.json`` were recorded against ArduCopter SITL and PX4
SITL (SIH) with ``python -m sitl_mock.transcript AUTOPILOT --binary ... --out ...``; here the
same session runs against the mock's flavour in memory on a fake clock, and every difference a
client could see (``sitl_mock.transcript.compare``) fails the test.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sitl_mock.transcript import compare, load, record_mock

FIXTURES = Path(__file__).resolve().parents[2] / "sitl" / "transcripts"


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_the_mock_answers_the_session_as_the_real_autopilot_did(autopilot):
    real = load(FIXTURES / f"{autopilot}.json")
    mock = record_mock(autopilot)
    diffs = compare(real, mock)
    assert not diffs, "mock differs from the recorded " + autopilot + ":\n" + "\n".join(diffs)


def test_compare_names_each_difference_and_ignores_reader_keys():
    real = {"steps": [{"step": "a", "ack": 0, "_t": 1.0, "items": [{"frame": 3}]}]}
    mock = {"steps": [{"step": "a", "ack": 4, "_t": 9.0, "items": [{"frame": 6}]}]}
    assert compare(real, mock) == ["a.ack: real 0, mock 4", "a.items[0].frame: real 3, mock 6"]
    assert compare(real, {"steps": []}) == ["a: missing in the mock transcript"]


def test_fixtures_are_small_and_hold_no_machine_paths():
    for path in FIXTURES.glob("*.json"):
        text = path.read_text(encoding="utf-8")
        assert len(text) < 40_000 and "/tmp/" not in text and "/work/" not in text
        assert load(path)["home"][2] == pytest.approx(584.0) and not math.isnan(
            load(path)["home"][0])
