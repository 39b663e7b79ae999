"""The mock under faults and bad input: lossy mission round trips, garbage, deaths, outages.

The round trip with 30 % loss each way is run twice: 500 items on a fake clock over an
in-memory link (deterministic), and 500 items over real UDP at speedup 4 with the fleet in its
own process (``sweepsearch sitl --loss 0.3``). Over UDP the client's timers run on the vehicle's
own clock (the ``time_boot_ms`` it streams), so a loaded machine's scheduling stalls, multiplied
by the speedup, do not eat the 250 ms item timeout. The client is written here
with pymavlink's codec and follows the mission protocol's timing: 1.5 s for MISSION_COUNT /
MISSION_REQUEST_LIST, 250 ms per item, at most 5 retries of any message; an operation that
runs out of retries is failed and started again: an upload from scratch (at most 3 times on the
fake clock, 12 over UDP, where 30 % loss each way fails about every other 500-item attempt), a
download keeping the items it already has (until 3 attempts in a row bring nothing new).
"""

from __future__ import annotations

import math
import socket
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mav

from sitl_mock.mock.clock import FakeClock, ScaledClock
from sitl_mock.mock.faults import LinkFaults
from sitl_mock.mock.flavours import PX4
from sitl_mock.mock.fleet import FleetFaults, FleetPorts, FleetThread, fleet_configs, free_udp_ports
from sitl_mock.mock.transport import memory_pair
from sitl_mock.mock.vehicle import MockVehicle, VehicleConfig

pytestmark = pytest.mark.integration

T_DEFAULT_S, T_ITEM_S, RETRIES, ATTEMPTS = 1.5, 0.25, 5, 3
UDP_UPLOAD_ATTEMPTS = 12
HOME = (-33.91, 151.23)


class SpecClient:
    """A mission-protocol client as generators, driven by :meth:`step` on a given clock."""

    def __init__(self, send, now_s, target=1):
        self.mav = mav.MAVLink(None, srcSystem=245, srcComponent=190)
        self._send_bytes = send
        self.now = now_s
        self.target = target
        self.inbox = []
        self.sent = 0
        self.attempts = 0
        self.time_boot_ms = 0

    def send(self, msg):
        self._send_bytes(bytes(msg.pack(self.mav)))
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sent += 1

    def feed(self, data):
        for m in self.mav.parse_buffer(data) or []:
            if m.get_type() != "BAD_DATA" and m.get_srcSystem() == self.target:
                if hasattr(m, "time_boot_ms"):
                    self.time_boot_ms = max(self.time_boot_ms, m.time_boot_ms)
                self.inbox.append(m)

    def _wait(self, pred, timeout_s):
        end = self.now() + timeout_s
        while True:
            # what arrived counts before the deadline is looked at: a stalled client must
            # not time out on an answer sitting in its inbox
            msgs, self.inbox = self.inbox, []
            for m in msgs:
                if pred(m):
                    return m
            if self.now() >= end:
                return None
            yield

    def upload(self, items, attempts=ATTEMPTS):
        for _ in range(attempts):
            self.attempts += 1
            result = yield from self._upload_once(items)
            if result == mav.MAV_MISSION_ACCEPTED:
                return result
        return result

    def _upload_once(self, items):
        last = mav.MAVLink_mission_count_message(self.target, 1, len(items), 0)
        timeout = T_DEFAULT_S
        tries = 0
        self.send(last)

        def answer(m):
            return m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK") and getattr(
                m, "mission_type", 0) == 0

        while True:
            m = yield from self._wait(answer, timeout)
            if m is None:
                tries += 1
                if tries > RETRIES:
                    return "timeout"
                self.send(last)
                continue
            if m.get_type() == "MISSION_ACK":
                return m.type
            if m.seq >= len(items):
                return "bad request"
            tries = 0
            last, timeout = items[m.seq], T_ITEM_S
            self.send(last)

    def download(self):
        got = {}
        count = None
        fruitless = 0
        while fruitless < ATTEMPTS:
            self.attempts += 1
            before = len(got)
            count = yield from self._request(
                mav.MAVLink_mission_request_list_message(self.target, 1, 0),
                lambda m: m.get_type() == "MISSION_COUNT", T_DEFAULT_S)
            if count is None:
                continue
            for seq in range(count.count):
                if seq in got:
                    continue
                item = yield from self._request(
                    mav.MAVLink_mission_request_int_message(self.target, 1, seq, 0),
                    lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s, T_ITEM_S)
                if item is None:
                    break  # operation failed: start again, keep what we have
                got[seq] = item
            if count is not None and len(got) == count.count:
                self.send(mav.MAVLink_mission_ack_message(self.target, 1, 0, 0))
                return [got[s] for s in range(count.count)]
            fruitless = fruitless + 1 if len(got) == before else 0
        return None

    def _request(self, msg, pred, timeout):
        for _ in range(RETRIES + 1):
            self.send(msg)
            m = yield from self._wait(pred, timeout)
            if m is not None:
                return m
        return None


