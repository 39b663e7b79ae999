"""An async handle on one vehicle (one system id on a :class:`gcs.link.MavLink`).

It keeps a telemetry cache from what the vehicle sends (position, velocity, heading, armed,
mode, mission current, last heartbeat on the monotonic clock, battery, the latest
NAMED_VALUE_INT ``USERS`` with its ``time_boot_ms``) and runs the protocol state machines of
:mod:`gcs.mission_client` and :mod:`gcs.commands_client` against it, with the flavour's
encodings from :mod:`gcs.autopilot`. Every timeout is on the event loop's monotonic clock.

Mission sequence numbers seen by callers never include ArduPilot's home item.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import AsyncIterator, Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.autopilot import (
    ARM_RETRY_RESULTS,
    MAV_MODE_FLAG_SAFETY_ARMED,
    Autopilot,
    Flavour,
    arm_backoff_s,
    flavour_from_heartbeat,
)
from gcs.commands_client import (
    CommandRefused,
    CommandSpec,
    CommandTimeout,
    CommandTransaction,
    command_name,
)
from gcs.link import MAV_AUTOPILOT_INVALID, MavLink, open_link
from gcs.mission_client import (
    MissionClear,
    MissionDownload,
    MissionSetCurrent,
    MissionUpload,
    UploadStatus,
    decode_mission,
    encode_mission,
    mission_result_name,
    same_mission,
)
from gcs.tlog import TlogWriter
from gcs.vehicle_clock import VehicleClock
from mission.config import MavlinkConfig
from mission.errors import CommandRejected, LinkError, UploadRejected, UploadTimeout
from mission.mission_items import MissionItem

log = logging.getLogger(__name__)

Message = Any
AUTOPILOT_COMPONENT_ID = 1
USERS_NAME = "USERS"
MAV_SEVERITY_INFO = 6
DEFAULT_STREAM_RATE_HZ = 4.0
UNANSWERED_ATTEMPTS = 3
"""Times a command or mission transfer the vehicle never answered is run, all its protocol
retries each, while the vehicle's heartbeat goes on: at 20 % loss each way six sends all fail
0.2 % of the time, which a whole mission's hundred transactions would otherwise meet. A
vehicle whose heartbeat stopped fails at once."""


@dataclass(frozen=True, kw_only=True)
class Position:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_rel_m: float
    time_boot_ms: int


@dataclass(frozen=True, kw_only=True)
class Velocity:
    north_m_s: float
    east_m_s: float
    down_m_s: float


@dataclass(frozen=True, kw_only=True)
class Battery:
    remaining_pct: float | None  # None when the vehicle does not know
    voltage_v: float | None
    charge_state: int | None = None  # BATTERY_STATUS MAV_BATTERY_CHARGE_STATE, when sent


@dataclass(frozen=True, kw_only=True)
class UsersSample:
    """One user-count report: the count, the vehicle clock it was taken at, when it arrived."""

    users: int
    time_boot_ms: int
    received_s: float  # monotonic


STREAMS_REQUEST_MIN_WALL_S = 0.5
"""The shortest wall time between two rounds of stream requests."""
STREAMS_MIN_WALL_S = 20.0
"""The shortest wall time :meth:`Vehicle.request_streams` waits for the first position."""
STREAM_OFF_RESEND_S = 2.0
"""Vehicle seconds between two switch-offs of one unread stream that still arrives (the first
was lost on a lossy link, or the autopilot rebooted)..."""
STREAM_OFF_RESEND_WALL_S = 2.0
"""... and wall seconds: a sped-up autopilot that ignores them must not be flooded."""


@dataclass(frozen=True, kw_only=True)
class Telemetry:
    position: Position | None = None
    velocity: Velocity | None = None
    heading_deg: float | None = None
    armed: bool = False
    mode: str | None = None
    custom_mode: int | None = None
    mission_current: int | None = None  # caller's numbering (ArduPilot home excluded)
    mission_total: int | None = None
    last_heartbeat_s: float | None = None  # monotonic
    battery: Battery | None = None
    users: UsersSample | None = None
    time_boot_ms: int | None = None  # the vehicle clock, latest seen
    status_text: str | None = None


class Vehicle:
    """One autopilot; create with :func:`connect_vehicle` or on a shared :class:`MavLink`.

    Timeouts and retries come from ``config`` and run on ``clock`` (the event loop's monotonic
    clock by default). Against a simulator running ``clock_rate`` times faster than real time,
    pass its vehicle clock and rate: every protocol timeout then runs in vehicle seconds,
    as the autopilot's own timers do.
    """

    def __init__(self, link: MavLink, sysid: int, *, config: MavlinkConfig | None = None,
                 compid: int = AUTOPILOT_COMPONENT_ID, flavour: Flavour | None = None,
                 clock: Callable[[], float] | None = None, clock_rate: float = 1.0,
                 name: str | None = None) -> None:
        self.link = link
        self.sysid = sysid
        self.compid = compid
        self.config = config or MavlinkConfig()
        self.autopilot: Autopilot | None = Autopilot(flavour) if flavour else None
        self.name = name or f"vehicle {sysid}"
        self._measured: VehicleClock | None = None
        if clock is None and clock_rate != 1.0:
            # a sped-up simulator: its clock is measured from its own time_boot_ms
            self._measured = VehicleClock(clock_rate, asyncio.get_running_loop().time)
            clock = self._measured
        self._clock = clock or asyncio.get_running_loop().time
        # seconds of ``clock`` per wall second: a sped-up simulator's vehicle clock runs faster
        self._clock_rate = clock_rate
        self.telemetry = Telemetry()
        self.home_deg: tuple[float, float, float] | None = None
        self._taps: list[Callable[[Message], None]] = []
        self._heartbeat = asyncio.Event()
        self._mission_lock = asyncio.Lock()
        self._command_lock = asyncio.Lock()
        self._streams_off: frozenset[int] = frozenset()  # switched off by request_streams
        self._stream_off_sent: dict[int, float] = {}
        # the payload's count, routed by the autopilot, or re-sent by the autopilot itself
        self._users_compids = frozenset({self.config.users_component, compid})
        self.users_rejected = 0  # USERS from any other component of this system
        link.add_listener(self._on_message, sysid=sysid)

    # ---------------------------------------------------------------- telemetry
    def now_s(self) -> float:
        return self._clock()

    def _wall_s(self, clock_s: float) -> float:
        return max(clock_s, 0.0) / self.clock_rate

    @property
    def nominal_clock_rate(self) -> float:
        """Vehicle seconds per wall second asked of the simulator (1 for a real vehicle)."""
        return self._clock_rate

    @property
    def clock_rate(self) -> float:
        """Vehicle seconds per wall second (measured against a sped-up simulator)."""
        return self._measured.rate if self._measured is not None else self._clock_rate

    async def sleep(self, clock_s: float) -> None:
        """Sleep ``clock_s`` seconds of this vehicle's clock."""
        await asyncio.sleep(self._wall_s(clock_s))

    @property
    def flavour(self) -> Flavour | None:
        return self.autopilot.flavour if self.autopilot else None

    @property
    def home_amsl_m(self) -> float | None:
        """The home's AMSL altitude: from the position telemetry (AMSL minus the altitude above
        home), else HOME_POSITION; None before either arrived."""
        pos = self.telemetry.position
        if pos is not None:
            return pos.alt_amsl_m - pos.alt_rel_m
        return self.home_deg[2] if self.home_deg is not None else None

    @property
    def is_lost(self) -> bool:
        """No autopilot heartbeat for ``link_lost_after_s`` (or none ever)."""
        last = self.telemetry.last_heartbeat_s
        return last is None or self.now_s() - last > self.config.link_lost_after_s

    def _offset(self) -> int:
        return self.autopilot.mission_seq_offset() if self.autopilot else 0

    def _on_message(self, msg: Message) -> None:
        kind = msg.get_type()
        t = self.telemetry
        from_autopilot = msg.get_srcComponent() == self.compid
        boot = getattr(msg, "time_boot_ms", None)
        if boot is not None and from_autopilot:
            t = replace(t, time_boot_ms=int(boot))
            if self._measured is not None:
                self._measured.observe(int(boot))
        if kind == "HEARTBEAT":
            if msg.autopilot != MAV_AUTOPILOT_INVALID and from_autopilot:
                if self.autopilot is None:
                    self.autopilot = Autopilot(flavour_from_heartbeat(msg))
                t = replace(t, armed=bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
                            custom_mode=msg.custom_mode,
                            mode=self.autopilot.mode_name(msg.custom_mode),
                            last_heartbeat_s=self.now_s())
                self._heartbeat.set()
        elif kind == "GLOBAL_POSITION_INT" and from_autopilot:
            hdg = None if msg.hdg == 65535 else msg.hdg / 100.0
            t = replace(t, position=Position(lat_deg=msg.lat / 1e7, lon_deg=msg.lon / 1e7,
                                             alt_amsl_m=msg.alt / 1000.0,
                                             alt_rel_m=msg.relative_alt / 1000.0,
                                             time_boot_ms=int(msg.time_boot_ms)),
                        velocity=Velocity(north_m_s=msg.vx / 100.0, east_m_s=msg.vy / 100.0,
                                          down_m_s=msg.vz / 100.0),
                        heading_deg=hdg if hdg is not None else t.heading_deg)
        elif kind == "MISSION_CURRENT" and from_autopilot:
            seq = msg.seq - self._offset()
            total = getattr(msg, "total", 0)
            t = replace(t, mission_current=seq if seq >= 0 else None,
                        mission_total=(total - self._offset()) if total else t.mission_total)
        elif kind == "SYS_STATUS" and from_autopilot:
            t = replace(t, battery=Battery(
                remaining_pct=None if msg.battery_remaining < 0 else float(msg.battery_remaining),
                voltage_v=None if msg.voltage_battery == 65535 else msg.voltage_battery / 1000.0,
                charge_state=t.battery.charge_state if t.battery else None))
        elif kind == "BATTERY_STATUS" and from_autopilot and msg.battery_remaining >= 0:
            old = t.battery.voltage_v if t.battery else None
            t = replace(t, battery=Battery(remaining_pct=float(msg.battery_remaining),
                                           voltage_v=old,
                                           charge_state=getattr(msg, "charge_state", None)))
        elif kind == "HOME_POSITION" and from_autopilot:
            self.home_deg = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)
        elif kind == "NAMED_VALUE_INT" and msg.name == USERS_NAME:
            if msg.get_srcComponent() not in self._users_compids:
                self.users_rejected += 1
                return
            t = replace(t, users=UsersSample(users=int(msg.value),
                                             time_boot_ms=int(msg.time_boot_ms),
                                             received_s=self.now_s()))
        elif kind == "STATUSTEXT":
            t = replace(t, status_text=msg.text)
            log.info("%s says: %s", self.name, msg.text)
        elif from_autopilot and msg.get_msgId() in self._streams_off:
            self._stream_still_on(msg.get_msgId())
        self.telemetry = t
        for tap in list(self._taps):
            tap(msg)

    async def messages(self, *types: str) -> AsyncIterator[Message]:
        """Every further message of these types from this vehicle (all types if none given).

        Use it as ``async with contextlib.aclosing(v.messages("HEARTBEAT")) as stream`` when
        leaving the loop early, so the subscription ends at once.
        """
        queue: asyncio.Queue[Message] = asyncio.Queue()
        wanted = frozenset(types)

        def tap(msg: Message) -> None:
            if not wanted or msg.get_type() in wanted:
                queue.put_nowait(msg)

        self._taps.append(tap)
        try:
            while True:
                yield await queue.get()
        finally:
            self._taps.remove(tap)

    async def wait_until(self, predicate: Callable[[Telemetry], bool], *, timeout_s: float,
                         what: str) -> Telemetry:
        """Wait until the telemetry satisfies ``predicate``; :class:`LinkError` on timeout.

        ``timeout_s`` is on this vehicle's clock.
        """
        deadline = self.now_s() + timeout_s
        changed = asyncio.Event()

        def tap(msg: Message) -> None:
            changed.set()

        self._taps.append(tap)
        try:
            while not predicate(self.telemetry):
                left = deadline - self.now_s()
                if left <= 0:
                    raise LinkError(self.name, f"{what} not seen within {timeout_s:g} s",
                                    "check the vehicle and the link")
                changed.clear()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(changed.wait(), self._wall_s(left))
        finally:
            self._taps.remove(tap)
        return self.telemetry

    async def wait_heartbeat(self, *, timeout_s: float | None = None) -> Telemetry:
        """The first autopilot heartbeat (it fixes the flavour); :class:`LinkError` if none."""
        timeout = self.config.link_lost_after_s if timeout_s is None else timeout_s
        try:
            await asyncio.wait_for(self._heartbeat.wait(), self._wall_s(timeout))
        except TimeoutError:
            raise LinkError(self.name, f"no heartbeat on {self.link.name} within {timeout:g} s",
                            "check the connection string, the system id and that the "
                            "autopilot runs") from None
        return self.telemetry

    def _stream_still_on(self, message_id: int) -> None:
        """An unread stream switched off still arrives: switch it off again (rate-limited)."""
        now = self.now_s()
        wait_s = max(STREAM_OFF_RESEND_S, STREAM_OFF_RESEND_WALL_S * self.clock_rate)
        if now - self._stream_off_sent.get(message_id, -math.inf) < wait_s:
            return
        self._stream_off_sent[message_id] = now
        assert self.autopilot is not None
        self.send(self.autopilot.stream_off_command(message_id).to_message(
            self.sysid, self.compid, 0))

    def _need_autopilot(self) -> Autopilot:
        if self.autopilot is None:
            raise LinkError(self.name, "flavour unknown: no heartbeat yet",
                            "await wait_heartbeat() first")
        return self.autopilot

    # ---------------------------------------------------------------- transactions
    def send(self, msg: Message) -> None:
        self.link.send(msg)

    async def _run(self, tx: Any) -> Any:
        """Drive a state machine from this vehicle's messages and the monotonic clock."""
        queue: asyncio.Queue[Message] = asyncio.Queue()

        def tap(msg: Message) -> None:
            if msg.get_type() in tx.accepts and msg.get_srcComponent() == self.compid:
                queue.put_nowait(msg)

        self._taps.append(tap)
        try:
            for out in tx.start(self.now_s()):
                self.send(out)
            while not tx.done:
                now = self.now_s()
                if now >= tx.deadline_s:
                    for out in tx.on_tick(now):
                        self.send(out)
                    continue
                try:
                    msg = await asyncio.wait_for(queue.get(), self._wall_s(tx.deadline_s - now))
                except TimeoutError:
                    continue
                for out in tx.on_message(msg, self.now_s()):
                    self.send(out)
        finally:
            self._taps.remove(tap)
        return tx.result()

    def _targets(self) -> dict[str, Any]:
        return {"target_system": self.sysid, "target_component": self.compid}

    async def command(self, spec: CommandSpec, *, retries: int | None = None) -> Message:
        """Send a command until it is acknowledged; the accepting COMMAND_ACK."""
        config = self.config if retries is None else replace(self.config,
                                                             command_retries=retries)
        async with self._command_lock:
            for attempt in range(1, UNANSWERED_ATTEMPTS + 1):
                tx = CommandTransaction(spec, config=config, **self._targets())
                try:
                    return await self._run(tx)
                except CommandTimeout:
                    if (retries is not None or tx.answered or self.is_lost
                            or attempt == UNANSWERED_ATTEMPTS):
                        raise
                    log.info("%s: %s never answered; sending it again", self.name,
                             command_name(spec.command))
            raise AssertionError("unreachable")

    async def upload_mission(self, items: Sequence[MissionItem], *, confirm: bool = True,
                             start_seq: int | None = None) -> UploadStatus:
        """Upload, then confirm by download.

        ``start_seq`` (the caller's numbering) is made the current item as soon as the upload
        is acknowledged, before the confirming download: ArduCopter in AUTO goes on with the
        new list's item at its old index ("Auto mission changed, restarted command"), and a
        download over a lossy link takes many seconds. A lost final ACK is not a failure when
        the download shows the mission arrived; :class:`UploadRejected` /
        :class:`UploadTimeout` otherwise.
        """
        ap = self._need_autopilot()
        wire = encode_mission(items, home_at_zero=ap.home_at_zero, home_deg=self.home_deg)
        async with self._mission_lock:
            status, refused = await self._upload_locked(wire)
            if start_seq is not None and status is UploadStatus.ACCEPTED:
                await self._set_current_locked(start_seq)
            if not confirm and status is UploadStatus.ACCEPTED:
                return status
            got = await self._download_locked()
            if start_seq is not None and status is UploadStatus.ACK_LOST and same_mission(
                    items, got):
                await self._set_current_locked(start_seq)
        if not same_mission(items, got):
            if status is UploadStatus.ACK_LOST and refused is not None:
                raise UploadRejected("mission upload", f"{self.name} answered "
                                     f"{mission_result_name(refused)} and holds {len(got)} "
                                     "other items", "fix the mission for this autopilot and "
                                     "upload again")
            if status is UploadStatus.ACK_LOST:
                raise UploadTimeout("mission upload", f"{self.name} never acknowledged the "
                                    f"upload and holds {len(got)} other items",
                                    "check the link and upload again")
            raise UploadRejected("mission upload", f"{self.name} acknowledged, but a download "
                                 f"gives {len(got)} different items of {len(items)}",
                                 "the autopilot altered the mission; check its limits")
        if status is UploadStatus.ACK_LOST:
            log.warning("%s: final MISSION_ACK lost; the download confirms the upload",
                        self.name)
        return status

    async def _upload_locked(self, wire: Sequence[Any]) -> tuple[UploadStatus, int | None]:
        """Upload; a transfer that timed out is tried again (see :meth:`_give_up`). Returns
        the status and :attr:`MissionUpload.last_item_answer`."""
        unanswered = 0
        for attempt in range(self.config.mission_retries + 1):
            tx = MissionUpload(wire, config=self.config, **self._targets())
            try:
                status: UploadStatus = await self._run(tx)
                return status, tx.last_item_answer
            except UploadTimeout:
                unanswered += not tx.progressed
                if attempt == self.config.mission_retries or self._give_up(tx, unanswered):
                    raise
                log.info("%s: upload stalled; starting it again", self.name)
        raise AssertionError("unreachable")

    async def _download_locked(self) -> list[MissionItem]:
        ap = self._need_autopilot()
        previous: MissionDownload | None = None
        unanswered = 0
        for attempt in range(self.config.mission_retries + 1):
            tx = MissionDownload(config=self.config, resume=previous, **self._targets())
            try:
                wire = await self._run(tx)
                break
            except UploadTimeout:
                unanswered += not tx.progressed
                if attempt == self.config.mission_retries or self._give_up(tx, unanswered):
                    raise
                log.info("%s: download stalled at item %d; resuming", self.name,
                         len(tx.items))
                previous = tx if ap.download_resumes else None
        if ap.home_at_zero and wire and (wire[0].x or wire[0].y) and self.home_deg is None:
            self.home_deg = (wire[0].x / 1e7, wire[0].y / 1e7, wire[0].z)
        return decode_mission(wire, home_at_zero=ap.home_at_zero)

    def _give_up(self, tx: MissionUpload | MissionDownload, unanswered: int) -> bool:
        """After a timed-out transfer: a vehicle that took part is tried again (up to the
        retries); one that never answered only while its heartbeat goes on."""
        return not tx.progressed and (self.is_lost or unanswered >= UNANSWERED_ATTEMPTS)

    async def download_mission(self) -> list[MissionItem]:
        async with self._mission_lock:
            return await self._download_locked()

    async def clear_mission(self) -> None:
        async with self._mission_lock:
            await self._run(MissionClear(config=self.config, **self._targets()))

    async def set_current(self, seq: int) -> None:
        """Make mission item ``seq`` (caller's numbering) the current one."""
        self._need_autopilot()
        async with self._mission_lock:
            await self._set_current_locked(seq)

    async def _set_current_locked(self, seq: int) -> None:
        await self._run(MissionSetCurrent(seq + self._offset(), config=self.config,
                                          **self._targets()))

    async def request_streams(self, *, rate_hz: float = DEFAULT_STREAM_RATE_HZ,
                              timeout_s: float | None = None) -> None:
        """Ask for telemetry until GLOBAL_POSITION_INT arrives; :class:`LinkError` if never."""
        ap = self._need_autopilot()
        timeout = self.config.link_lost_after_s if timeout_s is None else timeout_s
        # a booting autopilot answers only once it is up, in wall time (ArduPilot SITL: ~5 s
        # after its first heartbeat when several instances share the CPU)
        timeout = max(timeout, STREAMS_MIN_WALL_S * self.clock_rate)
        deadline = self.now_s() + timeout
        # PX4: also off with the high-rate streams nobody reads (they swamp a sped-up fleet)
        specs = ap.message_interval_commands(rate_hz) + ap.unused_stream_commands()
        # one switch-off is lost now and then on a lossy link: any that still arrives later is
        # switched off again (see _stream_still_on)
        self._streams_off = ap.unused_stream_ids
        now = self.now_s()
        self._stream_off_sent = dict.fromkeys(self._streams_off, now)
        first = self.telemetry.position
        while True:
            for msg in ap.data_stream_requests(rate_hz, **self._targets()):
                self.send(msg)
            for spec in specs:  # not acknowledged by every autopilot: fire and forget
                self.send(spec.to_message(self.sysid, self.compid, 0))
            try:
                # asked again every second, of vehicle time but at most twice a wall second:
                # some forty requests each time would swamp a sped-up autopilot's input
                period_s = max(1.0, STREAMS_REQUEST_MIN_WALL_S * self.clock_rate)
                await self.wait_until(lambda t: t.position is not None and t.position != first,
                                      timeout_s=min(period_s, max(deadline - self.now_s(), 0.01)),
                                      what="GLOBAL_POSITION_INT")
                return
            except LinkError:
                if self.now_s() >= deadline:
                    raise LinkError(self.name, f"no position telemetry within {timeout:g} s "
                                    "of asking for streams",
                                    "check the autopilot's stream settings") from None

    async def set_mode(self, mode: str) -> None:
        """DO_SET_MODE in this flavour's encoding ("AUTO", "GUIDED", "LOITER", "RTL", "LAND")."""
        await self.command(self._need_autopilot().set_mode_command(mode))

    async def arm(self) -> None:
        """Arm, retrying with backoff while the autopilot refuses (EKF not ready, pre-arm)."""
        ap = self._need_autopilot()
        attempts = self.config.arm_attempts
        for attempt in range(attempts):
            try:
                await self.command(ap.arm_command(True))
                break
            except CommandRefused as exc:
                if exc.result not in ARM_RETRY_RESULTS or attempt == attempts - 1:
                    said = self.telemetry.status_text
                    raise CommandRejected(
                        f"arm {self.name}",
                        f"refused {attempt + 1} times (last {exc.problem}"
                        + (f", vehicle said {said!r})" if said else ")"),
                        "fix the pre-arm failure the vehicle reports") from exc
                wait_s = arm_backoff_s(attempt, base_s=self.config.arm_retry_s)
                log.info("%s refused arming (%s); retrying in %.1f s", self.name,
                         exc.problem, wait_s)
                await self.sleep(wait_s)
        await self.wait_until(lambda t: t.armed, timeout_s=self.config.link_lost_after_s,
                              what="armed heartbeat")

    async def disarm(self) -> None:
        await self.command(self._need_autopilot().arm_command(False))

    async def takeoff(self, alt_m: float, *, into_mission: bool = False) -> None:
        """The flavour's take-off sequence up to the take-off command (not the climb)."""
        ap = self._need_autopilot()
        pos = self.telemetry.position
        ground = pos.alt_amsl_m - pos.alt_rel_m if pos is not None else None
        for step in ap.takeoff_steps(alt_m, ground_amsl_m=ground, into_mission=into_mission):
            if step.kind == "mode":
                assert step.mode is not None
                await self.set_mode(step.mode)
            elif step.kind == "arm":
                await self.arm()
            elif step.kind == "mission":
                await self.start_mission()
            else:
                assert step.spec is not None
                await self._takeoff_command(step.spec)

    async def _takeoff_command(self, spec: CommandSpec) -> None:
        """NAV_TAKEOFF; a refusal of a resend while the vehicle climbs means the first worked."""
        try:
            await self.command(spec)
        except CommandRefused as exc:
            if not exc.resent:
                raise
            try:
                await self.wait_until(lambda t: t.position is not None and (
                    t.position.alt_rel_m > 0.5 or (t.velocity is not None
                                                   and t.velocity.down_m_s < -0.2)),
                    timeout_s=2 * self.config.command_timeout_s, what="climb")
            except LinkError:
                raise exc from None
            log.info("%s: take-off ACK was lost; the vehicle is climbing", self.name)

    async def start_mission(self) -> None:
        await self.set_mode("AUTO")

    async def goto(self, lat_deg: float, lon_deg: float, alt_m: float, *,
                   method: str = "auto", setpoint_repeats: int = 3) -> None:
        """Fly to a point (alt above home) and hold there.

        ``method`` "setpoint": GUIDED + SET_POSITION_TARGET_GLOBAL_INT (unacknowledged, so sent
        ``setpoint_repeats`` times 50 ms apart); "reposition": DO_REPOSITION as COMMAND_INT,
        acknowledged and retried; "auto": setpoint on ArduPilot, reposition on PX4.
        """
        ap = self._need_autopilot()
        if method not in ("auto", "setpoint", "reposition"):
            raise ValueError(f"unknown goto method {method!r}")
        if method == "reposition" or (method == "auto" and ap.goto_uses_reposition()):
            await self.command(ap.reposition_command(lat_deg, lon_deg, alt_m,
                                                     home_amsl_m=self.home_amsl_m))
            return
        if self.telemetry.custom_mode is None or not ap.is_mode(self.telemetry.custom_mode,
                                                                "GUIDED"):
            await self.set_mode("GUIDED")
        target = ap.position_target(lat_deg, lon_deg, alt_m,
                                    time_boot_ms=self.telemetry.time_boot_ms or 0,
                                    **self._targets())
        for k in range(max(1, setpoint_repeats)):
            if k:
                await self.sleep(0.05)
            self.send(target)

    def send_named_value(self, name: str, value: int | float, *,
                         time_boot_ms: int = 0) -> None:
        """NAMED_VALUE_INT (int value) or NAMED_VALUE_FLOAT from this link's source ids."""
        encoded = name.encode()[:10]
        if isinstance(value, int):
            self.send(mavlink.MAVLink_named_value_int_message(time_boot_ms, encoded, value))
        else:
            self.send(mavlink.MAVLink_named_value_float_message(time_boot_ms, encoded, value))

    def statustext(self, text: str, *, severity: int = MAV_SEVERITY_INFO) -> None:
        self.send(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))


