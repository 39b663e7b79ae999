"""The lossy relay drops its fraction of whole MAVLink frames each way and delivers the rest
intact, over loopback TCP and UDP (no autopilot needed)."""

from __future__ import annotations

import random
import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mav

from mission.errors import InvalidInput
from sitl_mock.lossy_relay import FrameSplitter, LossyRelay, parse_endpoint
from sitl_mock.mock.fleet import free_udp_ports

FRAMES = 2000
LOSS = 0.2
# The drop count is binomial: 0.2 +- 0.035 is over four standard deviations at 2000 frames.
TOLERANCE = 0.035
PACE = 25  # UDP datagrams sent between two reads


def frames(n: int, sysid: int, seed: int = 1) -> list[bytes]:
    """``n`` distinct packed frames of varied lengths (v2, and some v1)."""
    rng = random.Random(seed)
    v2 = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    v1 = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    out = []
    for i in range(n):
        link = v1 if i % 7 == 3 else v2
        kind = i % 3
        if kind == 0:
            m = mav.MAVLink_named_value_int_message(i, b"N", i)
        elif kind == 1:
            m = mav.MAVLink_statustext_message(6, ("x" * rng.randint(1, 49)).encode())
        else:
            m = mav.MAVLink_global_position_int_message(i, rng.randint(-10**9, 10**9), i, 0, 0,
                                                        0, 0, 0, 0)
        out.append(bytes(m.pack(link, force_mavlink1=link is v1)))
        link.seq = (link.seq + 1) % 256
    return out


def parse_all(data: bytes) -> list[bytes]:
    """Every frame in ``data``, each checked by pymavlink's parser (CRC included)."""
    parser = mav.MAVLink(None)
    got = []
    for is_frame, chunk in FrameSplitter().feed(data):
        assert is_frame, f"bytes outside a frame: {chunk!r}"
        msg = parser.decode(bytearray(chunk))  # raises on a bad CRC or a cut frame
        assert msg.get_type() != "BAD_DATA"
        got.append(chunk)
    return got


def assert_subsequence(got: list[bytes], sent: list[bytes]) -> None:
    it = iter(sent)
    assert all(any(g == s for s in it) for g in got), "frames reordered or altered"


def test_splitter_cuts_frames_across_any_chunking_and_passes_junk_alone():
    sent = frames(300, sysid=3)
    stream = b"junk" + b"".join(sent[:100]) + b"\x00\x01" + b"".join(sent[100:])
    rng = random.Random(5)
    splitter = FrameSplitter()
    pieces = []
    pos = 0
    while pos < len(stream):
        step = rng.randint(1, 40)
        pieces += splitter.feed(stream[pos:pos + step])
        pos += step
    assert [c for f, c in pieces if f] == sent
    assert b"".join(c for f, c in pieces if not f) == b"junk\x00\x01"


def test_endpoints_parse_and_bad_ones_name_the_fix():
    assert parse_endpoint("tcp:127.0.0.1:5760") == ("tcp", "127.0.0.1", 5760)
    assert parse_endpoint("udp:127.0.0.1:14580") == ("udpout", "127.0.0.1", 14580)
    with pytest.raises(InvalidInput, match="tcp:127.0.0.1:5760"):
        parse_endpoint("serial:/dev/ttyUSB0")
    with pytest.raises(InvalidInput, match="fraction"):
        LossyRelay("tcp:127.0.0.1:1", loss=1.5)


def _recv_until_quiet(sock: socket.socket, quiet_s: float = 0.5) -> bytes:
    sock.settimeout(quiet_s)
    data = bytearray()
    while True:
        try:
            chunk = sock.recv(65536)
        except TimeoutError:
            return bytes(data)
        if not chunk:
            return bytes(data)
        data += chunk