class HeardVehicleClock:
    """The vehicle's own time, from the ``time_boot_ms`` it streams, run on between messages
    at the nominal speedup for at most ``AHEAD_S``: a stalled fleet process (or a stalled
    client) then stalls the protocol timers too, as on an autopilot whose clock is its own."""

    AHEAD_S = 0.5

    def __init__(self, speedup):
        self.speedup = speedup
        self._boot_s = 0.0  # time stands still until the vehicle is heard
        self._heard_wall_s = None

    def heard(self, time_boot_ms):
        if time_boot_ms / 1000 > self._boot_s:
            self._boot_s = time_boot_ms / 1000
            self._heard_wall_s = time.monotonic()

    def now_s(self):
        if self._heard_wall_s is None:
            return 0.0
        ahead_s = (time.monotonic() - self._heard_wall_s) * self.speedup
        return self._boot_s + min(ahead_s, self.AHEAD_S)


def survey(n, home=HOME):
    r = 6378137.0
    items = []
    for i in range(n):
        north, east = 10.0 + 3.0 * (i // 2), 40.0 * (i % 2)
        lat = home[0] + math.degrees(north / r)
        lon = home[1] + math.degrees(east / (r * math.cos(math.radians(home[0]))))
        items.append(mav.MAVLink_mission_item_int_message(
            1, 1, i, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0,
            2.0, 0.0, math.nan, round(lat * 1e7), round(lon * 1e7), 20.0 + 0.01 * i, 0))
    return items


def same(up, down):
    return down is not None and len(up) == len(down) and all(
        (u.seq, u.frame, u.command, u.x, u.y) == (d.seq, d.frame, d.command, d.x, d.y)
        and abs(u.z - d.z) < 1e-4 for u, d in zip(up, down, strict=True))


def test_500_item_round_trip_with_30_percent_loss_each_way_on_a_fake_clock():
    clock = FakeClock()
    v = MockVehicle(VehicleConfig(sysid=1, flavour=PX4, home_deg=HOME, seed=11), clock.now_s)
    mine, theirs = memory_pair("gcs", "vehicle")
    v.add_link("api", theirs, default_dests=[mine.local_addr], faults=LinkFaults(loss=0.3))
    client = SpecClient(lambda b: mine.send(b, theirs.local_addr), clock.now_s)
    items = survey(500)

    def drive(gen, limit_s=3000.0):
        end = clock.t_s + limit_s
        while clock.t_s < end:
            try:
                next(gen)
            except StopIteration as stop:
                return stop.value
            clock.advance(0.01)
            theirs.pump()
            v.update()
            for data, _ in mine.recv_all():
                client.feed(data)
        raise AssertionError("operation did not finish")

    t0 = clock.t_s
    assert drive(client.upload(items)) == mav.MAV_MISSION_ACCEPTED
    up_s, up_attempts = clock.t_s - t0, client.attempts
    client.attempts = 0
    down = drive(client.download())
    assert same(items, down)
    link = v.links[0]
    assert link.in_faults.dropped > 100 and link.out_faults.dropped > 100
    print(f"fake clock: upload {up_s:.0f} s in {up_attempts} attempt(s), download "
          f"{clock.t_s - t0 - up_s:.0f} s in {client.attempts} attempt(s); dropped in/out "
          f"{link.in_faults.dropped}/{link.out_faults.dropped}")


def test_500_item_round_trip_with_30_percent_loss_each_way_over_udp():
    """``sweepsearch sitl --loss 0.3`` in its own process, the client here on real sockets."""
    import re
    import subprocess
    import sys

    speedup = 4.0
    base = free_udp_ports(2)
    proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "sitl", "--drones", "1",
                             "--no-emulator", "--loss", "0.3", "--seed", "5", "--speedup",
                             str(speedup), "--api-port-base", str(base), "--gcs-port",
                             str(base + 1), f"--launch={HOME[0]},{HOME[1]}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        head = proc.stdout.readline() + proc.stdout.readline()
        api_port = int(re.search(r"listens on (\d+) \(API\)", head).group(1))
        sock.bind(("127.0.0.1", base))
        sock.setblocking(False)
        clock = HeardVehicleClock(speedup)
        client = SpecClient(lambda b: sock.sendto(b, ("127.0.0.1", api_port)), clock.now_s)
        items = survey(500)

        def drive(gen, limit_wall_s=600.0):
            end = time.monotonic() + limit_wall_s
            while time.monotonic() < end:
                while True:
                    try:
                        data, _ = sock.recvfrom(65536)
                    except BlockingIOError:
                        break
                    client.feed(data)
                    clock.heard(client.time_boot_ms)
                try:
                    next(gen)
                except StopIteration as stop:
                    return stop.value
                time.sleep(0.0005)
            raise AssertionError("operation did not finish")

        t0 = time.monotonic()
        # each attempt succeeds about half the time here (2-3 were needed on an idle machine),
        # so a user restarting it gets more tries than on the deterministic fake clock
        assert drive(client.upload(items, attempts=UDP_UPLOAD_ATTEMPTS)) == mav.MAV_MISSION_ACCEPTED
        up_s, up_attempts = time.monotonic() - t0, client.attempts
        assert same(items, drive(client.download()))
        print(f"udp: upload {up_s:.0f} s in {up_attempts} attempt(s)")
    finally:
        sock.close()
        proc.terminate()
        proc.communicate(timeout=10)


def _frame(msgid, payload, sysid=250, comp=190, seq=0, crc_extra=0, good_crc=True):
    """A MAVLink 2 frame built by hand (for unknown message ids and bad CRCs)."""
    from pymavlink.generator.mavcrc import x25crc

    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, sysid, comp,
                      msgid & 0xFFFF, msgid >> 16)
    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([crc_extra]))
    value = crc.crc if good_crc else crc.crc ^ 0xFFFF
    return hdr + payload + struct.pack("<H", value)


