"""Time the command line as a user meets it: ``--help``, a bad flag, and ``plan`` end to end.

Each command runs as a fresh process (``python -m gcs.cli`` from the repository root, so the
checkout's code is timed, not whichever one the venv's console script points at); the median
wall time of ``--runs`` is printed. Then ``plan`` on the demo scenario is split: the planning
itself (area, plan_fleet), the exports (every file, the map PNG apart) and the rest, which is
interpreter start and imports. Target: ``--help`` and argument errors under 0.5 s.

    .venv/bin/python benchmarks/bench_cli.py [--runs 5] [--config configs/demo.toml]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "gcs.cli"]
TARGET_S = 0.5


def wall_s(argv: list[str], runs: int) -> tuple[float, float, int]:
    """Median and max wall seconds of ``sweepsearch ARGV`` over ``runs``, and its exit code."""
    times = []
    code = 0
    for _ in range(runs):
        start = time.perf_counter()
        proc = subprocess.run([*CLI, *argv], cwd=ROOT, capture_output=True, check=False)
        times.append(time.perf_counter() - start)
        code = proc.returncode
    return statistics.median(times), max(times), code


def in_process_plan_s(config: str, out: Path) -> dict[str, float]:
    """The plan's stages timed in this process (imports done beforehand, not counted)."""
    from gcs.commands.plan import build_plan
    from gcs.config_io import add_common_flags
    from gcs.exports import write_plan_outputs
    from gcs.exports.map_figure import save_map

    parser = argparse.ArgumentParser()
    parser.add_argument("--area")
    parser.add_argument("--convex-hull", dest="convex_hull", action="store_true")
    add_common_flags(parser)
    args = parser.parse_args(["--config", config])
    start = time.perf_counter()
    plan, name, _ = build_plan(args)
    planned = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    write_plan_outputs(plan, out, name=name)
    written = time.perf_counter()
    save_map(plan, out / "map-again.png")
    mapped = time.perf_counter()
    return {"plan": planned - start, "exports": written - planned, "map": mapped - written}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--config", default=str(ROOT / "configs" / "demo.toml"))
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        cases = {
            "python -c pass (interpreter start)": None,
            "--help": ["--help"],
            "plan --help": ["plan", "--help"],
            "plan --bogus (argparse error)": ["plan", "--bogus"],
            "plan --drones 0 (bad value)": ["plan", "--drones", "0", "--out", f"{tmp}/bad"],
            "run --help": ["run", "--help"],
            "plan --config demo (end to end)": ["plan", "--config", args.config, "--out",
                                                f"{tmp}/plan"],
        }
        results = {}
        for label, argv in cases.items():
            if argv is None:
                times = []
                for _ in range(args.runs):
                    start = time.perf_counter()
                    subprocess.run([sys.executable, "-c", "pass"], check=True)
                    times.append(time.perf_counter() - start)
                median, worst, code = statistics.median(times), max(times), 0
            else:
                median, worst, code = wall_s(argv, args.runs)
            results[label] = median
            flag = "" if argv is None or "end to end" in label or median < TARGET_S else \
                f"  (OVER the {TARGET_S} s target)"
            print(f"{label:36s} median {median:6.3f} s  max {worst:6.3f} s  exit {code}{flag}")
        stages = in_process_plan_s(args.config, Path(tmp) / "inproc")
    end_to_end = results["plan --config demo (end to end)"]
    print(f"plan in process: planning {stages['plan'] * 1e3:.1f} ms, exports "
          f"{stages['exports'] * 1e3:.0f} ms (the map alone {stages['map'] * 1e3:.0f} ms); "
          f"end to end {end_to_end:.2f} s, so imports and start "
          f"~{end_to_end - stages['plan'] - stages['exports']:.2f} s")


if __name__ == "__main__":
    main()
