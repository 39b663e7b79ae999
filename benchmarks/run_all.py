"""Run every benchmark in this folder, one after the other, with its default arguments.

    .venv/bin/python benchmarks/run_all.py [--only plan,oracle,...]

Each script prints its own figures; this only runs them in sequence (the machine is shared, so
never in parallel) and says how long each took.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ORDER = ("cli", "plan", "nofly", "oracle", "simulator", "campaign", "fields", "search_fields",
         "sensing_bound", "mock", "loop")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(ORDER),
                        help=f"comma-separated subset of {', '.join(ORDER)}")
    names = [n.strip() for n in parser.parse_args().only.split(",") if n.strip()]
    unknown = [n for n in names if n not in ORDER]
    if unknown:
        parser.error(f"--only: unknown benchmark(s) {', '.join(unknown)}; use {', '.join(ORDER)}")
    failed = []
    for name in names:
        script = HERE / f"bench_{name}.py"
        sys.stdout.write(f"\n=== {script.name} ===\n")
        sys.stdout.flush()
        start = time.monotonic()
        env = {**os.environ, "PYTHONPATH": str(HERE.parent)}
        code = subprocess.call([sys.executable, str(script)], cwd=HERE.parent, env=env)
        took_s = time.monotonic() - start
        sys.stdout.write(f"=== {script.name}: exit {code} in {took_s:.1f} s ===\n")
        if code:
            failed.append(name)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
