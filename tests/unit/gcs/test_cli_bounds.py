"""Numbers a user can set have bounds (issue 9, row 9): each value that used to hang the
command, overflow or be accepted is one line on stderr naming the flag or key and the allowed
range, exit code 2, no traceback, well before the time limit here."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.shapes import geojson_polygon

ROOT = Path(__file__).resolve().parents[3]
HANG_S = 60.0  # a command that used to hang is killed after this


def sweepsearch(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gcs.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=HANG_S,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "HOME": str(cwd)})


def config(tmp_path: Path, text: str) -> str:
    path = tmp_path / "c.toml"
    path.write_text(text)
    return str(path)


WIDE = geojson_polygon([(0.0, -170.0), (0.0, 170.0), (10.0, 170.0), (10.0, -170.0)])


@pytest.mark.parametrize("case, field, allowed", [
    ("sitl --speedup 1e9", "--speedup", "0.1..100"),
    ("run --speedup 1e9", "--speedup", "0.1..100"),
    ("demo --speedup 0.001", "--speedup", "0.1..100"),
    ("sitl --api-port-base 70000", "--api-port-base", "1..65531"),
    ("sitl --gcs-port 0", "--gcs-port", "1..65535"),
    ("plan sample_period_s = 1e-9", "search.sample_period_s", "0.1..60"),
    ("plan --sample-period 1e-9", "--sample-period", "0.1..60"),
    ("plan drones = 100000", "fleet.drones", "1..100"),
    ("plan --drones 100000", "--drones", "1..100"),
    ("plan altitude_m = 1e9", "fleet.altitude_m", "5000"),
    ("plan width_m = 1e9", "area", "150 km"),
    ("plan --area spanning -170..170 lon", "--area", "150 km"),
])
def test_out_of_range_numbers_are_one_line_errors(tmp_path, case, field, allowed):
    command, _, what = case.partition(" ")
    out = ["--out", str(tmp_path / "out")] if command in ("plan", "run", "demo") else []
    if what.startswith("--area"):
        (tmp_path / "wide.geojson").write_text(json.dumps(WIDE))
        args = [command, "--area", str(tmp_path / "wide.geojson"), *out]
    elif what.startswith("--"):
        args = [command, *what.split(), *out]
    else:
        section = {"sample_period_s": "search", "drones": "fleet", "altitude_m": "fleet",
                   "width_m": "area"}[what.split()[0]]
        args = [command, "--config", config(tmp_path, f"[{section}]\n{what}\n"), *out]
    if command == "run":
        args += ["--connect", "udpin:127.0.0.1:14540"]
    done = sweepsearch(args, tmp_path)
    assert done.returncode == 2, done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr[-2000:]
    assert field in lines[0] and allowed in lines[0]
