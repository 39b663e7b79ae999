"""The fleet bus over MAVLink: agents on companion computers, the control center aground.

An agent running as its own process (``sweepsearch agent``) uses a :class:`RemoteBus`, which
has the interface :class:`gcs.agent.Agent` uses of :class:`gcs.agent.FleetBus` (``detected``,
``tracks``, ``report``, ``neighbours``), so the agent itself is unchanged. The control center
runs a :class:`BusBridge` on the link its remote agents reach it by: it feeds their reports into
its own :class:`~gcs.agent.FleetBus` (deduplicated there, as in-process reports are) and
broadcasts the registry and every drone's track back.

Protocol: standard DEBUG_VECT messages (``name`` at most 10 characters, ``time_usec``, x, y, z;
all positions in the area's local frame, metres, east and north; times in vehicle seconds
* 1e6). An agent speaks with its drone's system id and component id
``MAV_COMP_ID_ONBOARD_COMPUTER`` (191); the control center with its GCS ids (255/190).

Agent -> control center (the sender's system id names the drone):

- ``SPOT``: a report (seed section 3.2, the best spot of a search arc): x_m, y_m, z = users,
  time_usec = vehicle time of the find. Preceded by ``ENC`` with the same time_usec: x, y =
  the breakpoint where the search started, z = the path's heading there (radians) — the
  encounter the registry's "explained by a spot already detected" test needs.
- ``CAND``: a candidate spot, fields as ``SPOT``.
  Reports and candidates are sent again every :data:`RESEND_PERIOD_S` wall seconds for
  :data:`RESEND_COUNT` times (a lost packet heals); the bridge ignores a repeat it has had.
- ``TRK``: the drone's track: x_m, y_m, z = 1 while launching + 2 while searching, time_usec =
  vehicle time; followed by ``TRV``: x, y = velocity m/s (east, north), same time_usec, and
  while searching by ``TRS``: x, y = the search's encounter, z = its heading (rad).
- ``STATE`` after every step: x_m, y_m = where the drone is, z = 1000 * phase code
  (:data:`PHASES`) + path index, time_usec = the step's vehicle time; then ``BP``: x, y = the
  breakpoint of the search in flight, z = its path index (-1: none); while deploying or
  deployed ``BEST``: x, y = where the drone will hover (its spot, or the best point its
  refinement has found), z = the users it counted there (NaN: none yet); then ``STATS``: x =
  steps, y = steps on a USERS sample, z = steps without one. The control center mirrors them
  in a :class:`RemoteAgentProxy` (phase, progress, the state saved for a resume).

Control center -> every agent (sent on change and every :data:`BROADCAST_PERIOD_S`):

- ``DET{i}/{d}``: detected spot ``i`` (0-based registry index) found by drone ``d`` (1-based):
  x_m, y_m, z = users, time_usec = the find's vehicle time; then ``DETN``: x = the registry's
  size, y = its version. An agent takes the registry once it holds every index below the size.
- ``DSP{d}``: drone ``d``'s deployment spot x_m, y_m (NaN: it has none), for every drone; then
  ``DSPN``: x = the number of drones, y = 1 when the drones refine their spots
  (:mod:`mission.spot_refinement`: an agent builds its cell from every spot, as the control
  center does), 0 when they hover at them; then ``DEPLOY{d}``: drone ``d`` goes to its
  deployment spot x_m, y_m (seed section 3.2, the end of the sweep), flying there at z m above
  home (its layer, :mod:`mission.deployment_flight`; NaN: the mission's altitude). Sent every
  :data:`BROADCAST_PERIOD_S` once decided; an agent deploys once it holds all of them.
- ``HOLD{d}``: drone ``d`` holds at x_m, y_m and climbs to z m above home, keeping clear of
  another drone (:func:`mission.separation.separation_orders`); z NaN: the hold is over. Sent on
  change and every :data:`BROADCAST_PERIOD_S` for every remote drone.
- ``GROUND{d}``: drone ``d``'s agent was silent for the link-lost time, and the control
  center runs that drone's agent itself now; should the remote agent still be alive, it
  stops commanding the drone. Sent every :data:`BROADCAST_PERIOD_S` from then on.
- ``TRK{d}`` / ``TRV{d}``: drone ``d``'s latest track (from any agent, in-process or remote),
  fields as the agent's ``TRK`` / ``TRV``; forwarded as soon as it changes.

A drone's index in the bus is 0-based (``drone``), its number in names 1-based.

Not over this bus (yet): a new mission for a remote agent (a remote drone that takes over a
failed drone's remainder is grounded first: its agent runs in the control center from then on)
and a control-center restart's resume state.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.agent import DroneTrack, FleetBus, Vec, cancel_and_wait
from gcs.link import GCS_SYSTEM_ID, MavLink
from mission.deployment import Spot
from mission.strategies.observation import SearchInFlight

log = logging.getLogger(__name__)

MAV_COMP_ID_ONBOARD_COMPUTER = 191
RESEND_PERIOD_S = 0.5
RESEND_COUNT = 6
BROADCAST_PERIOD_S = 0.5
TRACK_FORWARD_PERIOD_S = 0.02
Message = Any
OnDeploy = Callable[[Vec, float | None, tuple[Vec | None, ...] | None], None]
"""A remote agent's deployment: its spot, transit altitude, every drone's spot (None: hover)."""
PHASES = ("sweep", "arc", "return", "done", "deploying", "deployed")
"""Phase codes of ``STATE`` (an unknown phase is sent as len(PHASES))."""


def _usec(t_s: float) -> int:
    return max(0, int(round(t_s * 1e6)))


def debug_vect(name: str, t_s: float, x: float, y: float, z: float) -> Message:
    """One DEBUG_VECT (``name`` at most 10 characters)."""
    if len(name) > 10:
        raise ValueError(f"DEBUG_VECT name {name!r} is longer than 10 characters")
    return mavlink.MAVLink_debug_vect_message(name.encode(), _usec(t_s), float(x), float(y),
                                              float(z))


def _name(msg: Message) -> str:
    raw = msg.name
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return raw.rstrip("\x00")


def spot_messages(kind: str, spot: Spot, encounter: tuple[Vec, float] | None) -> list[Message]:
    """``ENC`` (when known) and ``SPOT``/``CAND`` for one report of an agent."""
    out = []
    if encounter is not None:
        (bx, by), heading = encounter
        out.append(debug_vect("ENC", spot.t_s, bx, by, heading))
    out.append(debug_vect(kind, spot.t_s, spot.position_m[0], spot.position_m[1], spot.users))
    return out


def track_messages(track: DroneTrack, number: int | None = None) -> list[Message]:
    """``TRK``/``TRV`` for one track (``number`` appended when the control center sends)."""
    suffix = "" if number is None else str(number)
    flags = (1.0 if track.launching else 0.0) + (2.0 if track.searching is not None else 0.0)
    out = [debug_vect(f"TRK{suffix}", track.t_s, track.position_m[0], track.position_m[1], flags),
           debug_vect(f"TRV{suffix}", track.t_s, track.velocity_m_s[0], track.velocity_m_s[1],
                      0.0)]
    if track.searching is not None:
        (ex, ey), heading = track.searching.encounter_m, track.searching.heading_rad
        out.append(debug_vect(f"TRS{suffix}", track.t_s, ex, ey, heading))
    return out


def registry_messages(detected: Sequence[Spot], version: int) -> list[Message]:
    """Every ``DET{i}/{d}`` of the registry, then ``DETN``."""
    out = [debug_vect(f"DET{i}/{s.drone + 1}", s.t_s, s.position_m[0], s.position_m[1], s.users)
           for i, s in enumerate(detected)]
    out.append(debug_vect("DETN", 0.0, len(detected), version, 0.0))
    return out


class _OwnTracks(dict[int, DroneTrack]):
    """The remote bus's tracks: setting the agent's own track sends it to the control center."""

    def __init__(self, on_own: Callable[[DroneTrack], None], drone: int) -> None:
        super().__init__()
        self._on_own = on_own
        self._drone = drone

    def __setitem__(self, key: int, value: DroneTrack) -> None:
        super().__setitem__(key, value)
        if key == self._drone:
            self._on_own(value)


class RemoteBus(FleetBus):
    """The agent side of the bus: what :class:`gcs.agent.Agent` uses of a FleetBus, over MAVLink.

    ``link`` reaches the control center and sends with the drone's system id and component 191
    (see :func:`open_agent_link`). Reports go out as ``SPOT`` (repeated, a lost packet heals);
    ``detected`` is the control center's registry as last broadcast; ``tracks`` are every
    drone's latest track (own one sent on every step).
    """

    def __init__(self, link: MavLink, *, drone: int, dedupe_m: float) -> None:
        super().__init__(dedupe_m=dedupe_m)
        self.link = link
        self.drone = drone
        self.tracks = _OwnTracks(self._send_track, drone)
        self._pending: list[tuple[list[Message], int]] = []  # messages, sends left
        self._det: dict[int, Spot] = {}
        self._tasks: list[asyncio.Task[None]] = []
        self.sent_reports = 0
        self.deploy_to: Vec | None = None
        self.deploy_alt_m: float | None = None
        # every drone's deployment spot when the drones refine theirs, else None
        self.deployment_spots: tuple[Vec | None, ...] | None = None
        self.on_deploy: OnDeploy | None = None
        self._dsp: dict[int, Vec | None] = {}
        self._spots_known = False
        self._delivered: tuple[Any, ...] | None = None
        self.hold_at: tuple[Vec, float] | None = None  # the control center's separation hold
        self.on_hold: Callable[[tuple[Vec, float] | None], None] | None = None
        self.grounded = False  # the control center runs this drone's agent now

    def start(self) -> RemoteBus:
        self.link.add_listener(self._on_message, sysid=GCS_SYSTEM_ID)
        self._tasks.append(asyncio.create_task(self._resend(), name="remote bus resend"))
        return self

    async def close(self) -> None:
        self.link.remove_listener(self._on_message, sysid=GCS_SYSTEM_ID)
        await cancel_and_wait(self._tasks)
        self._tasks.clear()

    def _send(self, msgs: Sequence[Message]) -> None:
        for m in msgs:
            try:
                self.link.send(m)
            except Exception as exc:  # noqa: BLE001 - a link error: the resend tries again
                log.warning("remote bus: cannot send %s (%s)", _name(m), exc)
                return

    def _send_track(self, track: DroneTrack) -> None:
        self._send(track_messages(track))

    def report(self, drone: int, spots: Sequence[Spot], candidates: Sequence[Spot], *,
               encounter: tuple[Vec, float] | None = None) -> None:
        """Send reports (and candidates) to the control center; they come back as ``DET``."""
        for spot in spots:
            self.reports.append(spot)
            self._queue(spot_messages("SPOT", spot, encounter))
        for spot in candidates:
            self.candidates.append(spot)
            self._queue(spot_messages("CAND", spot, None))

    def send_state(self, agent: Any) -> None:
        """``STATE``, ``BP`` and ``STATS`` of one agent step (an :class:`gcs.agent.Agent`)."""
        if agent.position_m is None or agent.last_t_s is None:
            return
        t = agent.last_t_s
        phase = agent.phase
        code = PHASES.index(phase) if phase in PHASES else len(PHASES)
        bp = getattr(agent.strategy, "breakpoint", None)
        x, y = agent.position_m
        msgs = [debug_vect("STATE", t, x, y, 1000 * code + agent.path_index)]
        if bp is not None and phase in ("arc", "return"):
            msgs.append(debug_vect("BP", t, bp[0][0], bp[0][1], bp[1]))
        else:
            msgs.append(debug_vect("BP", t, 0.0, 0.0, -1))
        best = getattr(agent.strategy, "deployed_spot_m", None)
        if best is not None and phase in ("deploying", "deployed"):
            users = getattr(agent.strategy, "deployed_users", None)
            msgs.append(debug_vect("BEST", t, best[0], best[1],
                                   math.nan if users is None else users))
        msgs.append(debug_vect("STATS", t, agent.steps, agent.samples, agent.missing))
        self._send(msgs)

    def _queue(self, msgs: list[Message]) -> None:
        self._send(msgs)
        self.sent_reports += 1
        self._pending.append((msgs, RESEND_COUNT - 1))

    async def _resend(self) -> None:
        while True:
            await asyncio.sleep(RESEND_PERIOD_S)
            left = []
            for msgs, n in self._pending:
                self._send(msgs)
                if n > 1:
                    left.append((msgs, n - 1))
            self._pending = left

    def _on_message(self, msg: Message) -> None:
        if msg.get_type() != "DEBUG_VECT":
            return
        name = _name(msg)
        t_s = msg.time_usec / 1e6
        if name.startswith("DET") and name != "DETN" and "/" in name:
            idx, _, number = name[3:].partition("/")
            try:
                i, d = int(idx), int(number) - 1
            except ValueError:
                return
            self._det[i] = Spot(position_m=(float(msg.x), float(msg.y)),
                                users=int(round(msg.z)), drone=d, t_s=t_s)
        elif name == "DETN":
            n = int(round(msg.x))
            if all(i in self._det for i in range(n)):
                new = tuple(self._det[i] for i in range(n))
                if new != self.detected:
                    self.detected = new
                    self.version += 1
                    if self.on_change is not None:
                        self.on_change()
            self._det = {i: s for i, s in self._det.items() if i < n}
        elif name.startswith(("TRK", "TRV", "TRS")) and len(name) > 3:
            try:
                d = int(name[3:]) - 1
            except ValueError:
                return
            if d == self.drone:
                return
            _apply_track(self.tracks, d, name[:3], msg)
        elif name == f"GROUND{self.drone + 1}":
            if not self.grounded:
                log.warning("drone %d: the control center runs this drone's agent now",
                            self.drone + 1)
            self.grounded = True
        elif name == f"HOLD{self.drone + 1}":
            hold = ((float(msg.x), float(msg.y)), float(msg.z)) if math.isfinite(msg.z) else None
            if hold != self.hold_at:
                self.hold_at = hold
                if self.on_hold is not None:
                    self.on_hold(hold)
        elif name.startswith("DSP") and name != "DSPN":
            try:
                d = int(name[3:]) - 1
            except ValueError:
                return
            finite = math.isfinite(msg.x) and math.isfinite(msg.y)
            self._dsp[d] = (float(msg.x), float(msg.y)) if finite else None
        elif name == "DSPN":
            n = int(round(msg.x))
            if all(d in self._dsp for d in range(n)):
                self.deployment_spots = tuple(self._dsp[d] for d in range(n)) if (
                    msg.y >= 0.5) else None
                self._spots_known = True
                self._deploy()
        elif name == f"DEPLOY{self.drone + 1}":
            self.deploy_to = (float(msg.x), float(msg.y))
            self.deploy_alt_m = float(msg.z) if math.isfinite(msg.z) else None
            self._deploy()

    def _deploy(self) -> None:
        """Hand the deployment to the agent once its spot and every drone's are in, and again
        only if they change."""
        if self.deploy_to is None or not self._spots_known:
            return
        order = (self.deploy_to, self.deploy_alt_m, self.deployment_spots)
        if order == self._delivered:
            return
        self._delivered = order
        log.info("deploying to (%.0f, %.0f) m%s", self.deploy_to[0], self.deploy_to[1],
                 ", refining it" if self.deployment_spots is not None else "")
        if self.on_deploy is not None:
            self.on_deploy(*order)


def _apply_track(tracks: dict[int, DroneTrack], d: int, kind: str, msg: Message) -> None:
    t_s = msg.time_usec / 1e6
    old = tracks.get(d)
    if kind == "TRK":
        same = old if old is not None and old.t_s == t_s else None
        flags = int(round(msg.z)) if math.isfinite(msg.z) else 0
        dict.__setitem__(tracks, d, DroneTrack(
            position_m=(float(msg.x), float(msg.y)),
            velocity_m_s=same.velocity_m_s if same is not None else (0.0, 0.0), t_s=t_s,
            launching=bool(flags & 1), received_s=time.monotonic(),
            searching=same.searching if same is not None and flags & 2 else None))
    elif old is not None and old.t_s == t_s and kind == "TRV":
        dict.__setitem__(tracks, d, replace(old, velocity_m_s=(float(msg.x), float(msg.y))))
    elif old is not None and old.t_s == t_s and kind == "TRS":
        dict.__setitem__(tracks, d, replace(old, searching=SearchInFlight(
            drone=d, encounter_m=(float(msg.x), float(msg.y)), heading_rad=float(msg.z))))


class _ProxyStrategy:
    """What the control center asks of a remote agent's strategy: phase, breakpoint, deploy."""

    def __init__(self) -> None:
        self.phase = "sweep"
        self.breakpoint: tuple[Vec, int] | None = None
        self.deploy_to: Vec | None = None
        self.deploy_alt_m: float | None = None
        self.deployed_spot_m: Vec | None = None  # the agent's BEST
        self.deployed_users: int | None = None
        self.on_deploy: Callable[[], None] | None = None
        self.hold_at: tuple[Vec, float] | None = None
        self.on_hold: Callable[[], None] | None = None

    def hold(self, position_m: Vec, alt_m: float) -> None:
        self.hold_at = ((float(position_m[0]), float(position_m[1])), float(alt_m))
        if self.on_hold is not None:
            self.on_hold()

    def release(self) -> None:
        self.hold_at = None
        if self.on_hold is not None:
            self.on_hold()

    def deploy(self, position_m: Vec, transit_alt_m: float | None = None,
               refinement: object = None) -> None:
        """Sent as ``DEPLOY{d}``; the remote agent builds its refinement itself from every
        drone's spot (:meth:`BusBridge.set_deployment`), so ``refinement`` is not sent."""
        self.deploy_to = (float(position_m[0]), float(position_m[1]))
        self.deploy_alt_m = transit_alt_m
        if self.on_deploy is not None:
            self.on_deploy()


