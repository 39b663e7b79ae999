"""Run state: what a restarted ``run`` needs, saved atomically on every change."""

from __future__ import annotations

import json
import logging
import os

import pytest

from gcs.run_state import (
    STATE_FILE,
    DroneRecord,
    RunState,
    SpotRecord,
    StateStore,
    TakeoverRecord,
    load_state,
    save_state,
)
from mission.deployment import Spot
from mission.errors import InvalidInput
from mission.frame import LocalFrame

FRAME = LocalFrame(-33.91, 151.23)


def sample_state() -> RunState:
    spot = Spot(position_m=(123.4, -56.7), users=901, drone=1, t_s=234.5)
    return RunState(
        scenario="demo",
        drones=(DroneRecord(drone=0, sysid=1, phase="sweep", launched=True, launch_boot_s=3.2,
                            path_deg=((-33.9, 151.2), (-33.91, 151.25)), path_index=1,
                            position_deg=(-33.905, 151.22), launch_deg=(-33.9, 151.2)),
                DroneRecord(drone=1, phase="lost", error="stopped answering",
                            breakpoint_deg=(-33.91, 151.23), breakpoint_index=0,
                            inherited=(2,), with_takeoff=False)),
        detected=(SpotRecord.from_spot(spot, FRAME),),
        takeovers=(TakeoverRecord(failed=1, successor=0, t_s=300.0, remainder_m2=1.5e6),),
        timeline=({"t": 0.0, "deployment": [], "served": 0},
                  {"t": 10.0, "deployment": [[-33.91, 151.23]], "served": 900}),
        sweep_done_s=None, deploying=False, restarts=1)


def test_state_round_trips_through_the_file(tmp_path):
    state = sample_state()
    save_state(tmp_path, state)
    assert load_state(tmp_path) == state


def test_a_spot_survives_the_degrees_round_trip_to_a_centimetre():
    spot = Spot(position_m=(1234.5, -678.9), users=5, drone=2, t_s=1.0)
    back = SpotRecord.from_spot(spot, FRAME).to_spot(FRAME)
    assert abs(back.position_m[0] - 1234.5) < 0.01 and abs(back.position_m[1] + 678.9) < 0.01
    assert (back.users, back.drone, back.t_s) == (5, 2, 1.0)


def test_no_file_means_a_fresh_run(tmp_path):
    assert load_state(tmp_path) is None


def test_a_crash_while_saving_leaves_the_old_state_whole(tmp_path, monkeypatch):
    old = sample_state()
    save_state(tmp_path, old)

    def crash(*args, **kwargs):
        raise OSError("power cut")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        save_state(tmp_path, RunState(scenario="new"))
    monkeypatch.undo()
    assert load_state(tmp_path) == old


def test_a_damaged_file_names_the_fix(tmp_path):
    (tmp_path / STATE_FILE).write_text("{not json")
    with pytest.raises(InvalidInput, match="delete run_state.json"):
        load_state(tmp_path)
    (tmp_path / STATE_FILE).write_text(json.dumps({"version": 99}))
    with pytest.raises(InvalidInput, match="cannot resume"):
        load_state(tmp_path)


def test_the_store_writes_on_every_change_and_only_then(tmp_path):
    store = StateStore(tmp_path, RunState(scenario="demo"))
    store.update(store.state)
    assert store.saves == 1
    store.update(store.state)  # nothing changed
    assert store.saves == 1
    changed = RunState(scenario="demo", deploying=True)
    store.update(changed)
    assert store.saves == 2 and load_state(tmp_path) == changed


def _temp_files(folder):
    return [p.name for p in folder.iterdir() if ".tmp-" in p.name]


def test_a_save_on_a_full_disk_leaves_no_temp_file_and_the_old_state(tmp_path):
    old = sample_state()
    save_state(tmp_path, old)
    # the temporary file lands on a full disk: a real ENOSPC on its write
    (tmp_path / f".{STATE_FILE}.tmp-{os.getpid()}").symlink_to("/dev/full")
    with pytest.raises(OSError):
        save_state(tmp_path, RunState(scenario="new"))
    assert _temp_files(tmp_path) == []
    assert load_state(tmp_path) == old


def test_the_store_keeps_the_state_in_memory_while_the_folder_fails(tmp_path, caplog):
    store = StateStore(tmp_path, RunState(scenario="demo"))
    store.update(store.state)
    blocker = tmp_path / f".{STATE_FILE}.tmp-{os.getpid()}"
    blocker.mkdir()  # every save fails at the OS (EISDIR) until it is gone
    states = [RunState(scenario="demo", restarts=k) for k in range(1, 4)]
    with caplog.at_level(logging.INFO, logger="gcs.run_outputs"):
        for s in states:
            store.update(s)  # never raises: the flight goes on
        assert load_state(tmp_path) == RunState(scenario="demo")
        assert store.outputs.pending == [STATE_FILE]
        blocker.rmdir()
        store.outputs.retry()  # what the supervisor's poll does
    assert load_state(tmp_path) == states[-1]  # the latest, kept in memory
    assert store.outputs.pending == [] and store.outputs.complete
    msgs = [(r.levelno, r.getMessage()) for r in caplog.records]
    assert [lv for lv, _ in msgs] == [logging.WARNING, logging.INFO], msgs
    assert str(tmp_path) in msgs[0][1] and "EISDIR" in msgs[0][1]
    assert store.outputs.failed_writes == {STATE_FILE: 3}
    assert "every output was written again" in store.outputs.end_lines()[0]
    assert _temp_files(tmp_path) == []


def test_the_end_says_what_could_not_be_written(tmp_path):
    store = StateStore(tmp_path, RunState(scenario="demo"))
    (tmp_path / f".{STATE_FILE}.tmp-{os.getpid()}").mkdir()
    store.update(store.state)
    store.outputs.drop("flight.tlog", 12)
    summary = store.outputs.summary()
    assert not summary["complete"] and summary["unwritten"] == [STATE_FILE]
    assert summary["dropped_records"] == {"flight.tlog": 12}
    (line,) = store.outputs.end_lines()
    assert STATE_FILE in line and "flight.tlog (12 record(s) dropped)" in line
    assert str(tmp_path) in line
