"""MAVLink 2 signing on the control center's links and the mock autopilot (issue 9), over real
UDP sockets: forged frames without the key, with a wrong key, or replayed, are rejected and
counted; the key is set on a vehicle with SETUP_SIGNING; MAVProxy with the same passphrase talks
to a keyed mock vehicle, and with another passphrase it cannot."""

from __future__ import annotations

import asyncio
import shutil
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import open_link
from gcs.signing import enable_signing, key_from_passphrase, load_signing_key, signing_timestamp
from gcs.vehicle import Vehicle
from mission.errors import InvalidInput
from sitl_mock.mock.clock import ScaledClock
from sitl_mock.mock.flavours import FLAVOURS
from sitl_mock.mock.fleet import FleetPorts, FleetThread, fleet_configs
from tests.integration.test_hostile_links import Peer, free_port, heartbeat, position, until, users

pytestmark = pytest.mark.integration

KEY = key_from_passphrase("sweep-and-search")  # one word: MAVProxy takes one
OTHER_KEY = key_from_passphrase("not-the-key")


def signed_peer(port: int, *, sysid: int, compid: int = 1, key: bytes = KEY,
                link_id: int = 0) -> Peer:
    peer = Peer(port, sysid=sysid, compid=compid)
    enable_signing(peer.mav, key, link_id=link_id)
    return peer


def sys_status(battery_pct: int):
    return mavlink.MAVLink_sys_status_message(0, 0, 0, 0, 11000, 0, battery_pct, 0, 0, 0, 0,
                                              0, 0)


def test_the_key_file_holds_a_passphrase_as_mavproxy_takes_it(tmp_path):
    path = tmp_path / "key.txt"
    path.write_text("sweep-and-search\n", encoding="utf-8")
    assert load_signing_key(path) == KEY
    path.write_text("\n", encoding="utf-8")
    with pytest.raises(InvalidInput, match="--signing-key.*no passphrase"):
        load_signing_key(path)
    with pytest.raises(InvalidInput, match="--signing-key.*cannot read"):
        load_signing_key(tmp_path / "missing.txt")


async def test_forged_frames_without_the_key_are_rejected_and_counted():
    """Unsigned and wrongly signed USERS, HEARTBEAT, SYS_STATUS and GLOBAL_POSITION_INT with the
    drone's system id, from the drone's own address or another one, change nothing; the drone's
    signed frames are taken from any address (the signature is the trust)."""
    port = free_port()
    link = await open_link(f"udpin:127.0.0.1:{port}", heartbeat_period_s=None, signing_key=KEY)
    v = Vehicle(link, 2)
    drone = signed_peer(port, sysid=2)
    unsigned = Peer(port, sysid=2)
    wrong = signed_peer(port, sysid=2, key=OTHER_KEY)
    try:
        drone.send(heartbeat())
        drone.send(position(-33.9))
        await until(lambda: v.telemetry.position is not None)
        for forger in (unsigned, wrong):
            forger.send(users(3997), compid=25)
            forger.send(sys_status(5), compid=1)
            forger.send(position(-34.5), compid=1)
            forger.send(mavlink.MAVLink_heartbeat_message(2, 12, 129, 0, 4, 3), compid=1)
        # and from the drone's own socket, as a spoofer of its address would send them
        drone.raw(unsigned.frame(users(3998), compid=25))
        await until(lambda: sum(link.rejected.values()) == 9)
        assert dict(link.rejected) == {"unsigned": 5, "bad_signature": 4}
        t = v.telemetry
        assert t.users is None and t.battery is None and not t.armed
        assert t.position.lat_deg == pytest.approx(-33.9)
        payload = signed_peer(port, sysid=2, compid=25, link_id=1)  # the emulator, another port
        payload.send(users(12))
        await until(lambda: v.telemetry.users is not None)
        assert v.telemetry.users.users == 12
        payload.close()
    finally:
        for p in (drone, unsigned, wrong):
            p.close()
        await link.close()


async def test_a_replayed_signed_frame_is_rejected():
    """A captured signed frame sent again (same link id, timestamp and signature) is refused,
    and a wrongly signed frame with a far-future timestamp does not lock the real stream out
    (pymavlink alone moves the stream's timestamp before it checks the signature)."""
    port = free_port()
    link = await open_link(f"udpin:127.0.0.1:{port}", heartbeat_period_s=None, signing_key=KEY)
    got = []
    link.add_listener(got.append, sysid=2)
    drone = signed_peer(port, sysid=2)
    forger = signed_peer(port, sysid=2, key=OTHER_KEY)
    try:
        captured = drone.frame(users(40, t_ms=1000), compid=25)
        drone.raw(captured)
        await until(lambda: len(got) == 1)
        drone.raw(captured)
        forger.mav.signing.timestamp = signing_timestamp() + 10**12  # years ahead
        forger.send(users(41, t_ms=2000), compid=25)
        await until(lambda: sum(link.rejected.values()) == 2)
        drone.send(users(42, t_ms=3000), compid=25)
        await until(lambda: len(got) == 2)
    finally:
        drone.close()
        forger.close()
        await link.close()
    assert [m.value for m in got] == [40, 42]
    assert dict(link.rejected) == {"replayed": 1, "bad_signature": 1}


def _mock(*, keyed: bool, gcs_port: int, drones: int = 1) -> FleetThread:
    configs = fleet_configs(drones=drones, flavour=FLAVOURS["ardupilot"],
                            launch_deg=(-35.3632, 149.1652),
                            signing_key=KEY if keyed else None)
    return FleetThread(configs, ports=FleetPorts(api_port_base=free_port(), gcs_port=gcs_port),
                       clock=ScaledClock(1.0))


