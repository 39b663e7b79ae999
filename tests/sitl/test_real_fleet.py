"""Smoke tests of :class:`~sitl_mock.real_sitl.RealFleet` on the real autopilots: two
instances each, every one answering with its own system id on its GCS link, a payload link that
takes a connection and forwards what a payload sends there to the GCS link, one instance
SIGKILLed, and nothing left running after stop()."""

from __future__ import annotations

import time
from typing import Any

import pytest
from pymavlink import mavutil

from sitl_mock.real_sitl import RealFleet, group_alive, wait_listening

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(240)]

HEARTBEAT_TIMEOUT_S = 60.0  # wall seconds; PX4 takes 10-20 s to boot on a busy 2-core machine
FORWARD_TIMEOUT_S = 30.0
PAYLOAD_COMPID = 25


def open_link(text: str, sysid: int = 255, compid: int = 190) -> Any:
    return mavutil.mavlink_connection(text, source_system=sysid, source_component=compid,
                                      dialect="common")


def wait_for(link: Any, predicate: Any, timeout_s: float, *, tick: Any = None,
             tick_s: float = 0.25) -> Any:
    """The first message ``predicate`` accepts; ``tick()`` is called every ``tick_s``."""
    deadline = time.monotonic() + timeout_s
    last_tick = -1e9
    while time.monotonic() < deadline:
        if tick is not None and time.monotonic() - last_tick >= tick_s:
            tick()
            last_tick = time.monotonic()
        msg = link.recv_match(blocking=True, timeout=0.05)
        if msg is not None and predicate(msg):
            return msg
    return None


def autopilot_heartbeat(sysid: int) -> Any:
    return lambda m: (m.get_type() == "HEARTBEAT" and m.get_srcSystem() == sysid
                      and m.get_srcComponent() == 1)


def check_forwarded(inst: Any, gcs: Any, payload: Any) -> None:
    """A NAMED_VALUE_INT sent into the payload link reaches the GCS link (a GCS heartbeating).

    Sent four times a second: PX4's API link streams so much at speed factor 5 that a Python
    reader on a busy machine loses most datagrams in the kernel (tens of thousands measured)."""
    name = f"T{inst.drone}"

    def heartbeat_and_send() -> None:
        gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                               mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        payload.mav.named_value_int_send(0, name.encode(), 42)

    def users_arrived(m: Any) -> bool:
        return (m.get_type() == "NAMED_VALUE_INT" and m.name == name
                and m.get_srcSystem() == inst.drone
                and m.get_srcComponent() == PAYLOAD_COMPID and m.value == 42)

    got = wait_for(gcs, users_arrived, FORWARD_TIMEOUT_S, tick=heartbeat_and_send)
    assert got is not None, (f"NAMED_VALUE_INT sent into {inst.payload_connect} never reached "
                             f"{inst.gcs_connect}")


def check_killed_and_stopped(fleet: RealFleet) -> None:
    pids = fleet.pids
    fleet.kill(2)
    assert group_alive(pids[2]) == []
    assert group_alive(pids[1]) != []
    fleet.stop()
    fleet.stop()  # idempotent
    assert all(group_alive(pid) == [] for pid in pids.values())
    assert fleet.pids == {}


def check_links(fleet: RealFleet, autopilot_kind: int) -> None:
    """Each instance heartbeats with its own sysid on its GCS link, and forwards what a payload
    sends into its payload link there."""
    links = []
    try:
        for inst in fleet.instances:
            gcs = open_link(inst.gcs_connect)
            links.append(gcs)
            hb = wait_for(gcs, autopilot_heartbeat(inst.drone), HEARTBEAT_TIMEOUT_S)
            assert hb is not None, f"no HEARTBEAT from sysid {inst.drone} on {inst.gcs_connect}"
            assert hb.autopilot == autopilot_kind
            # ArduPilot's SERIAL1 listens only once SERIAL0 has its client.
            assert wait_listening(inst.payload_connect, 30.0), inst.payload_connect
            payload = open_link(inst.payload_connect, inst.drone, PAYLOAD_COMPID)
            links.append(payload)
            # Heard first: a udpin link knows where to send only once the autopilot spoke.
            hb = wait_for(payload, autopilot_heartbeat(inst.drone), HEARTBEAT_TIMEOUT_S)
            assert hb is not None, f"nothing from sysid {inst.drone} on {inst.payload_connect}"
            check_forwarded(inst, gcs, payload)
    finally:
        for link in links:
            link.close()


def test_ardupilot_fleet(ardupilot_binary, real_fleet):
    fleet = real_fleet("ardupilot", ardupilot_binary, 2,
                       params=[{}, {"SIM_BATT_CAP_AH": 5.0}])
    assert [i.drone for i in fleet.instances] == [1, 2]
    assert len({i.index for i in fleet.instances}) == 2
    assert "BATT_CAPACITY 5000" in (fleet.instances[1].workdir / "sweepsearch.parm").read_text()
    check_links(fleet, mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    check_killed_and_stopped(fleet)


def test_px4_fleet(px4_launcher, real_fleet):
    fleet = real_fleet("px4", px4_launcher, 2)
    assert [i.drone for i in fleet.instances] == [1, 2]
    check_links(fleet, mavutil.mavlink.MAV_AUTOPILOT_PX4)
    check_killed_and_stopped(fleet)


def test_missing_binary_is_one_line_naming_it_and_the_fix(tmp_path):
    from mission.errors import InvalidInput

    with pytest.raises(InvalidInput, match="no such file.*ARDUPILOT_SITL"):
        RealFleet("ardupilot", tmp_path / "arducopter", 1, speedup=1, launch_deg=(0.0, 0.0))
    script = tmp_path / "px4-sitl"
    script.write_text("#!/bin/sh\n")
    with pytest.raises(InvalidInput, match="not executable"):
        RealFleet("px4", script, 1, speedup=1, launch_deg=(0.0, 0.0))
