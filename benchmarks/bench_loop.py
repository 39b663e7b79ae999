"""How fast the closed loop can run: 5 drones at rising simulator speedups.

For each speedup: the mock fleet and user emulator (``sweepsearch sitl`` subprocess), the
control center and the 5 agents (this process) fly the embedded demo scenario with 5 drones
to the end. Reported per speedup: wall time, the mission outcome, clusters found, served vs
the full-knowledge placement, the share of USERS samples the agents stepped on (of one per
T_s of mission time), how far a sample's vehicle time lagged the newest position when the agent
used it (mean / max, vehicle seconds), command failures, and the CPU of this process (control
center + agents) and of the mock-fleet process, in % of one core; and the control center's
separation monitor (pairs that lost separation, pairs predicted to, the closest pair).

The loop "keeps up" at a speedup when the mission is deployed, at least 90 % of the samples
were used and the mean lag stays under one sample period. (The outcome itself varies a little
from run to run at any speedup: on the demo field two clusters 320 m apart are served by one
spot or by two depending on which drone meets them first.)

    .venv/bin/python benchmarks/bench_loop.py                  # speedups 10 20 40 80
    .venv/bin/python benchmarks/bench_loop.py --speedups 30 60 --autopilot ardupilot
    .venv/bin/python benchmarks/bench_loop.py --speedups 10 --drones 8 --return-after 30
"""

from __future__ import annotations

import argparse
import asyncio
import os
import resource
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from gcs.commands.demo import demo_inputs, start_mock_fleet
from gcs.commands.run import fly
from gcs.config_io import default_scenario


def _proc_cpu_s(pid: int) -> float:
    """utime + stime of a process (Linux /proc), seconds."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks


def _self_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


async def one(speedup: float, autopilot: str, drones: int, folder: Path,
              return_after_s: float | None = None) -> dict:
    config = default_scenario()
    config = replace(config, fleet=replace(config.fleet, drones=drones, proportions=None,
                                           return_after_s=return_after_s),
                     time_limit_s=2000.0 if return_after_s is None else 3000.0)
    area, users, config_path, users_csv = demo_inputs(folder, config)
    fleet = start_mock_fleet(config_path=config_path, users_csv=users_csv, drones=drones,
                             autopilot=autopilot, speedup=speedup,
                             log_path=folder / "sitl.log")
    wall0, cpu0 = time.monotonic(), _self_cpu_s()
    fleet_cpu = float("nan")
    try:
        result = await fly(config, area, fleet.connections, folder / "out", users=users,
                           speedup=speedup, connect_timeout_s=30.0, report=False)
    finally:
        fleet_cpu = _proc_cpu_s(fleet.proc.pid)
        fleet.stop()
    wall = time.monotonic() - wall0
    cpu = _self_cpu_s() - cpu0
    agents = result["agents"].values()
    if not agents:
        raise SystemExit(f"x{speedup:g}: no drone flew: {result['failed']}")
    expected = max(result["ended_s"] / result["sample_period_s"], 1.0)
    used = min(a["users_samples"] for a in agents) / expected
    lag_mean = max(a["sample_lag_mean_s"] for a in agents)
    lag_max = max(a["sample_lag_max_s"] for a in agents)
    found = len(result["detected"])
    keeps_up = (result["outcome"] in ("deployed", "landed") and used >= 0.9
                and lag_mean < result["sample_period_s"])
    return {"speedup": speedup, "wall_s": wall, "outcome": result["outcome"],
            "mission_s": result["ended_s"], "found": found, "clusters": len(users.clusters_m),
            "served": result["served"], "best": result.get("full_knowledge_served"),
            "used": used, "lag_mean_s": lag_mean, "lag_max_s": lag_max,
            "cmd_fail": sum(a["command_failures"] for a in agents),
            "cpu_cc_pct": 100.0 * cpu / wall, "cpu_fleet_pct": 100.0 * fleet_cpu / wall,
            "keeps_up": keeps_up, "separation": result["separation"]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speedups", type=float, nargs="+", default=[10.0, 20.0, 40.0, 80.0])
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--drones", type=int, default=5)
    p.add_argument("--return-after", type=float, default=None, metavar="S",
                   help="after the deployment, hover S s, then fly home and land in turn")
    args = p.parse_args()
    rows = []
    for s in args.speedups:
        with tempfile.TemporaryDirectory(prefix="bench_loop_") as tmp:
            row = asyncio.run(one(s, args.autopilot, args.drones, Path(tmp),
                                  args.return_after))
        rows.append(row)
        print(f"x{row['speedup']:>5g}: {row['wall_s']:6.1f} s wall, {row['outcome']:10s} at "
              f"{row['mission_s']:5.0f} s, clusters {row['found']}/{row['clusters']}, served "
              f"{row['served']}/{row['best']}, samples used {100 * row['used']:5.1f} %, lag "
              f"mean {row['lag_mean_s']:.2f} s max {row['lag_max_s']:.2f} s, cmd failures "
              f"{row['cmd_fail']}, CPU control center+agents {row['cpu_cc_pct']:5.1f} %, mock "
              f"fleet {row['cpu_fleet_pct']:5.1f} %", flush=True)
        sep, closest = row["separation"], row["separation"]["closest"]
        print(f"        separation: {sep['losses']} lost, {sep['warnings']} predicted, "
              f"{sep.get('holds', 0)} holds; closest "
              + ("none at the same level" if closest is None else
                 f"{closest['horizontal_m']} m, drones {closest['drones']} "
                 f"({', '.join(closest['phases'])}) at {closest['t']} s"), flush=True)

    ok = [r["speedup"] for r in rows if r["keeps_up"]]
    print("keeps up at: " + ", ".join(f"x{r['speedup']:g} {'yes' if r['keeps_up'] else 'no'}"
                                     for r in rows))
    print(f"highest speedup the loop keeps up with ({args.drones} drones, {args.autopilot}): "
          f"{max(ok):g}" if ok else "the loop kept up at none of these speedups")


if __name__ == "__main__":
    main()