async def test_the_link_keys_an_unsigned_vehicle_with_setup_signing_while_connecting():
    """A mock vehicle booted without a key is sent it (SETUP_SIGNING) when first heard: from
    then on it signs, so the link hears it; after stop_provisioning nobody is sent the key."""
    port = free_port()
    with _mock(keyed=False, gcs_port=port) as fleet:
        link = await open_link(f"udpin:127.0.0.1:{port}", heartbeat_period_s=0.5,
                               signing_key=KEY)
        try:
            await link.wait_for_system(timeout_s=10.0)
            vehicle = fleet.vehicles[0]
            assert vehicle.signing_key == KEY
            assert link.rejected["unsigned"] >= 1  # its first, unsigned heartbeats
            link.stop_provisioning()
            forger = Peer(port, sysid=7)
            sent = []
            real = link.transport._transport.sendto
            link.transport._transport.sendto = lambda data, addr=None: (sent.append(data),
                                                                         real(data, addr))
            forger.send(heartbeat())
            await until(lambda: link.rejected["unsigned"] >= 2)
            await asyncio.sleep(0.3)
            link.transport._transport.sendto = real
            forger.close()
            assert not any(bytes(d)[7:10] == b"\x00\x01\x00" for d in sent)  # no SETUP_SIGNING
        finally:
            await link.close()


async def test_a_keyed_mock_vehicle_takes_only_signed_commands():
    """Keyed, the mock answers a signed COMMAND_LONG and ignores the same unsigned or wrongly
    signed, as ArduPilot does on its network links."""
    port = free_port()
    with _mock(keyed=True, gcs_port=port) as fleet:
        link = await open_link(f"udpin:127.0.0.1:{port}", heartbeat_period_s=0.5,
                               signing_key=KEY)
        try:
            v = Vehicle(link, await link.wait_for_system(timeout_s=10.0))
            v._on_message(link.systems_seen[v.sysid])  # its first heartbeat
            vehicle = fleet.vehicles[0]
            gcs_addr = fleet.endpoints[0]["gcs_local"]
            before = sum(k.bad_frames for k in vehicle.links)
            for key in (None, OTHER_KEY):
                p = Peer(0, sysid=255, compid=190)
                p.dest = gcs_addr
                if key is not None:
                    enable_signing(p.mav, key, link_id=3)
                p.send(mavlink.MAVLink_command_long_message(
                    1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))  # GUIDED
                p.close()
            await until(lambda: sum(k.bad_frames for k in vehicle.links) >= before + 2)
            await asyncio.sleep(0.3)
            assert vehicle.mode != "GUIDED"
            assert sum(k.bad_frames for k in vehicle.links) == before + 2
            await v.set_mode("GUIDED")
            await until(lambda: vehicle.mode == "GUIDED")
            assert vehicle.mode == "GUIDED"
        finally:
            await link.close()


MAVPROXY = shutil.which("mavproxy.py") or str(
    __import__("pathlib").Path(sys.executable).with_name("mavproxy.py"))


def _mavproxy(vehicle_port: int, commands: str, state_dir) -> subprocess.Popen[bytes]:
    # udpout to the vehicle's port: MAVProxy runs --cmd at start, before any heartbeat
    return subprocess.Popen(
        [sys.executable, MAVPROXY, f"--master=udpout:127.0.0.1:{vehicle_port}", "--daemon",
         "--non-interactive", "--source-system=250", f"--cmd={commands}",
         f"--state-basedir={state_dir}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def _stop(proc: subprocess.Popen[bytes]) -> str:
    proc.terminate()
    try:
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out.decode(errors="replace")


def _wait(pred, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.1)
    return pred()


@pytest.mark.skipif(not __import__("pathlib").Path(MAVPROXY).exists(),
                    reason="MAVProxy (pip install MAVProxy) is not installed")
@pytest.mark.timeout(180)
def test_mavproxy_sets_the_key_with_signing_setup_and_talks_to_the_mock(tmp_path):
    """MAVProxy's own 'signing setup PASSPHRASE' keys an unkeyed mock vehicle with the key our
    key file gives for that passphrase; MAVProxy with that passphrase then still commands it
    (DO_SET_MODE answered), one with another passphrase cannot (its frames are refused)."""
    port = free_port()
    with _mock(keyed=False, gcs_port=port) as fleet:
        vehicle = fleet.vehicles[0]
        port = fleet.endpoints[0]["gcs_local"][1]
        proc = _mavproxy(port, "set heartbeat 1; signing setup sweep-and-search", tmp_path)
        try:
            keyed = _wait(lambda: vehicle.signing_key is not None, 60)
        finally:
            log = _stop(proc)
        assert keyed, log
        assert vehicle.signing_key == KEY
        # keyed, it answers MAVProxy's signed DO_SET_MODE; with another passphrase, nothing
        answers = {}
        for passphrase in ("sweep-and-search", "not-the-key"):
            bad_before = sum(k.bad_frames for k in vehicle.links)
            proc = _mavproxy(port, f"signing key {passphrase}; mode STABILIZE", tmp_path)
            try:
                time.sleep(10)
            finally:
                log = _stop(proc)
            answers[passphrase] = ("DO_SET_MODE: ACCEPTED" in log,
                                   sum(k.bad_frames for k in vehicle.links) - bad_before)
        assert answers["sweep-and-search"][0], answers
        assert not answers["not-the-key"][0] and answers["not-the-key"][1] > 0, answers
