"""How fast can the mock fleet run and stay honest? 5 vehicles at rising --speedup.

For each speedup a fleet of 5 PX4-flavour vehicles flying a waypoint mission runs in its own
process; a client here counts, per vehicle, HEARTBEAT and GLOBAL_POSITION_INT against the
vehicle's own ``time_boot_ms`` and against the wall clock. A speedup is *honest* when, for every
vehicle,

- the clock is honest: time_boot_ms advances ``speedup`` x the wall clock, within 5 %;
- the streams are honest: GLOBAL_POSITION_INT at 5 Hz and HEARTBEAT at 1 Hz of vehicle time,
  within 10 % (one message of counting slack);
- the telemetry is timely: 95 % of positions arrive within 0.5 s of vehicle time of when they
  were stamped (relative to the best-case delay), so a ground station sees a live vehicle.

Reported with the fleet process's CPU (user + system seconds per wall second, from
/proc/<pid>/stat). Run: ``.venv/bin/python benchmarks/bench_mock.py [--speedups 1,5,10,...]``.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import select
import socket
import struct
import subprocess
import sys
import time

GPI_ID, HB_ID = 33, 0
GPI_HZ, HB_HZ = 5.0, 1.0
DRONES = 5
LAUNCH = (47.3977, 8.5456)


def serve(speedup: float, base: int) -> None:
    """Child: the fleet, each vehicle flying a 20-leg zigzag, until killed."""
    from mission.frame import LocalFrame
    from sitl_mock.mock.clock import ScaledClock
    from sitl_mock.mock.flavours import PX4
    from sitl_mock.mock.fleet import FleetPorts, MockFleet, fleet_configs

    async def main() -> None:
        configs = fleet_configs(drones=DRONES, flavour=PX4, launch_deg=LAUNCH)
        fleet = MockFleet(configs, ports=FleetPorts(api_port_base=base, gcs_port=base + DRONES),
                          clock=ScaledClock(speedup))
        await fleet.start()
        for v in fleet.vehicles:
            f = LocalFrame(*v.home_deg)
            path = [f.point_to_geodetic(200.0 * (k % 2), 40.0 * k) for k in range(1, 21)]
            v.fly_mission(path, alt_m=30.0)
        print("ready", flush=True)
        await fleet.run()

    asyncio.run(main())


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(speedup: float, warm_s: float, window_s: float) -> dict:
    from sitl_mock.mock.fleet import free_udp_ports

    base = free_udp_ports(DRONES + 1)
    socks = []
    for i in range(DRONES):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        s.bind(("127.0.0.1", base + i))
        s.setblocking(False)
        socks.append(s)
    child = subprocess.Popen([sys.executable, __file__, "--serve", str(speedup), str(base)],
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        stats = [{"gpi": 0, "hb": 0, "t0_ms": None, "t1_ms": None} for _ in range(DRONES)]
        t_warm = time.monotonic() + warm_s
        t_end = t_warm + window_s
        counting = False
        cpu0 = cpu1 = 0.0
        wall0 = wall1 = 0.0
        while True:
            now = time.monotonic()
            if not counting and now >= t_warm:
                counting, cpu0, wall0 = True, cpu_s(child.pid), now
            if now >= t_end:
                cpu1, wall1 = cpu_s(child.pid), now
                break
            ready, _, _ = select.select(socks, [], [], 0.05)
            for s in ready:
                i = socks.index(s)
                while True:
                    try:
                        data = s.recv(65536)
                    except BlockingIOError:
                        break
                    if not counting or len(data) < 12 or data[0] != 0xFD:
                        continue
                    msgid = data[7] | data[8] << 8 | data[9] << 16
                    st = stats[i]
                    if msgid == GPI_ID:
                        t_ms = struct.unpack_from("<I", data + b"\0" * 4, 10)[0]
                        st.setdefault("lags", []).append(time.monotonic() - t_ms / 1e3 / speedup)
                        if st["t0_ms"] is None:
                            st["t0_ms"], st["w0"] = t_ms, time.monotonic()
                        else:
                            st["gpi"] += 1
                        st["t1_ms"], st["w1"] = t_ms, time.monotonic()
                    elif msgid == HB_ID:
                        st["hb"] += 1
    finally:
        child.kill()
        child.wait()
        for s in socks:
            s.close()
    worst_clock = worst_gpi = worst_hb = worst_lag = 0.0
    for st in stats:
        if st["t0_ms"] is None or st["t1_ms"] == st["t0_ms"]:
            return {"speedup": speedup, "honest": False, "cpu": (cpu1 - cpu0) / (wall1 - wall0),
                    "note": "no positions"}
        veh_s = (st["t1_ms"] - st["t0_ms"]) / 1000.0
        wall_s = st["w1"] - st["w0"]
        worst_clock = max(worst_clock, abs(veh_s / (wall_s * speedup) - 1.0))
        want = veh_s * GPI_HZ
        worst_gpi = max(worst_gpi, max(0.0, abs(st["gpi"] - want) - 1) / want)
        want = window_s * speedup * HB_HZ
        worst_hb = max(worst_hb, max(0.0, abs(st["hb"] - want) - 1) / want)
        lags = sorted(x - min(st["lags"]) for x in st["lags"])
        worst_lag = max(worst_lag, lags[int(0.95 * (len(lags) - 1))] * speedup)
    honest = worst_clock <= 0.05 and worst_gpi <= 0.10 and worst_hb <= 0.10 and worst_lag <= 0.5
    return {"speedup": speedup, "honest": honest, "clock_err": worst_clock,
            "gpi_err": worst_gpi, "hb_err": worst_hb, "lag_s": worst_lag,
            "cpu": (cpu1 - cpu0) / (wall1 - wall0),
            "msgs_per_wall_s": sum(st["gpi"] for st in stats) / window_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speedups", default="1,5,10,20,50,100,200")
    ap.add_argument("--warm", type=float, default=1.0, help="wall seconds before counting")
    ap.add_argument("--window", type=float, default=4.0, help="wall seconds counted")
    ap.add_argument("--serve", nargs=2, metavar=("SPEEDUP", "PORT"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.serve:
        serve(float(a.serve[0]), int(a.serve[1]))
        return
    print(f"{DRONES} vehicles (PX4 flavour, flying), window {a.window:g} s wall; honest = clock "
          "within 5 %, GLOBAL_POSITION_INT 5 Hz and HEARTBEAT 1 Hz of vehicle time within 10 %, "
          "p95 position lag <= 0.5 s of vehicle time")
    print(f"{'speedup':>8} {'clock err':>10} {'GPI err':>8} {'HB err':>8} {'p95 lag':>8} "
          f"{'CPU':>6} {'GPI/s wall':>10}  verdict")
    best = None
    for sp in (float(x) for x in a.speedups.split(",")):
        r = measure(sp, a.warm, a.window)
        if "note" in r:
            print(f"{sp:>8g} {r['note']}")
            continue
        print(f"{sp:>8g} {r['clock_err']:>9.1%} {r['gpi_err']:>8.1%} {r['hb_err']:>8.1%} "
              f"{r['lag_s']:>7.2f}s {r['cpu']:>5.0%} {r['msgs_per_wall_s']:>10.0f}  "
              f"{'honest' if r['honest'] else 'NOT honest'}", flush=True)
        if r["honest"]:
            best = r
    if best is None:
        print("no speedup was honest")
    else:
        print(f"highest honest speedup: {best['speedup']:g} (fleet process CPU "
              f"{best['cpu']:.0%} of one core)")
    print("(CPU is user+system time of the fleet process per wall second; lag in vehicle s)")


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    main()