def test_tcp_drops_whole_frames_at_the_set_fraction_each_way():
    to_vehicle = frames(FRAMES, sysid=255, seed=2)
    to_client = frames(FRAMES, sysid=1, seed=3)
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    vehicle_got: list[bytes] = []

    def vehicle() -> None:
        conn, _ = server.accept()
        with conn:
            conn.sendall(b"".join(to_client))
            vehicle_got.append(_recv_until_quiet(conn, 1.0))

    t = threading.Thread(target=vehicle, daemon=True)
    t.start()
    with LossyRelay(f"tcp:127.0.0.1:{port}", loss=LOSS, seed=11) as relay:
        kind, host, listen = parse_endpoint(relay.connect)
        with socket.create_connection((host, listen)) as client:
            stream = b"".join(to_vehicle)
            for k in range(0, len(stream), 997):  # frames cut across sends
                client.sendall(stream[k:k + 997])
            client_got = _recv_until_quiet(client, 1.0)
            t.join(10)
    server.close()
    down, up = parse_all(client_got), parse_all(vehicle_got[0])
    assert_subsequence(down, to_client)
    assert_subsequence(up, to_vehicle)
    assert relay.downlink.passed == len(down) and relay.uplink.passed == len(up)
    assert relay.downlink.passed + relay.downlink.dropped == FRAMES
    assert relay.uplink.passed + relay.uplink.dropped == FRAMES
    assert abs(relay.downlink.drop_fraction - LOSS) < TOLERANCE
    assert abs(relay.uplink.drop_fraction - LOSS) < TOLERANCE


def test_udp_drops_whole_datagrams_at_the_set_fraction_and_answers_the_vehicle():
    vehicle_port = free_udp_ports(1)
    to_client = frames(FRAMES, sysid=1, seed=4)
    to_vehicle = frames(FRAMES, sysid=255, seed=5)
    with LossyRelay(f"udpin:127.0.0.1:{vehicle_port}", loss_down=LOSS, loss_up=0.5,
                    seed=2) as relay:
        _, host, client_port = parse_endpoint(relay.connect)
        client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        client.bind((host, client_port))  # the control center's udpin
        vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        vehicle.bind(("127.0.0.1", 0))
        client_got: list[bytes] = []
        relay_addr = None
        for k, f in enumerate(to_client):  # paced, so loopback buffers never overflow
            vehicle.sendto(f, ("127.0.0.1", vehicle_port))
            if k % PACE == 0:
                time.sleep(0.005)
                client_got += _drain(client)
        client_got += _drain(client, 0.5)
        relay_addr = _sender(client, relay, to_client[0], vehicle, vehicle_port)
        vehicle_got: list[bytes] = []
        for k, f in enumerate(to_vehicle):
            client.sendto(f, relay_addr)
            if k % PACE == 0:
                time.sleep(0.005)
                vehicle_got += _drain(vehicle)
        vehicle_got += _drain(vehicle, 0.5)
        client.close()
        vehicle.close()
    assert_subsequence(client_got, to_client + to_client[:1])
    assert_subsequence(vehicle_got, to_vehicle)
    assert all(parse_all(g) for g in client_got + vehicle_got)
    assert abs(relay.downlink.drop_fraction - LOSS) < TOLERANCE
    assert abs(relay.uplink.drop_fraction - 0.5) < TOLERANCE
    assert relay.uplink.passed == len(vehicle_got)


def _drain(sock: socket.socket, wait_s: float = 0.0) -> list[bytes]:
    sock.settimeout(wait_s if wait_s > 0 else 0.0)
    got = []
    while True:
        try:
            got.append(sock.recv(65536))
        except (BlockingIOError, TimeoutError):
            return got


def _sender(client: socket.socket, relay: LossyRelay, frame: bytes, vehicle: socket.socket,
            vehicle_port: int) -> tuple[str, int]:
    """The relay's address as the control center sees it: where its datagrams come from."""
    client.settimeout(2.0)
    for _ in range(50):  # a frame may be dropped on the way: send until one arrives
        vehicle.sendto(frame, ("127.0.0.1", vehicle_port))
        try:
            _, addr = client.recvfrom(65536)
            return addr
        except TimeoutError:
            continue
    raise AssertionError("nothing came through the relay")
