"""Real SITL autopilot fleets: ArduCopter SITL or PX4 SITL (SIH) instances as child processes.

What :class:`RealFleet` does, in order:

1. Checks the binary (:func:`check_binary`): missing or not executable is one
   :class:`~mission.errors.InvalidInput` line naming the file and the fix.
2. Picks one instance number per drone whose ports are all free right now
   (:func:`_claim_instance`), holding a lock file per instance number for the fleet's life, so
   two fleets started in parallel on this machine never pick the same one. ArduPilot ``-I N``
   uses TCP 5760+10N (SERIAL0, the GCS link), 5762+10N (SERIAL1, the payload), 5763+10N and
   UDP 5501+10N; PX4 instance i (0..9) uses UDP 14580+i (API, sends to 14540+i), 18570+i (GCS),
   14280+i (payload, sends to 14030+i), 13030+i and 19450+i.
3. Starts each drone in its own working directory and its own session (one process group, so
   the whole group is signalled), stdout and stderr to a log file: ArduPilot with a per-drone
   ``sweepsearch.parm`` after the binary's ``copter.parm`` (a long-mission battery by default,
   plus the caller's ``params``), PX4 through ``px4-sitl`` with ``PX4_HOME_*`` and
   ``PX4_PARAM_<NAME>`` (``MAV_SYS_ID`` = the drone's number) in the environment.
4. :meth:`RealFleet.start` returns once every instance listens on its GCS and payload ports
   (read from ``/proc/net``), or raises :class:`SitlStartFailed` with the log's last line.
5. :meth:`RealFleet.stop` sends SIGTERM to every group, SIGKILL after a grace period, reaps,
   removes temporary working directories and releases the locks. It is idempotent and also
   runs from ``__exit__`` and from an ``atexit`` hook for fleets still running at exit. An
   instance started from the main thread also gets SIGKILL from the kernel should this process
   die without cleaning up (SIGKILL, an unhandled SIGTERM): ``PR_SET_PDEATHSIG``, on Linux.

Homes follow the mock fleet's convention (:func:`sitl_mock.mock.fleet.homes_deg`): drone 1 on
the launch point, the others a few metres apart eastwards. Drone K has system id K.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import fcntl
import logging
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from mission.errors import InvalidInput, SweepSearchError
from sitl_mock.mock.fleet import homes_deg

log = logging.getLogger(__name__)

AUTOPILOTS = ("ardupilot", "px4")
READY_TIMEOUT_S = 60.0  # wall seconds for every instance to listen (PX4 boots in a few)
STOP_GRACE_S = 5.0  # wall seconds between SIGTERM and SIGKILL
POLL_S = 0.05
AP_MAX_INSTANCE = 60
PX4_MAX_INSTANCE = 9  # from instance 10 on every PX4 sends its API link to one port (14549)
# A pack for a long mission (the default 3300 mAh lasts about 8 minutes of hover).
AP_LONG_BATTERY: Mapping[str, float] = {"SIM_BATT_CAP_AH": 200.0, "BATT_CAPACITY": 200000.0}
LOCK_DIR_NAME = "sweepsearch-sitl-locks"


class SitlStartFailed(SweepSearchError):
    """A SITL instance exited or did not open its ports in time."""


@dataclass(frozen=True)
class SitlInstance:
    drone: int  # 1-based, == sysid
    index: int  # the autopilot's instance number (-I N for ArduPilot, INSTANCE for px4-sitl)
    workdir: Path
    gcs_connect: str  # pymavlink string the control center uses
    payload_connect: str  # pymavlink string where a user-count payload connects


@dataclass(frozen=True)
class _Ports:
    tcp: tuple[int, ...]
    udp: tuple[int, ...]
    ready_tcp: tuple[int, ...]  # listening once the instance is up
    ready_udp: tuple[int, ...]  # bound once the instance is up


def ardupilot_ports(index: int) -> _Ports:
    base = 5760 + 10 * index
    return _Ports(tcp=(base, base + 1, base + 2, base + 3), udp=(5501 + 10 * index,),
                  ready_tcp=(base,), ready_udp=())


def px4_ports(index: int) -> _Ports:
    # Ours too: 14540+i (the control center binds it) and 14030+i (the payload binds it).
    udp = tuple(p + index for p in (14580, 14540, 18570, 14280, 14030, 13030, 19450))
    return _Ports(tcp=(), udp=udp, ready_tcp=(), ready_udp=(14580 + index, 14280 + index))


def check_binary(binary: Path, *, autopilot: str) -> Path:
    """``binary`` made absolute, or :class:`InvalidInput` naming it and the fix."""
    what = "an ArduCopter SITL binary" if autopilot == "ardupilot" else "the px4-sitl launcher"
    var = "ARDUPILOT_SITL" if autopilot == "ardupilot" else "PX4_SITL"
    path = Path(binary).expanduser().absolute()
    if not path.is_file():
        raise InvalidInput(str(path), "no such file",
                           f"give the path of {what} (--sitl PATH or {var})")
    if not os.access(path, os.X_OK):
        raise InvalidInput(str(path), "is not executable",
                           f"make it executable (chmod +x) or give {what}")
    return path


def format_param(value: float) -> str:
    """``200000`` for an integral value (PX4 refuses ``1.0`` for an integer parameter)."""
    v = float(value)
    return str(int(v)) if v.is_integer() else repr(v)


def ardupilot_params(extra: Mapping[str, float] | None) -> dict[str, float]:
    """The long-mission battery plus ``extra``; a ``SIM_BATT_CAP_AH`` alone sets the monitor's
    ``BATT_CAPACITY`` to match, so the reported percentage follows the simulated pack."""
    params = dict(AP_LONG_BATTERY)
    extra = dict(extra or {})
    if "SIM_BATT_CAP_AH" in extra and "BATT_CAPACITY" not in extra:
        extra["BATT_CAPACITY"] = float(extra["SIM_BATT_CAP_AH"]) * 1000.0
    params.update(extra)
    return params


def _port_free(port: int, kind: int) -> bool:
    s = socket.socket(socket.AF_INET, kind)
    try:
        if kind == socket.SOCK_STREAM:  # a TIME_WAIT left by a previous instance is no obstacle
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("0.0.0.0", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def _ports_free(ports: _Ports) -> bool:
    return (all(_port_free(p, socket.SOCK_STREAM) for p in ports.tcp)
            and all(_port_free(p, socket.SOCK_DGRAM) for p in ports.udp))


def _claim_instance(autopilot: str, taken: set[int]) -> tuple[int, IO[str]]:
    """The lowest instance number not in ``taken``, not locked by another fleet, ports free."""
    lock_dir = Path(tempfile.gettempdir()) / LOCK_DIR_NAME
    lock_dir.mkdir(exist_ok=True)
    ports_of = ardupilot_ports if autopilot == "ardupilot" else px4_ports
    top = AP_MAX_INSTANCE if autopilot == "ardupilot" else PX4_MAX_INSTANCE
    for index in range(top + 1):
        if index in taken:
            continue
        lock = open(lock_dir / f"{autopilot}-{index}.lock", "w")  # noqa: SIM115
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            lock.close()
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                continue
            raise
        if _ports_free(ports_of(index)):
            return index, lock
        lock.close()
    raise SitlStartFailed(autopilot, f"no instance number 0..{top} has all its ports free",
                          "stop other SITL instances or simulators and try again")


def _listening(kind: str) -> set[int]:
    """Local ports in LISTEN (tcp) or bound (udp) on this machine, from /proc/net."""
    ports: set[int] = set()
    for name in (kind, kind + "6"):
        try:
            lines = Path("/proc/net", name).read_text(encoding="ascii").splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) < 4:
                continue
            if kind == "tcp" and fields[3] != "0A":  # 0A: TCP_LISTEN
                continue
            ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def group_alive(pgid: int) -> list[int]:
    """Pids of live (not zombie) processes in process group ``pgid`` (Linux /proc)."""
    alive = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text(encoding="ascii")
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] != "Z" and int(fields[2]) == pgid:
            alive.append(int(entry.name))
    return alive


class _Running:
    """One started instance: its process, log file and instance lock."""

    def __init__(self, instance: SitlInstance, proc: subprocess.Popen[bytes], log_file: IO[bytes],
                 lock: IO[str], ports: _Ports) -> None:
        self.instance = instance
        self.proc = proc
        self.log_file = log_file
        self.lock = lock
        self.ports = ports
        self.log_path = Path(log_file.name)

    def signal_group(self, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, sig)

    def last_log_line(self) -> str:
        try:
            lines = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return "(no log)"
        lines = [s.strip() for s in lines if s.strip()]
        return lines[-1] if lines else "(empty log)"

    def close(self) -> None:
        self.log_file.close()
        self.lock.close()


def _death_signal() -> Callable[[], None] | None:
    """A ``preexec_fn`` asking the kernel to SIGKILL the child when its parent thread dies, or
    None off Linux. Looked up here, in the parent: the child only calls it before exec."""
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    pr_set_pdeathsig = 1

    def preexec() -> None:
        prctl(pr_set_pdeathsig, signal.SIGKILL)

    return preexec


_PDEATHSIG = _death_signal() if os.uname().sysname == "Linux" else None

_LIVE: set[RealFleet] = set()  # started and not yet stopped, for the atexit hook


@atexit.register
def _stop_all() -> None:
    for fleet in list(_LIVE):
        with contextlib.suppress(Exception):
            fleet.stop()


class RealFleet:
    """N real SITL autopilots, drone K with system id K; a context manager (start / stop)."""

    def __init__(self, autopilot: str, binary: Path, drones: int, *, speedup: float,
                 launch_deg: tuple[float, float], home_alt_m: float = 0.0,
                 params: Sequence[Mapping[str, float]] | None = None,
                 workdir_root: Path | None = None, log_dir: Path | None = None) -> None:
        if autopilot not in AUTOPILOTS:
            raise InvalidInput("autopilot", f"unknown autopilot {autopilot!r}",
                               "give 'ardupilot' or 'px4'")
        if drones < 1:
            raise InvalidInput("drones", f"{drones} drones", "give at least one drone")
        if not speedup > 0:
            raise InvalidInput("speedup", f"{speedup} is not positive", "give e.g. 5 or 10")
        if params is not None and len(params) != drones:
            raise InvalidInput("params", f"{len(params)} parameter sets for {drones} drones",
                               "give one mapping per drone (empty for none)")
        self.autopilot = autopilot
        self.binary = check_binary(binary, autopilot=autopilot)
        self.drones = drones
        self.speedup = float(speedup)
        self.launch_deg = launch_deg
        self.home_alt_m = float(home_alt_m)
        self.params: list[Mapping[str, float]] = list(params or [{} for _ in range(drones)])
        self.workdir_root = workdir_root
        self.log_dir = log_dir
        self.instances: list[SitlInstance] = []
        self._running: dict[int, _Running] = {}
        self._temp_root: Path | None = None

    def __enter__(self) -> RealFleet:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- start ---------------------------------------------------------------------------
    def start(self, *, ready_timeout_s: float = READY_TIMEOUT_S) -> list[SitlInstance]:
        """Start every instance; return once each listens on its GCS and payload ports."""
        if self._running:
            return self.instances
        _LIVE.add(self)
        try:
            root = self._root()
            homes = homes_deg(self.launch_deg, self.drones)
            taken: set[int] = set()
            for k in range(1, self.drones + 1):
                index, lock = _claim_instance(self.autopilot, taken)
                taken.add(index)
                try:
                    running = self._launch(k, index, homes[k - 1], root, lock)
                except BaseException:
                    lock.close()
                    raise
                self._running[k] = running
                self.instances.append(running.instance)
            self._wait_ready(ready_timeout_s)
        except BaseException:
            self.stop()
            raise
        return self.instances

    def _root(self) -> Path:
        root = self.workdir_root or self.log_dir
        if root is None:
            self._temp_root = Path(tempfile.mkdtemp(prefix=f"sweepsearch-{self.autopilot}-"))
            return self._temp_root
        root = Path(root).absolute()
        root.mkdir(parents=True, exist_ok=True)
        return root

    def _launch(self, k: int, index: int, home: tuple[float, float], root: Path,
                lock: IO[str]) -> _Running:
        workdir = root / f"drone-{k}"
        workdir.mkdir(parents=True, exist_ok=True)
        log_dir = Path(self.log_dir).absolute() if self.log_dir is not None else workdir
        log_dir.mkdir(parents=True, exist_ok=True)
        log_file = open(log_dir / f"sitl-drone-{k}.log", "ab")  # noqa: SIM115
        env = dict(os.environ)
        if self.autopilot == "ardupilot":
            cmd = self._ardupilot_command(k, index, home, workdir)
            ports = ardupilot_ports(index)
            instance = SitlInstance(drone=k, index=index, workdir=workdir,
                                    gcs_connect=f"tcp:127.0.0.1:{ports.tcp[0]}",
                                    payload_connect=f"tcp:127.0.0.1:{ports.tcp[2]}")
        else:
            cmd = [str(self.binary), str(index), str(workdir), f"{self.speedup:g}"]
            env.update(self._px4_env(k, home))
            _fresh_px4_workdir(workdir)
            ports = px4_ports(index)
            instance = SitlInstance(drone=k, index=index, workdir=workdir,
                                    gcs_connect=f"udpin:127.0.0.1:{14540 + index}",
                                    payload_connect=f"udpin:127.0.0.1:{14030 + index}")
        log.info("starting %s drone %d (instance %d): %s", self.autopilot, k, index,
                 " ".join(cmd))
        # The parent-death signal fires when the thread that started the child ends: only the
        # main thread lives as long as the process.
        on_main = threading.current_thread() is threading.main_thread()
        try:
            proc = subprocess.Popen(cmd, cwd=workdir, env=env, stdin=subprocess.DEVNULL,
                                    stdout=log_file, stderr=subprocess.STDOUT,
                                    start_new_session=True,
                                    preexec_fn=_PDEATHSIG if on_main else None)
        except OSError as exc:
            log_file.close()
            raise InvalidInput(str(self.binary), f"cannot be started ({exc.strerror})",
                               "give a SITL binary built for this machine") from exc
        return _Running(instance, proc, log_file, lock, ports)

    def _ardupilot_command(self, k: int, index: int, home: tuple[float, float],
                           workdir: Path) -> list[str]:
        parm = workdir / "sweepsearch.parm"
        parm.write_text("".join(f"{name} {format_param(value)}\n" for name, value
                                in ardupilot_params(self.params[k - 1]).items()),
                        encoding="ascii")
        defaults = [str(p) for p in (self.binary.parent / "copter.parm",) if p.is_file()]
        defaults.append(str(parm))
        lat, lon = home
        return [str(self.binary), "--model", "+", "--speedup", f"{self.speedup:g}",
                "--defaults", ",".join(defaults), "-I", str(index), "--sysid", str(k),
                "--home", f"{lat:.7f},{lon:.7f},{self.home_alt_m:g},0", "-w"]

    def _px4_env(self, k: int, home: tuple[float, float]) -> dict[str, str]:
        env = {"PX4_HOME_LAT": f"{home[0]:.7f}", "PX4_HOME_LON": f"{home[1]:.7f}",
               "PX4_HOME_ALT": f"{self.home_alt_m:g}", "PX4_PARAM_MAV_SYS_ID": str(k)}
        for name, value in self.params[k - 1].items():
            env[f"PX4_PARAM_{name}"] = format_param(value)
        return env

    def _wait_ready(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        waiting = dict(self._running)
        while waiting:
            tcp, udp = _listening("tcp"), _listening("udp")
            for k, r in list(waiting.items()):
                if r.proc.poll() is not None:
                    raise SitlStartFailed(
                        f"{self.autopilot} drone {k}",
                        f"exited with code {r.proc.returncode} while booting: "
                        f"{r.last_log_line()}", f"see {r.log_path}")
                if set(r.ports.ready_tcp) <= tcp and set(r.ports.ready_udp) <= udp:
                    del waiting[k]
            if not waiting:
                return
            if time.monotonic() > deadline:
                k, r = next(iter(waiting.items()))
                raise SitlStartFailed(f"{self.autopilot} drone {k}",
                                      f"not listening after {timeout_s:g} s: "
                                      f"{r.last_log_line()}", f"see {r.log_path}")
            time.sleep(POLL_S)

    # -- stop ----------------------------------------------------------------------------
    def kill(self, drone: int) -> None:
        """SIGKILL drone ``drone``'s whole process group (a fault test) and reap it."""
        r = self._running.get(drone)
        if r is None:
            raise InvalidInput("drone", f"no running drone {drone}",
                               f"give one of {sorted(self._running)}")
        r.signal_group(signal.SIGKILL)
        r.proc.wait()
        self._wait_group_gone([r], STOP_GRACE_S)

    def stop(self, *, grace_s: float = STOP_GRACE_S) -> None:
        """SIGTERM every instance, SIGKILL what is left after ``grace_s``; idempotent."""
        running = list(self._running.values())
        for r in running:
            r.signal_group(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for r in running:
            try:
                r.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for r in running:  # the group, not just the leader: PX4 runs helper processes
            r.signal_group(signal.SIGKILL)
        for r in running:
            r.proc.wait()
        self._wait_group_gone(running, grace_s)
        for r in running:
            r.close()
        self._running.clear()
        if self._temp_root is not None:
            shutil.rmtree(self._temp_root, ignore_errors=True)
            self._temp_root = None
        _LIVE.discard(self)

    @staticmethod
    def _wait_group_gone(running: Sequence[_Running], timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        for r in running:
            while group_alive(r.proc.pid) and time.monotonic() < deadline:
                r.signal_group(signal.SIGKILL)
                time.sleep(POLL_S)

    @property
    def pids(self) -> dict[int, int]:
        """drone -> process (and process group) id of the instances started."""
        return {k: r.proc.pid for k, r in self._running.items()}


def _fresh_px4_workdir(workdir: Path) -> None:
    """PX4 keeps parameters and dataman in its working directory: a reused one starts clean."""
    for name in ("parameters.bson", "parameters_backup.bson", "dataman"):
        with contextlib.suppress(FileNotFoundError):
            (workdir / name).unlink()


def wait_listening(connect: str, timeout_s: float, *, stop: threading.Event | None = None
                   ) -> bool:
    """Wait until a ``tcp:HOST:PORT`` string's port is listening (ArduPilot opens SERIAL1 only
    once a client is on SERIAL0); other strings need no server, so return at once. ``stop``
    ends the wait early. True when listening."""
    if not connect.startswith("tcp:"):
        return True
    port = int(connect.rsplit(":", 1)[1])
    deadline = time.monotonic() + timeout_s
    while port not in _listening("tcp"):
        if time.monotonic() > deadline or (stop is not None and stop.is_set()):
            return False
        time.sleep(POLL_S * 4)
    return True