def test_bad_input_never_crashes_a_vehicle_and_the_others_fly_on():
    base = free_udp_ports(3)
    ports = FleetPorts(api_port_base=base, gcs_port=base + 2)
    configs = fleet_configs(drones=2, flavour=PX4, launch_deg=HOME)
    with FleetThread(configs, ports=ports, clock=ScaledClock(10.0)) as fleet:
        s1 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s1.bind(("127.0.0.1", base))
        s1.settimeout(0.2)
        target = fleet.endpoints[0]["api_local"]
        g = mav.MAVLink(None, srcSystem=250, srcComponent=190)
        good_hb = bytes(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(g))
        garbage = [b"", b"\x00", b"\xfd", b"\xfd\xff" + b"\x00" * 300, bytes(range(256)) * 4,
                   good_hb[:-2] + b"\x00\x00",  # bad CRC
                   _frame(60001, b"\x01\x02\x03"),  # unknown message id
                   _frame(0, b"\x00" * 9, good_crc=False), good_hb[:7]]  # truncated
        for junk in garbage * 20:
            s1.sendto(junk, target)

        def ask(msg, kind, secs=2.0):
            s1.sendto(bytes(msg.pack(g)), target)
            g.seq = (g.seq + 1) % 256
            end = time.monotonic() + secs
            while time.monotonic() < end:
                try:
                    data, _ = s1.recvfrom(65536)
                except TimeoutError:
                    continue
                for m in g.parse_buffer(data) or []:
                    if m.get_type() == kind and m.get_srcSystem() == 1:
                        return m
            return None

        ack = ask(mav.MAVLink_command_long_message(1, 1, 42424, 0, 0, 0, 0, 0, 0, 0, 0),
                  "COMMAND_ACK")
        assert ack is not None and ack.result == mav.MAV_RESULT_UNSUPPORTED
        ask(mav.MAVLink_mission_count_message(1, 1, 1, 0), "MISSION_REQUEST_INT")
        bad_item = mav.MAVLink_mission_item_int_message(1, 1, 0, 6, 16, 0, 1, 0, 0, 0, 0,
                                                        95 * 10**7, 0, 10.0, 0)
        ack = ask(bad_item, "MISSION_ACK")
        assert ack is not None and ack.type == mav.MAV_MISSION_INVALID_PARAM5_X
        assert fleet.vehicles[0].links[0].bad_frames >= 20
        # the garbage-fed vehicle still answers and the other one streams on
        assert ask(mav.MAVLink_command_long_message(1, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0),
                   "HOME_POSITION") is not None
        s2 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s2.bind(("127.0.0.1", base + 1))
        s2.settimeout(2.0)
        data, _ = s2.recvfrom(65536)
        assert any(m.get_srcSystem() == 2 for m in g.parse_buffer(data) or [])
        s1.close()
        s2.close()


