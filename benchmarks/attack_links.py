"""Issue 9, rows 1-3, against a real run: the mock fleet and ``sweepsearch run`` on the demo
scenario at 10x, with an attacker on the control center's per-drone UDP ports sending, from its
own port, a ``\\xfd`` datagram 20 times a second to drone 1's port (a 3-byte frame header every
10th), and twice a second a forged NAMED_VALUE_INT USERS = 3997 with drone 2's system id and
component 25 to drone 2's port and a forged SYS_STATUS (battery 5 %) with drone 3's to drone 3's.
Prints the run's outcome, users served, clusters found and ``rejected_frames``. With
``--signing-key FILE`` the fleet and the control center sign (issue 9, MAVLink 2 signing) and
the attacker, who lacks the key, sends every forgery twice: unsigned and signed with another key.

    .venv/bin/python benchmarks/attack_links.py [--speedup 10] [--out runs/attack]
        [--signing-key FILE]
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.signing import enable_signing, key_from_passphrase
from sitl_mock.mock.fleet import free_udp_ports

ROOT = Path(__file__).resolve().parents[1]


def attack(base: int, stop: threading.Event, *, wrong_key: bool) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    forgers = [(mavlink.MAVLink(None, srcSystem=2, srcComponent=25),
                mavlink.MAVLink(None, srcSystem=3, srcComponent=1))]
    if wrong_key:
        signed = (mavlink.MAVLink(None, srcSystem=2, srcComponent=25),
                  mavlink.MAVLink(None, srcSystem=3, srcComponent=1))
        for codec in signed:
            enable_signing(codec, key_from_passphrase("a-guess"), link_id=0)
        forgers.append(signed)
    t0 = time.monotonic()
    k = 0
    while not stop.is_set():
        k += 1
        sock.sendto(b"\xfd\x09\x00" if k % 10 == 0 else b"\xfd", ("127.0.0.1", base))
        if k % 10 == 0:
            t_ms = int((time.monotonic() - t0) * 1e4)
            for users, autopilot3 in forgers:
                sock.sendto(bytes(mavlink.MAVLink_named_value_int_message(t_ms, b"USERS", 3997)
                                  .pack(users)), ("127.0.0.1", base + 1))
                sock.sendto(bytes(mavlink.MAVLink_sys_status_message(
                    0, 0, 0, 0, 11000, 0, 5, 0, 0, 0, 0, 0, 0).pack(autopilot3)),
                    ("127.0.0.1", base + 2))
        time.sleep(0.05)
    sock.close()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speedup", default="10")
    p.add_argument("--out", default=str(ROOT / "runs" / "attack"))
    p.add_argument("--signing-key", metavar="FILE", help="sign the fleet and the control center")
    args = p.parse_args()
    signing = [] if args.signing_key is None else ["--signing-key", args.signing_key]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cli = [sys.executable, "-m", "gcs.cli"]
    config = str(ROOT / "configs" / "demo.toml")
    subprocess.run([*cli, "simulate", "--config", config, "--out", str(out / "field")],
                   check=True, capture_output=True)
    users = str(out / "field" / "users.csv")
    base = free_udp_ports(4)  # drones 1-3 send to base..base+2, the GCS port is base+3
    with (out / "sitl.log").open("wb") as log:
        fleet = subprocess.Popen([*cli, "sitl", "--config", config, "--users", users,
                                  "--speedup", args.speedup, "--api-port-base", str(base),
                                  "--gcs-port", str(base + 3), *signing], stdout=log,
                                 stderr=subprocess.STDOUT)
    stop = threading.Event()
    attacker = threading.Thread(target=attack, args=(base, stop), daemon=True,
                                kwargs={"wrong_key": bool(signing)})
    try:
        time.sleep(2.0)
        attacker.start()
        connects = [a for i in range(3) for a in ("--connect", f"udpin:127.0.0.1:{base + i}")]
        done = subprocess.run([*cli, "run", *connects, "--config", config, "--speedup",
                               args.speedup, "--users", users, "--out", str(out / "run"),
                               *signing],
                              capture_output=True, text=True)
    finally:
        stop.set()
        fleet.terminate()
        fleet.wait(10)
    r = json.loads((out / "run" / "result.json").read_text())
    print(f"exit {done.returncode}: {r['outcome']}, {r['served']} of "
          f"{r.get('full_knowledge_served')} users served, {len(r['detected'])} clusters, "
          f"rejected {r.get('rejected_frames')}, failed {r['failed']}")
    return done.returncode


if __name__ == "__main__":
    sys.exit(main())
