"""Live terminal progress of a run (rich): drones, phase, swept %, clusters found, served users.

:class:`LiveView` redraws a table a few times a second from the control center's snapshot
(:meth:`gcs.control_center.ControlCenter.statuses`) and keeps the last event lines under it.
Without a terminal (CI, a pipe) it prints the event lines only.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

REFRESH_S = 0.5
EVENT_LINES = 6
PROGRESS_LINE_S = 10.0
"""Wall seconds between progress lines when the output is not a terminal (a log, a pipe, CI):
the table cannot redraw there, so a line says the same."""


class LiveView:
    def __init__(self, *, title: str, console: Console | None = None) -> None:
        self.title = title
        self.console = console or Console()
        self.events: deque[str] = deque(maxlen=EVENT_LINES)
        self.center: Any = None
        self._live: Live | None = None
        self._task: asyncio.Task[None] | None = None

    @property
    def interactive(self) -> bool:
        return self.console.is_terminal

    def event(self, text: str) -> None:
        """One notable event (a drone failing, a cluster, a takeover)."""
        self.events.append(text)
        if not self.interactive:
            self.console.print(text, highlight=False)

    def render(self) -> Group:
        table = Table(title=self.title, expand=False)
        for col in ("drone", "sysid", "phase", "swept", "battery", "note"):
            table.add_column(col, justify="right" if col in ("swept", "battery") else "left")
        c = self.center
        found = served = 0
        t = 0.0
        if c is not None:
            for s in c.statuses():
                bat = "-" if s.battery_pct is None else f"{s.battery_pct:.0f} %"
                table.add_row(str(s.drone + 1), str(s.sysid or "-"), s.phase,
                              f"{s.swept_pct:.0f} %", bat, (s.error or "")[:60])
            found = len(c.bus.detected)
            served = c.served
            t = c.mission_time_s()
        summary = Text(f"t = {t:.0f} s   clusters found: {found}   served users: {served}")
        return Group(table, summary, *(Text(e, style="dim") for e in self.events))

    def progress_line(self) -> str:
        """The table in one line: mission time, each drone's phase and swept share, clusters
        found and users served."""
        c = self.center
        if c is None:
            return ""
        drones = ", ".join(f"drone {s.drone + 1} {s.phase} {s.swept_pct:.0f} %"
                           for s in c.statuses())
        return (f"t = {c.mission_time_s():.0f} s: {drones}; clusters found: "
                f"{len(c.bus.detected)}; served users: {c.served}")

    async def _refresh(self) -> None:
        while True:
            if self._live is not None:
                self._live.update(self.render())
            await asyncio.sleep(REFRESH_S)

    async def _print_progress(self, period_s: float) -> None:
        while True:
            await asyncio.sleep(period_s)
            self.console.print(self.progress_line(), highlight=False, soft_wrap=True)

    def start(self, center: Any, *, progress_every_s: float = PROGRESS_LINE_S) -> None:
        self.center = center
        if self.interactive:
            self._live = Live(self.render(), console=self.console, refresh_per_second=4,
                              transient=False)
            self._live.start()
            self._task = asyncio.create_task(self._refresh())
        else:
            self._task = asyncio.create_task(self._print_progress(progress_every_s))

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        if self._live is not None:
            self._live.update(self.render())
            self._live.stop()