class _NoExecutor:
    failures = 0


class RemoteAgentProxy:
    """The control center's stand-in for an agent running on the drone's companion computer.

    It has what the control center reads of an in-process :class:`gcs.agent.Agent` (phase,
    ``path_index``, ``position_m``, ``last_t_s``, ``strategy.deploy``, the step statistics),
    mirrored from the agent's ``STATE``/``BP``/``STATS`` by a :class:`BusBridge`.
    """

    remote = True

    def __init__(self, *, drone: int, items: Sequence[Any], path_m: Sequence[Vec]) -> None:
        self.drone = drone
        self.items = list(items)
        self.path_m = tuple(path_m)
        self.strategy = _ProxyStrategy()
        self.executor = _NoExecutor()
        self.path_index = 0
        self.position_m: Vec | None = None
        self.last_t_s: float | None = None
        self.launch_m: Vec | None = None
        self.steps = self.samples = self.missing = 0
        self.lag_ms_sum = self.lag_ms_max = 0
        self.on_step: Callable[[Any, Any], None] | None = None
        self._stop = asyncio.Event()
        self._bp: tuple[int, tuple[Vec, int] | None] | None = None

    @property
    def phase(self) -> str:
        return self.strategy.phase

    def stop(self) -> None:
        self._stop.set()

    async def run(self) -> None:
        await self._stop.wait()

    async def replace_mission(self, *args: Any, **kwargs: Any) -> None:
        from mission.errors import CommandRejected

        raise CommandRejected("takeover", "the drone's agent runs on its companion computer",
                              "hand the remainder to a drone whose agent runs in-process")

    def update(self, name: str, msg: Message) -> None:
        t_s = msg.time_usec / 1e6
        if name == "STATE":
            code, index = divmod(int(round(msg.z)), 1000)
            self.strategy.phase = PHASES[code] if code < len(PHASES) else "unknown"
            self.path_index = index
            self.position_m = (float(msg.x), float(msg.y))
            self.last_t_s = t_s
        elif name == "BP":
            self.strategy.breakpoint = None if msg.z < 0 else (
                (float(msg.x), float(msg.y)), int(round(msg.z)))
        elif name == "BEST":
            self.strategy.deployed_spot_m = (float(msg.x), float(msg.y))
            self.strategy.deployed_users = int(round(msg.z)) if math.isfinite(msg.z) else None
        elif name == "STATS":
            self.steps, self.samples, self.missing = (int(msg.x), int(msg.y), int(msg.z))
            if self.on_step is not None:
                self.on_step(self, None)


