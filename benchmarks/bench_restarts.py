"""Issue 9's proof: twenty control-center SIGKILLs at random moments of one mock run.

One ``sweepsearch sitl`` mock fleet (PX4 flavour, the closed-loop tests' demo field: 3 drones,
3 clusters) and one ``sweepsearch run --out DIR``, killed with SIGKILL ``--kills`` times at
seeded random moments spread over take-off, sweep, search and deployment, restarted each time
on the same ``--out`` (:mod:`tests.integration.kill_campaign`). Then the checks of
``tests/integration/test_closed_loop_restarts.py``: the last run ends deployed (exit 0), every
true cluster detected once and none saved before a kill lost, no resumed drone sent back
along its lane behind its saved point, the tlog read by pymavlink to its end. Prints one line
per restart and drone (how far behind its saved point it went) and the wall time.

    .venv/bin/python benchmarks/bench_restarts.py                     # 20 kills, 30x
    .venv/bin/python benchmarks/bench_restarts.py --kills 20 --seed 3 --speedup 20
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from tests.integration.kill_campaign import kill_campaign, sent_back_m, tlog_messages
from tests.integration.loop_harness import clusters_found_once
from tests.integration.test_closed_loop_restarts import check_campaign


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kills", type=int, default=20)
    p.add_argument("--seed", type=int, default=9)
    p.add_argument("--speedup", type=float, default=30.0)
    p.add_argument("--keep", type=Path, default=None, help="work in this folder (kept)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-restarts-") as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        started = time.monotonic()
        campaign = kill_campaign(work, kills=args.kills, seed=args.seed, speedup=args.speedup)
        wall_s = time.monotonic() - started
        r = campaign.run.result
        print(f"kills {len(campaign.restarts)} (" + ", ".join(
            f"{m}: {sum(x.moment == m for x in campaign.restarts)}"
            for m in ("take-off", "restart", "sweep", "search", "deployment")) + ")")
        print(f"final run: exit {campaign.rc}, outcome {r['outcome']}, restarts saved "
              f"{r['restarts']}, mission time {r['ended_s']:.0f} s, sweep done "
              f"{r['sweep_done_s']} s")
        print(f"clusters found (per true cluster): {clusters_found_once(campaign.run)}, "
              f"served {r['served']} of {r.get('full_knowledge_served')} (full knowledge)")
        back = sent_back_m(campaign)
        for b in back:
            print(f"  restart {b['restart']:2d} ({b['moment']:10s}) drone {b['drone']}: saved at "
                  f"{b['saved_m']:5d} m along its path, lowest after {b['min_m']:5d} m, sent "
                  f"back {b['back_m']} m")
        print(f"worst sent back: {max((b['back_m'] for b in back), default=0)} m over "
              f"{len(back)} resumed sweeps")
        print(f"tlog: {tlog_messages(campaign.run.out)} messages read by pymavlink")
        print(f"wall time {wall_s:.0f} s")
        try:
            check_campaign(campaign, len(campaign.restarts))
        except AssertionError as exc:
            print(f"FAILED: {exc}")
            return 1
        if len(campaign.restarts) != args.kills:
            print(f"FAILED: {len(campaign.restarts)} kills of {args.kills}")
            return 1
        print("OK")
    return 0


if __name__ == "__main__":
    sys.exit(main())
