"""The independent client probes (``shared/probes``, beside the repository) against one real
PX4 SITL instance: the MAVSDK checks MAVSDK users rely on (connect, telemetry, mission
round trip, arm, take-off, mission progress), held to the same bar as the mock's PX4 flavour.

Runs when ``PX4_SITL`` names the ``px4-sitl`` launcher and the probes are found; skipped with
the reason otherwise.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(600)]

PROBES = Path(os.environ.get("SWEEPSEARCH_PROBES",
                             Path(__file__).resolve().parents[3] / "shared" / "probes"))


def test_mavsdk_probe_passes_against_real_px4(px4_launcher, real_fleet):
    if not (PROBES / "mavsdk_probe.py").is_file():
        pytest.skip(f"probes not found in {PROBES}: set SWEEPSEARCH_PROBES")
    fleet = real_fleet("px4", px4_launcher, 1, speedup=1.0)
    port = int(fleet.instances[0].gcs_connect.rsplit(":", 1)[1])
    proc = subprocess.run([sys.executable, str(PROBES / "mavsdk_probe.py"), "--url",
                           f"udpin://127.0.0.1:{port}", "--api", "native", "--timeout", "120"],
                          capture_output=True, text=True, timeout=540)
    out = proc.stdout + proc.stderr
    print(out)
    assert proc.returncode == 0, out
    # the probe's own summary; MAVSDK may log a socket error after it as it shuts down
    assert "13 passed, 0 failed" in [line.strip() for line in out.splitlines()], out
