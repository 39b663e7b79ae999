"""The user-field emulator: USERS reach the ground station, sampled on the vehicle's clock.

- ``sweepsearch sitl --users`` (ArduPilot flavour, which streams nothing unasked): a GCS on the
  ground-station port sees NAMED_VALUE_INT "USERS" from each drone's sysid, component 25, with
  the right count, every T_s of vehicle time (time_boot_ms), at speedup 10.
- ``sweepsearch emulate --connect`` against a running fleet's payload ports (the emulator as a
  separate node, over pymavlink connection strings) does the same.
- :class:`DroneCounter` on its own: one USERS per T_s of drone time whatever the position rate.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from mission.frame import LocalFrame
from sitl_mock.emulator import PAYLOAD_COMPID, DroneCounter
from sitl_mock.mock.clock import ScaledClock
from sitl_mock.mock.flavours import ARDUPILOT
from sitl_mock.mock.fleet import FleetPorts, FleetThread, fleet_configs, free_udp_ports
from sitl_mock.user_field import UserField

pytestmark = pytest.mark.integration

LAUNCH = (-33.91, 151.23)
NEAR, FAR = 37, 23  # users within 100 m of the launch point / 3 km away


def write_users(path):
    frame = LocalFrame(*LAUNCH)
    rng = np.random.default_rng(4)
    pts = [(r * math.cos(a), r * math.sin(a)) for r, a in zip(
        rng.uniform(0, 100, NEAR), rng.uniform(0, 2 * math.pi, NEAR), strict=True)]
    pts += [(3000.0 + 50 * math.cos(a), 50 * math.sin(a)) for a in rng.uniform(0, 6.28, FAR)]
    lines = ["lat,lon"]
    for x, y in pts:
        lat, lon = frame.point_to_geodetic(x, y)
        lines.append(f"{lat:.8f},{lon:.8f}")
    path.write_text("\n".join(lines) + "\n")
    return path


def listen_users(port, secs):
    import socket

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.1)
    g = mav.MAVLink(None, 250, 190)
    got = {}
    end = time.monotonic() + secs
    while time.monotonic() < end:
        try:
            data, _ = sock.recvfrom(65536)
        except TimeoutError:
            continue
        for m in g.parse_buffer(data) or []:
            if m.get_type() == "NAMED_VALUE_INT" and m.name == "USERS":
                got.setdefault((m.get_srcSystem(), m.get_srcComponent()), []).append(
                    (m.time_boot_ms, m.value))
    sock.close()
    return got


def check_users(got, drones, period_ms):
    assert set(got) == {(i, PAYLOAD_COMPID) for i in range(1, drones + 1)}, set(got)
    for samples in got.values():
        assert len(samples) >= 5
        assert {v for _, v in samples} == {NEAR}  # on the ground at home: only the near users
        t = np.array([t for t, _ in samples])
        # one sample per T_s of vehicle time: a late position (a scheduling hiccup at speedup 10)
        # delays one sample, the next one is back on the T_s grid
        assert abs((len(t) - 1) - (t[-1] - t[0]) / period_ms) <= 1.0, t
        assert np.all(np.diff(t) >= 0.3 * period_ms) and np.all(np.diff(t) <= 2.2 * period_ms), t


def test_sitl_with_users_sends_users_to_the_ground_station_every_ts_of_vehicle_time(tmp_path):
    users = write_users(tmp_path / "users.csv")
    base = free_udp_ports(3)
    cmd = [sys.executable, "-m", "gcs.cli", "sitl", "--drones", "2", "--autopilot", "ardupilot",
           "--speedup", "10", "--users", str(users), f"--launch={LAUNCH[0]},{LAUNCH[1]}",
           "--api-port-base", str(base), "--gcs-port", str(base + 2), "--sample-period", "0.5"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    head = []
    try:
        while not head or "user emulator" not in head[-1]:
            head.append(proc.stdout.readline())
            assert head[-1], "".join(head)
        got = listen_users(base + 2, 2.0)
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0, out
    assert "user emulator: 60 users" in "".join(head)
    check_users(got, 2, 500)


def test_emulate_command_against_running_autopilots_payload_ports(tmp_path):
    users = write_users(tmp_path / "users.csv")
    base = free_udp_ports(3)
    payload = free_udp_ports(2)
    ports = FleetPorts(api_port_base=base, gcs_port=base + 2, payload_port_base=payload)
    configs = fleet_configs(drones=2, flavour=ARDUPILOT, launch_deg=LAUNCH)
    with FleetThread(configs, ports=ports, clock=ScaledClock(10.0)):
        cmd = [sys.executable, "-m", "gcs.cli", "emulate", "--users", str(users),
               "--sample-period", "0.5", "--connect", f"udpout:127.0.0.1:{payload}",
               "--connect", f"udpout:127.0.0.1:{payload + 1}"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            assert "sweepsearch emulate" in proc.stdout.readline()  # started
            got = listen_users(base + 2, 2.0)
        finally:
            proc.terminate()
            out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0, out
    assert "drone sysid 1" in out and "drone sysid 2" in out
    check_users(got, 2, 500)


class _Msg:
    def __init__(self, kind, sysid=3, comp=1, **fields):
        self._kind, self._src = kind, (sysid, comp)
        self.__dict__.update(fields)

    def get_type(self):
        return self._kind

    def get_srcSystem(self):  # noqa: N802 (pymavlink's name)
        return self._src[0]

    def get_srcComponent(self):  # noqa: N802
        return self._src[1]


def test_drone_counter_samples_every_period_of_drone_time_and_asks_for_positions():
    frame = LocalFrame(*LAUNCH)
    field = UserField(users_m=np.array([[0.0, 0.0], [10.0, 0.0], [900.0, 0.0]]), frame=frame)
    c = DroneCounter(field, radius_m=500.0, period_s=0.5)
    out = c.on_message(_Msg("HEARTBEAT", autopilot=3, type=2), 0.0)
    assert c.sysid == 3
    asked = [m for m in out if m.get_type() == "COMMAND_LONG"]
    assert asked and asked[0].param1 == 33 and asked[0].param2 == 125_000  # T_s / 4
    assert c.on_message(_Msg("GLOBAL_POSITION_INT", sysid=4, time_boot_ms=0, lat=0, lon=0), 0.0) \
        == []  # another drone's position
    sent = []
    for t_ms in range(0, 5001, 100):  # GPI at 10 Hz of drone time, 5 s
        lat, lon = frame.point_to_geodetic(0.0, 0.0)
        sent += c.on_message(_Msg("GLOBAL_POSITION_INT", time_boot_ms=t_ms,
                                  lat=round(lat * 1e7), lon=round(lon * 1e7)), 0.0)
    assert [m.time_boot_ms for m in sent] == list(range(0, 5001, 500))
    assert {m.value for m in sent} == {2}
    lat, lon = frame.point_to_geodetic(880.0, 0.0)
    again = c.on_message(_Msg("GLOBAL_POSITION_INT", time_boot_ms=100, lat=round(lat * 1e7),
                              lon=round(lon * 1e7)), 0.0)  # the drone rebooted
    assert [m.value for m in again] == [1]