def test_a_killed_vehicle_stops_heartbeats_and_falls_while_the_other_keeps_flying():
    base = free_udp_ports(3)
    ports = FleetPorts(api_port_base=base, gcs_port=base + 2)
    configs = fleet_configs(drones=2, flavour=PX4, launch_deg=HOME)
    clock = ScaledClock(20.0)
    thread = FleetThread(configs, ports=ports, clock=clock, faults=FleetFaults(kill_s={2: 8.0}))
    with thread as fleet:

        def airborne():  # on the fleet's loop: both vehicles armed and climbing to 20 m
            for v in fleet.vehicles:
                v.armed = True
                v._begin_takeoff(20.0, clock.now_s())

        thread.call(airborne)
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gcs.bind(("127.0.0.1", base + 2))
        gcs.settimeout(0.2)
        g = mav.MAVLink(None, 250, 190)
        hb = {1: [], 2: []}  # per heartbeat: the newest time_boot_ms seen from that drone
        alts = {1: [], 2: []}
        newest = {1: 0.0, 2: 0.0}
        end = time.monotonic() + 1.2  # 24 s of vehicle time
        while time.monotonic() < end:
            try:
                data, _ = gcs.recvfrom(65536)
            except TimeoutError:
                continue
            for m in g.parse_buffer(data) or []:
                sysid = m.get_srcSystem()
                if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                    hb[sysid].append(newest[sysid])
                elif m.get_type() == "GLOBAL_POSITION_INT":
                    newest[sysid] = m.time_boot_ms / 1e3
                    alts[sysid].append((m.time_boot_ms / 1e3, m.relative_alt / 1e3))
        gcs.close()
        assert max(hb[2]) <= 8.05 and max(hb[1]) > 15.0  # drone 2 beats no more after 8 s
        assert fleet.vehicles[1].silent and fleet.vehicles[1].state.alt_m == 0.0
        falling = [a for t, a in alts[2] if t > 8.0]
        assert falling and min(falling) < 19.0  # seen falling before it went silent
        assert alts[1][-1][1] > 19.0


def test_outage_window_silences_a_link_then_it_recovers():
    base = free_udp_ports(2)
    ports = FleetPorts(api_port_base=base, gcs_port=base + 1)
    configs = fleet_configs(drones=1, flavour=PX4, launch_deg=HOME)
    clock = ScaledClock(20.0)
    with FleetThread(configs, ports=ports, clock=clock,
                     faults=FleetFaults(link=LinkFaults(outage_s=(5.0, 15.0)))):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", base))
        sock.settimeout(0.1)
        g = mav.MAVLink(None, 250, 190)
        stamps = []
        end = time.monotonic() + 1.1  # 22 s of vehicle time
        while time.monotonic() < end:
            try:
                data, _ = sock.recvfrom(65536)
            except TimeoutError:
                continue
            for m in g.parse_buffer(data) or []:
                if m.get_type() == "GLOBAL_POSITION_INT":
                    stamps.append(m.time_boot_ms / 1e3)
        sock.close()
        assert any(t < 5.0 for t in stamps) and any(t > 15.0 for t in stamps)
        assert not any(5.0 <= t < 15.0 for t in stamps)


@pytest.mark.parametrize("flags,field", [
    (["--kill", "3@10"], "--kill"), (["--kill", "2"], "--kill"),
    (["--outage", "9,3"], "--outage"), (["--loss", "1.5"], "--loss"),
    (["--speedup", "0"], "--speedup"), (["--gps-noise-m", "-1"], "--gps-noise-m"),
])
def test_bad_fault_flags_are_one_line_errors_naming_the_flag(flags, field, capsys):
    from gcs.cli import main

    assert main(["sitl", "--drones", "2", "--no-emulator", *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0], err


def test_sitl_stops_cleanly_on_ctrl_c():
    import signal
    import subprocess
    import sys

    base = free_udp_ports(2)
    proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "sitl", "--drones", "1",
                             "--no-emulator", "--api-port-base", str(base), "--gcs-port",
                             str(base + 1)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    assert "sweepsearch sitl" in proc.stdout.readline()
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0 and "stopped" in out and "Traceback" not in out
