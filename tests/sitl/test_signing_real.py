"""MAVLink 2 signing against the real ArduCopter SITL: what the control center's links and the
mock believe about signing, held to the autopilot.

One instance booted with its parameters wiped (no key). The control center's link keys it with
SETUP_SIGNING and from then on hears it only signed; on SERIAL1 (a network link, not the
"secure" channel 0 ArduPilot takes anything on) the autopilot answers a command signed with the
key and ignores the same command unsigned or signed with another key, as the keyed mock does
(``tests/integration/test_signing.py``).
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from gcs.link import open_link
from gcs.signing import enable_signing, is_signed, key_from_passphrase
from sitl_mock.real_sitl import wait_listening

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(300)]

KEY = key_from_passphrase("real-autopilot-key")
OTHER_KEY = key_from_passphrase("not-the-key")
PAYLOAD_COMPID = 25


def _answered(conn: Any, key: bytes | None, timeout_s: float = 8.0) -> bool:
    """Whether the autopilot ACKs a MAV_CMD_REQUEST_MESSAGE (AUTOPILOT_VERSION) written into
    ``conn`` unsigned (``key`` None) or signed with ``key``; ``conn`` reads with the right key,
    so an answer is seen whatever the question was signed with."""
    sender = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    if key is not None:
        enable_signing(sender, key, link_id=7)
    end = time.monotonic() + timeout_s
    next_send = 0.0
    while time.monotonic() < end:
        if time.monotonic() >= next_send:
            next_send = time.monotonic() + 1.0
            msg = mavlink2.MAVLink_command_long_message(
                1, 1, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0,
                mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
            conn.write(msg.pack(sender))
            sender.seq = (sender.seq + 1) % 256
        try:
            m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        except Exception:  # noqa: BLE001 - a frame the reader refuses
            m = None
        if m is not None and m.command == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            return True
    return False


def test_ardupilot_is_keyed_with_setup_signing_and_takes_only_signed_frames(
        ardupilot_binary, real_fleet, monkeypatch):
    fleet = real_fleet("ardupilot", ardupilot_binary, 1)
    inst = fleet.instances[0]

    async def key_it() -> tuple[dict[str, int], bool]:
        link = await open_link(inst.gcs_connect, signing_key=KEY)
        heard_signed: list[bool] = []
        link.add_listener(lambda m: heard_signed.append(is_signed(m.get_msgbuf())), sysid=1)
        try:
            await link.wait_for_system(timeout_s=90.0)
            link.stop_provisioning()
            await asyncio.sleep(3.0)
        finally:
            await link.close()
        return dict(link.rejected), bool(heard_signed) and all(heard_signed)

    rejected, all_signed = asyncio.run(key_it())
    assert rejected.get("unsigned", 0) >= 1, rejected  # its heartbeats before the key
    assert all_signed  # after SETUP_SIGNING, everything it sends is signed with the key

    # SERIAL1 listens once SERIAL0 has had its client
    assert wait_listening(inst.payload_connect, 30.0), inst.payload_connect
    monkeypatch.setenv("MAVLINK20", "1")  # else mavutil swaps in an unsigned codec later
    conn = mavutil.mavlink_connection(inst.payload_connect, source_system=1,
                                      source_component=PAYLOAD_COMPID, dialect="common")
    try:
        enable_signing(conn.mav, KEY, link_id=8)  # to read what it sends there
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None
        assert conn.mav.signing.goodsig_count > 0  # read signed, with the key
        assert _answered(conn, KEY)
        assert not _answered(conn, None)
        assert not _answered(conn, OTHER_KEY)
        assert _answered(conn, KEY)  # and still, after the forgeries
    finally:
        conn.close()