class BusBridge:
    """The control center's side: remote agents' reports into ``bus``, the registry and tracks out.

    ``link`` is where the remote agents reach the control center; ``drones`` maps a remote
    drone's system id to its 0-based index. A remote drone's track is put into ``bus.tracks``
    (so in-process agents avoid it too) and every track is forwarded to every agent.
    """

    def __init__(self, link: MavLink, bus: FleetBus, drones: Mapping[int, int]) -> None:
        self.link = link
        self.bus = bus
        self.drones = dict(drones)
        self._seen: set[tuple[int, str, int, float, float]] = set()
        self._encounters: dict[int, tuple[int, tuple[Vec, float]]] = {}
        self._sent_version = -1
        self._sent_tracks: dict[int, tuple[float, SearchInFlight | None]] = {}
        self._tasks: list[asyncio.Task[None]] = []
        self.reports_received = 0
        self.last_heard_s: dict[int, float] = {}  # drone -> monotonic time of its last message
        self.proxies: dict[int, RemoteAgentProxy] = {}  # drone -> its stand-in
        self.grounded: set[int] = set()  # drones whose agent the control center took over
        self.deployment_spots: tuple[Vec | None, ...] = ()
        self.refine_deployment = False

    def start(self) -> BusBridge:
        self.link.add_listener(self._on_message)
        self._tasks.append(asyncio.create_task(self._broadcast(), name="bus bridge"))
        return self

    async def close(self) -> None:
        self.link.remove_listener(self._on_message)
        await cancel_and_wait(self._tasks)
        self._tasks.clear()

    def _on_message(self, msg: Message) -> None:
        if msg.get_srcComponent() != MAV_COMP_ID_ONBOARD_COMPUTER:
            return
        k = self.drones.get(msg.get_srcSystem())
        if k is None:
            return
        self.last_heard_s[k] = time.monotonic()  # its heartbeats too: the agent is alive
        if msg.get_type() != "DEBUG_VECT" or k in self.grounded:
            return
        name = _name(msg)
        if name == "ENC":
            self._encounters[k] = (msg.time_usec, ((float(msg.x), float(msg.y)), float(msg.z)))
        elif name in ("SPOT", "CAND"):
            key = (k, name, int(msg.time_usec), round(float(msg.x), 2), round(float(msg.y), 2))
            if key in self._seen:
                return
            self._seen.add(key)
            self.reports_received += 1
            spot = Spot(position_m=(float(msg.x), float(msg.y)), users=int(round(msg.z)),
                        drone=k, t_s=msg.time_usec / 1e6)
            if name == "SPOT":
                enc = self._encounters.get(k)
                encounter = enc[1] if enc is not None and enc[0] == msg.time_usec else None
                self.bus.report(k, [spot], [], encounter=encounter)
            else:
                self.bus.report(k, [], [spot])
            self.send_registry()
        elif name in ("TRK", "TRV", "TRS"):
            _apply_track(self.bus.tracks, k, name, msg)
        elif name in ("STATE", "BP", "BEST", "STATS") and k in self.proxies:
            self.proxies[k].update(name, msg)

    def send_registry(self) -> None:
        for m in registry_messages(self.bus.detected, self.bus.version):
            self.link.send(m)
        self._sent_version = self.bus.version

    def add_proxy(self, proxy: RemoteAgentProxy) -> None:
        """Mirror ``proxy``'s remote agent; its deployment is sent at once when decided."""
        self.proxies[proxy.drone] = proxy
        proxy.strategy.on_deploy = self._send_deployments
        proxy.strategy.on_hold = self._send_holds

    def ground(self, k: int) -> None:
        """Drone ``k``'s agent is run by the control center now: its remote one stands down."""
        self.grounded.add(k)
        self.proxies.pop(k, None)
        self._send_grounded()

    def _send_grounded(self) -> None:
        for k in sorted(self.grounded):
            self.link.send(debug_vect(f"GROUND{k + 1}", 0.0, 0.0, 0.0, 0.0))

    def set_deployment(self, spots_m: Sequence[Vec | None], *, refine: bool) -> None:
        """Every drone's deployment spot (None: none), and whether the drones refine theirs:
        sent with each remote drone's ``DEPLOY``."""
        self.deployment_spots = tuple(spots_m)
        self.refine_deployment = refine

    def _send_deployments(self) -> None:
        if not any(p.strategy.deploy_to is not None for p in self.proxies.values()):
            return
        for j, spot in enumerate(self.deployment_spots):
            x, y = spot if spot is not None else (math.nan, math.nan)
            self.link.send(debug_vect(f"DSP{j + 1}", 0.0, x, y, 0.0))
        self.link.send(debug_vect("DSPN", 0.0, len(self.deployment_spots),
                                  1.0 if self.refine_deployment else 0.0, 0.0))
        for k, proxy in self.proxies.items():
            target, alt = proxy.strategy.deploy_to, proxy.strategy.deploy_alt_m
            if target is not None:
                self.link.send(debug_vect(f"DEPLOY{k + 1}", 0.0, target[0], target[1],
                                          math.nan if alt is None else alt))

    def _send_holds(self) -> None:
        for k, proxy in self.proxies.items():
            hold = proxy.strategy.hold_at
            (x, y), z = hold if hold is not None else ((0.0, 0.0), math.nan)
            self.link.send(debug_vect(f"HOLD{k + 1}", 0.0, x, y, z))

    def _forward_tracks(self) -> None:
        for k, tr in list(self.bus.tracks.items()):
            if self._sent_tracks.get(k) == (tr.t_s, tr.searching):
                continue
            self._sent_tracks[k] = (tr.t_s, tr.searching)
            for m in track_messages(tr, k + 1):
                self.link.send(m)

    async def _broadcast(self) -> None:
        loop = asyncio.get_running_loop()
        next_registry = 0.0
        while True:
            with contextlib.suppress(Exception):
                self._forward_tracks()
                now = loop.time()
                if self.bus.version != self._sent_version or now >= next_registry:
                    self.send_registry()
                    self._send_deployments()
                    self._send_holds()
                    self._send_grounded()
                    next_registry = now + BROADCAST_PERIOD_S
            await asyncio.sleep(TRACK_FORWARD_PERIOD_S)
