"""Crash-safe run state in the output folder: ``run_state.json``, rewritten atomically.

What a restarted ``sweepsearch run`` on the same ``--out`` needs to go on without losing
anything: the 'detected' registry and the deployment candidates, every drone's mission path
(with any takeover extension), progress and phase, the takeovers done, the timeline so far and
each drone's vehicle time at launch (the mission clock). Positions are stored in degrees, so
the file does not depend on a frame.

Every save writes a temporary file in the same folder, flushes it to disk and renames it over
the old one (:func:`gcs.run_outputs.write_atomic`), so a crash at any moment leaves either the
old or the new state, never a torn file. A folder that fails (disk full, read-only) keeps the
latest state in memory until it can be written (:class:`gcs.run_outputs.RunOutputs`).
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from gcs.run_outputs import RunOutputs, write_atomic
from mission.deployment import Spot
from mission.errors import InvalidInput
from mission.frame import LocalFrame

log = logging.getLogger(__name__)

STATE_FILE = "run_state.json"
STATE_VERSION = 1


@dataclass(frozen=True, kw_only=True)
class SpotRecord:
    """A spot in degrees: where, how many users, which drone (0-based), when (mission s)."""

    lat_deg: float
    lon_deg: float
    users: int
    drone: int
    t_s: float

    @classmethod
    def from_spot(cls, spot: Spot, frame: LocalFrame) -> SpotRecord:
        lat, lon = frame.point_to_geodetic(*spot.position_m)
        return cls(lat_deg=round(float(lat), 8), lon_deg=round(float(lon), 8),
                   users=int(spot.users), drone=int(spot.drone), t_s=round(float(spot.t_s), 3))

    def to_spot(self, frame: LocalFrame) -> Spot:
        x, y = frame.point_to_local(self.lat_deg, self.lon_deg)
        return Spot(position_m=(float(x), float(y)), users=self.users, drone=self.drone,
                    t_s=self.t_s)


@dataclass(frozen=True, kw_only=True)
class DroneRecord:
    """One drone's progress. ``phase``: "pending", "failed", "lost", or the strategy's phase."""

    drone: int  # 0-based
    sysid: int | None = None
    phase: str = "pending"
    launched: bool = False
    launch_boot_s: float | None = None  # vehicle time (time_boot_ms / 1000) at launch
    path_deg: tuple[tuple[float, float], ...] = ()  # the uploaded mission's waypoints
    with_takeoff: bool = True  # the mission starts with take-off and speed items
    path_index: int = 0
    position_deg: tuple[float, float] | None = None
    launch_deg: tuple[float, float] | None = None  # where it took off
    breakpoint_deg: tuple[float, float] | None = None  # where the current search left the path
    breakpoint_index: int | None = None
    # the search in flight (phase "arc"): its encounter and the heading there, to fly it again
    search_deg: tuple[float, float] | None = None
    search_heading_rad: float | None = None
    error: str | None = None
    inherited: tuple[int, ...] = ()  # drones whose remainder this one took over
    deploy_deg: tuple[float, float] | None = None
    deploy_alt_m: float | None = None  # the transit's layer altitude above home


@dataclass(frozen=True, kw_only=True)
class TakeoverRecord:
    failed: int
    successor: int
    t_s: float
    remainder_m2: float
    # the remainder handed over, its outline (lat, lon): swept again should the successor fail
    remainder_deg: tuple[tuple[float, float], ...] = ()
    successor_path_len: int = 0  # the successor's path waypoints before the extension
    undone: bool = False  # the failed drone came back and flies its remainder itself


@dataclass(frozen=True, kw_only=True)
class RunState:
    version: int = STATE_VERSION
    scenario: str = ""
    drones: tuple[DroneRecord, ...] = ()
    detected: tuple[SpotRecord, ...] = ()
    candidates: tuple[SpotRecord, ...] = ()
    takeovers: tuple[TakeoverRecord, ...] = ()
    timeline: tuple[dict[str, Any], ...] = ()
    sweep_done_s: float | None = None
    deploying: bool = False
    verified: bool = False  # the deployment's second round has run (mission.verification)
    recovering: bool = False  # the fleet is flying home to land (mission.recovery)
    finished: bool = False
    restarts: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def drone(self, k: int) -> DroneRecord:
        return self.drones[k]

    def with_drone(self, record: DroneRecord) -> RunState:
        drones = list(self.drones)
        drones[record.drone] = record
        return replace(self, drones=tuple(drones))


def state_to_dict(state: RunState) -> dict[str, Any]:
    return asdict(state)


def _tuple2(v: Any) -> tuple[float, float] | None:
    return None if v is None else (float(v[0]), float(v[1]))


def state_from_dict(data: dict[str, Any]) -> RunState:
    """Rebuild a :class:`RunState`; :class:`InvalidInput` if the file is not one of ours."""
    try:
        if data.get("version") != STATE_VERSION:
            raise ValueError(f"version {data.get('version')!r}")
        drones = tuple(
            DroneRecord(**{**d, "path_deg": tuple((float(a), float(b)) for a, b in d["path_deg"]),
                           "position_deg": _tuple2(d.get("position_deg")),
                           "launch_deg": _tuple2(d.get("launch_deg")),
                           "breakpoint_deg": _tuple2(d.get("breakpoint_deg")),
                           "search_deg": _tuple2(d.get("search_deg")),
                           "deploy_deg": _tuple2(d.get("deploy_deg")),
                           "inherited": tuple(d.get("inherited", ()))})
            for d in data["drones"])
        return RunState(
            version=STATE_VERSION, scenario=str(data.get("scenario", "")), drones=drones,
            detected=tuple(SpotRecord(**s) for s in data["detected"]),
            candidates=tuple(SpotRecord(**s) for s in data["candidates"]),
            takeovers=tuple(TakeoverRecord(**{**t, "remainder_deg": tuple(
                (float(a), float(b)) for a, b in t.get("remainder_deg", ()))})
                for t in data["takeovers"]),
            timeline=tuple(data["timeline"]), sweep_done_s=data.get("sweep_done_s"),
            deploying=bool(data.get("deploying", False)),
            verified=bool(data.get("verified", False)),
            recovering=bool(data.get("recovering", False)),
            finished=bool(data.get("finished", False)), restarts=int(data.get("restarts", 0)),
            extra=dict(data.get("extra", {})))
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidInput(STATE_FILE, f"cannot resume from it ({exc})",
                           "give a fresh --out folder, or delete run_state.json to start over"
                           ) from exc


def state_text(state: RunState) -> str:
    """The ``run_state.json`` content."""
    return json.dumps(state_to_dict(state), indent=1) + "\n"


def save_state(folder: Path, state: RunState) -> Path:
    path = Path(folder) / STATE_FILE
    write_atomic(path, state_text(state))
    return path


def load_state(folder: Path) -> RunState | None:
    """The saved state of a run in ``folder``, or None when there is none."""
    path = Path(folder) / STATE_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise InvalidInput(STATE_FILE, f"cannot read {path} ({exc})",
                           "check the --out folder's permissions") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInput(STATE_FILE, f"{path} is not valid JSON ({exc.msg})",
                           "delete run_state.json to start over") from exc
    return state_from_dict(data)


class StateStore:
    """The current state, saved on every change (only when something changed).

    Saved through ``outputs``: when the folder fails, the latest state waits in memory and is
    written as soon as the folder accepts it (never an exception that would stop the flight).
    """

    def __init__(self, folder: Path, state: RunState, *,
                 outputs: RunOutputs | None = None) -> None:
        self.folder = Path(folder)
        self.state = state
        self.outputs = outputs if outputs is not None else RunOutputs(self.folder)
        self.saves = 0
        self._saved: RunState | None = None

    def update(self, state: RunState) -> None:
        self.state = state
        if state != self._saved:
            self.outputs.write_text(STATE_FILE, state_text(state))
            self._saved = state  # written, or waiting in ``outputs`` for the folder
            self.saves += 1