async def connect_vehicle(connection: str, *, config: MavlinkConfig | None = None,
                          tlog: TlogWriter | None = None, sysid: int | None = None,
                          timeout_s: float | None = None, link: MavLink | None = None,
                          clock: Callable[[], float] | None = None, clock_rate: float = 1.0,
                          signing_key: bytes | None = None) -> Vehicle:
    """Open ``connection`` (or use ``link``) and return the vehicle once its heartbeat is in.

    With ``sysid`` None, the first autopilot heard on the link. :class:`LinkError` for an
    unreachable connection or a silent vehicle. ``timeout_s`` is wall time; ``clock`` /
    ``clock_rate`` are handed to the :class:`Vehicle` (see there).
    """
    cfg = config or MavlinkConfig()
    timeout = cfg.link_lost_after_s if timeout_s is None else timeout_s
    link = link or await open_link(connection, tlog=tlog,
                                   heartbeat_period_s=cfg.heartbeat_period_s,
                                   signing_key=signing_key)
    try:
        if sysid is None:
            sysid = await link.wait_for_system(timeout_s=timeout)
        vehicle = Vehicle(link, sysid, config=cfg, name=f"vehicle {sysid} ({connection})",
                          clock=clock, clock_rate=clock_rate)
        if sysid in link.systems_seen:
            vehicle._on_message(link.systems_seen[sysid])
        await vehicle.wait_heartbeat(timeout_s=timeout * clock_rate)
    except LinkError:
        await link.close()
        raise
    return vehicle


async def vehicles_on_link(link: MavLink, count: int, *, config: MavlinkConfig | None = None,
                           timeout_s: float = 10.0, clock: Callable[[], float] | None = None,
                           clock_rate: float = 1.0) -> list[Vehicle]:
    """The first ``count`` autopilots heard on a shared link, in system-id order."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while len(link.systems_seen) < count:
        if loop.time() >= deadline:
            raise LinkError(link.name, f"heard {len(link.systems_seen)} of {count} vehicles "
                            f"within {timeout_s:g} s", "check every autopilot is running")
        await asyncio.sleep(0.05)
    vehicles = []
    for sysid in sorted(link.systems_seen)[:count]:
        v = Vehicle(link, sysid, config=config, clock=clock, clock_rate=clock_rate)
        v._on_message(link.systems_seen[sysid])
        vehicles.append(v)
    return vehicles


