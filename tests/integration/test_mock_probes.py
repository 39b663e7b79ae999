"""Independent clients (shared/probes, beside the repository) judge ``sweepsearch sitl``.

PX4 flavour: the MAVSDK probe (native API, 13 checks), the pymavlink probe (26 checks against
the mission protocol spec) and the MAVProxy probe (wp load / wp list / modes) must pass every
check, each against its own drone of one fleet, all at once. ArduPilot flavour: the pymavlink
probe passes everything except the checks that real ArduPilot fails too (no streams until
asked, legacy MISSION_REQUEST, non-atomic upload, download rewritten ...: the 14 it fails on
ArduCopter SITL); those must fail, which shows the flavour's deviations are real.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl_mock.mock.fleet import free_udp_ports

pytestmark = pytest.mark.integration

PROBES = Path(os.environ.get("SWEEPSEARCH_PROBES",
                             Path(__file__).resolve().parents[3] / "shared" / "probes"))
SITL = [sys.executable, "-m", "gcs.cli", "sitl"]
# the checks real ArduCopter SITL (V4.7.0-dev) fails, measured with the same probe: no streams
# until asked, legacy MISSION_REQUEST (and a float MISSION_ITEM for one), non-atomic upload,
# frames and NaN rewritten on download, INVALID_SEQUENCE for an item out of order, ERROR for a
# last item re-sent after the ACK, no rel_alt / MISSION_CURRENT without streams
ARDUPILOT_DEVIATIONS = {"telemetry_streams", "mission_upload", "mission_download_compare",
                        "upload_interrupted_restart", "upload_abandoned_keeps_previous",
                        "duplicate_item", "out_of_sequence_item", "gcs_cancel_upload",
                        "final_ack_lost_resend", "out_of_range_request",
                        "legacy_mission_request", "huge_count", "takeoff", "mission_progress"}

if not PROBES.is_dir():
    pytest.skip(f"probes not found in {PROBES}", allow_module_level=True)


def start_sitl(drones, autopilot, base):
    cmd = [*SITL, "--drones", str(drones), "--autopilot", autopilot, "--speedup", "5",
           "--api-port-base", str(base), "--gcs-port", str(base + drones), "--no-emulator",
           "--launch=47.397742,8.545594"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    line = proc.stdout.readline()
    assert "sweepsearch sitl" in line, line
    return proc


def probe(name, *args):
    return subprocess.Popen([sys.executable, str(PROBES / name), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def verdict(proc, timeout_s=240):
    out, _ = proc.communicate(timeout=timeout_s)
    lines = out.strip().splitlines()
    summary = lines[-1] if lines else ""
    failed = {m.group(1) for m in (re.match(r"FAIL (\S+)", ln) for ln in lines) if m}
    passed = {m.group(1) for m in (re.match(r"PASS (\S+)", ln) for ln in lines) if m}
    return summary, passed, failed, out


def stop(proc):
    proc.terminate()
    try:
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 0, out
    assert "stopped" in out


def test_probes_pass_against_sitl_px4_and_show_the_ardupilot_deviations():
    base = free_udp_ports(4)
    apm_base = free_udp_ports(2)
    px4 = start_sitl(3, "px4", base)
    apm = start_sitl(1, "ardupilot", apm_base)
    try:
        time.sleep(0.5)
        runs = {
            "mavsdk": probe("mavsdk_probe.py", "--url", f"udpin://127.0.0.1:{base}",
                            "--api", "native", "--timeout", "30"),
            "pymavlink": probe("pymavlink_probe.py", "--url", f"udpin://127.0.0.1:{base + 1}",
                               "--timeout", "30", "--abandon-wait", "5"),
            "mavproxy": probe("mavproxy_probe.py", "--master", f"udpin:127.0.0.1:{base + 2}",
                              "--timeout", "30"),
            "pymavlink-ardupilot": probe("pymavlink_probe.py", "--url",
                                         f"udpin://127.0.0.1:{apm_base}", "--timeout", "15",
                                         "--abandon-wait", "5"),
        }
        results = {name: verdict(p) for name, p in runs.items()}
    finally:
        stop(px4)
        stop(apm)
    for name, (*_, out) in results.items():
        print(f"--- {name}\n{out}")
    assert results["mavsdk"][0] == "13 passed, 0 failed", results["mavsdk"][3]
    assert results["pymavlink"][0] == "26 passed, 0 failed", results["pymavlink"][3]
    assert results["mavproxy"][0] == "4 passed, 0 failed", results["mavproxy"][3]
    summary, passed, failed, out = results["pymavlink-ardupilot"]
    assert failed == ARDUPILOT_DEVIATIONS, out
    assert {"vehicle_rerequests_missing_item", "foreign_target_ignored", "count_zero_clears",
            "download_empty", "mission_clear_all", "arm", "mission_start"} <= passed


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavwp_loads_a_qgc_wpl_file_uploads_it_and_reads_it_back(autopilot, tmp_path):
    """pymavlink's own tools: mavwp loads the file, mavutil carries the mission protocol."""
    from pymavlink import mavutil, mavwp

    from sitl_mock.mock.clock import ScaledClock
    from sitl_mock.mock.flavours import FLAVOURS
    from sitl_mock.mock.fleet import FleetPorts, FleetThread, fleet_configs

    home = (47.397742, 8.545594)
    rows = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{home[0]:.7f}\t{home[1]:.7f}\t488.0\t1"]
    for i in range(1, 6):
        rows.append(f"{i}\t0\t3\t16\t0\t2\t0\t0\t{home[0] + i * 2e-4:.7f}\t{home[1]:.7f}\t"
                    f"{20 + i}.000000\t1")
    path = tmp_path / "survey.waypoints"
    path.write_text("\n".join(rows) + "\n")
    base = free_udp_ports(2)
    configs = fleet_configs(drones=1, flavour=FLAVOURS[autopilot], launch_deg=home)
    with FleetThread(configs, ports=FleetPorts(api_port_base=base, gcs_port=base + 1),
                     clock=ScaledClock(10.0)):
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base}", source_system=252,
                                          dialect="common")
        try:
            conn.wait_heartbeat(timeout=10)
            loader = mavwp.MAVWPLoader(conn.target_system, conn.target_component)
            assert loader.load(str(path)) == 6
            conn.waypoint_count_send(loader.count())
            end = time.monotonic() + 20
            ack = None
            no_space = 0
            while ack is None and time.monotonic() < end:
                m = conn.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                                    blocking=True, timeout=1)
                if m is None:
                    continue
                if m.get_type() == "MISSION_ACK" and m.type == 4 and not no_space:
                    no_space += 1  # ArduPilot's storage is not ready right after boot: retry
                    conn.waypoint_count_send(loader.count())
                elif m.get_type() == "MISSION_ACK":
                    ack = m
                else:
                    conn.mav.send(loader.wp(m.seq))
            assert ack is not None and ack.type == 0
            conn.waypoint_request_list_send()
            n = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=5).count
            back = []
            for seq in range(n):
                conn.mav.mission_request_int_send(conn.target_system, conn.target_component, seq)
                back.append(conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=5))
        finally:
            conn.close()
    assert n == 6
    for seq in range(1, 6):  # item 0 is home in both files (ArduPilot replaces it with its own)
        want = loader.wp(seq)
        assert (back[seq].command, back[seq].frame) == (want.command, want.frame)
        # mavwp sends the legacy float MISSION_ITEM: float32 degrees, half an ulp = 1.9e-6 deg
        assert abs(back[seq].x - want.x * 1e7) <= 19.1 and abs(back[seq].y - want.y * 1e7) <= 19.1
        assert back[seq].z == pytest.approx(want.z)
    assert no_space == (1 if autopilot == "ardupilot" else 0)
