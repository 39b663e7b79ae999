"""The live view when the output is not a terminal (a log file, a pipe, CI): issue 11 found
live progress only on a terminal; there, a progress line every few seconds says the same."""

from __future__ import annotations

import asyncio
import io
from types import SimpleNamespace

from rich.console import Console

from gcs.control_center import DroneStatus
from gcs.live_view import LiveView


class FakeCenter:
    bus = SimpleNamespace(detected=[object()])
    served = 1234

    def statuses(self) -> list[DroneStatus]:
        return [DroneStatus(drone=0, sysid=1, phase="sweep", path_index=2, path_len=4,
                            swept_pct=40.0, battery_pct=80.0, error=None),
                DroneStatus(drone=1, sysid=2, phase="arc", path_index=1, path_len=4,
                            swept_pct=25.0, battery_pct=None, error=None)]

    def mission_time_s(self) -> float:
        return 321.0


async def test_progress_lines_when_the_output_is_not_a_terminal():
    out = io.StringIO()
    view = LiveView(title="t", console=Console(file=out, force_terminal=False))
    assert not view.interactive
    view.start(FakeCenter(), progress_every_s=0.05)
    await asyncio.sleep(0.18)
    await view.stop()
    lines = [line for line in out.getvalue().splitlines() if line.startswith("t = ")]
    assert len(lines) >= 2
    assert lines[0] == ("t = 321 s: drone 1 sweep 40 %, drone 2 arc 25 %; clusters found: 1; "
                        "served users: 1234")
