"""COMMAND_LONG / COMMAND_INT with retries and MAV_RESULT handling, as a pure state machine.

Driven like the mission transactions (:mod:`gcs.mission_client`): :meth:`start`,
:meth:`on_message`, :meth:`on_tick` at :attr:`deadline_s`, then :meth:`result`.

- no COMMAND_ACK within ``command_timeout_s``: resend (COMMAND_LONG with ``confirmation``
  counting up), at most ``command_retries`` times, then :class:`CommandTimeout`;
- ``MAV_RESULT_ACCEPTED``: done, the ACK is the result;
- ``MAV_RESULT_IN_PROGRESS``: the vehicle is working on it; stop resending, keep waiting for
  the final ACK (each progress report extends the wait by ``in_progress_timeout_s``);
- ``MAV_RESULT_TEMPORARILY_REJECTED`` and every other result: :class:`CommandRefused`
  naming the result, with :attr:`CommandRefused.temporary` telling the caller whether trying
  again later can help (the arming loop in :mod:`gcs.vehicle` does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.config import MavlinkConfig
from mission.errors import CommandRejected, LinkError

Message = Any

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5
MAV_RESULT_CANCELLED = 6


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"


# newer than the bundled dialect
_NEWER_RESULTS = {6: "MAV_RESULT_CANCELLED", 7: "MAV_RESULT_COMMAND_LONG_ONLY",
                  8: "MAV_RESULT_COMMAND_INT_ONLY", 9: "MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME"}


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    if entry is not None and not entry.name.endswith("ENUM_END"):
        return str(entry.name)
    return _NEWER_RESULTS.get(result, f"MAV_RESULT {result}")


class CommandRefused(CommandRejected):
    """The vehicle answered with a MAV_RESULT other than ACCEPTED / IN_PROGRESS."""

    def __init__(self, *, command: int, result: int, target_system: int,
                 resent: bool = False) -> None:
        self.command = command
        self.result = result
        self.target_system = target_system
        # the refusal answered a resend: the first send may have been accepted, its ACK lost
        # (a repeated NAV_TAKEOFF is refused by a vehicle that is already climbing)
        self.resent = resent
        fix = ("try again in a moment" if self.temporary
               else "check the vehicle's state and parameters (see its STATUSTEXT)")
        super().__init__(f"{command_name(command)} on vehicle {target_system}",
                         f"answered {result_name(result)}", fix)

    @property
    def temporary(self) -> bool:
        return self.result == MAV_RESULT_TEMPORARILY_REJECTED


class CommandTimeout(LinkError):
    """No final COMMAND_ACK after every retry."""


@dataclass(frozen=True, kw_only=True)
class CommandSpec:
    """One MAV_CMD with its seven parameters.

    With ``use_int`` it goes as COMMAND_INT: params 5/6 are latitude/longitude in degrees
    (sent as int x1e7) and param 7 the altitude, in ``frame``.
    """

    command: int
    params: tuple[float, float, float, float, float, float, float] = (0.0,) * 7
    use_int: bool = False
    frame: int = 0

    def to_message(self, target_system: int, target_component: int,
                   confirmation: int) -> Message:
        p = self.params
        if self.use_int:
            return mavlink.MAVLink_command_int_message(
                target_system, target_component, self.frame, self.command, 0, 0, p[0], p[1],
                p[2], p[3], round(p[4] * 1e7), round(p[5] * 1e7), p[6])
        return mavlink.MAVLink_command_long_message(
            target_system, target_component, self.command, min(confirmation, 255), *p)


def command(cmd: int, *params: float, use_int: bool = False, frame: int = 0) -> CommandSpec:
    """A :class:`CommandSpec` with the unnamed params padded with 0."""
    if len(params) > 7:
        raise ValueError("a MAVLink command has at most 7 parameters")
    padded = tuple(float(p) for p in params) + (0.0,) * (7 - len(params))
    return CommandSpec(command=cmd, params=padded,  # type: ignore[arg-type]
                       use_int=use_int, frame=frame)


class CommandTransaction:
    accepts = frozenset({"COMMAND_ACK"})

    def __init__(self, spec: CommandSpec, *, target_system: int, target_component: int,
                 config: MavlinkConfig, in_progress_timeout_s: float | None = None) -> None:
        self.spec = spec
        self.target_system = target_system
        self.target_component = target_component
        self.config = config
        self.in_progress_timeout_s = (in_progress_timeout_s if in_progress_timeout_s is not None
                                      else 10 * config.command_timeout_s)
        self.deadline_s = math.inf
        self.done = False
        self.sends = 0
        self.progress: int | None = None  # percent from the last IN_PROGRESS, if given
        self._in_progress = False
        self._error: Exception | None = None
        self._ack: Message = None

    @property
    def answered(self) -> bool:
        """Whether the vehicle acknowledged anything (an IN_PROGRESS counts)."""
        return self._in_progress or self._ack is not None

    def _send(self, now_s: float) -> list[Message]:
        self.sends += 1
        self.deadline_s = now_s + self.config.command_timeout_s
        return [self.spec.to_message(self.target_system, self.target_component,
                                     self.sends - 1)]

    def start(self, now_s: float) -> list[Message]:
        return self._send(now_s)

    def on_message(self, msg: Message, now_s: float) -> list[Message]:
        if self.done or msg.get_type() != "COMMAND_ACK" or msg.command != self.spec.command:
            return []
        result = msg.result
        if result == MAV_RESULT_ACCEPTED:
            self.done, self._ack, self.deadline_s = True, msg, math.inf
        elif result == MAV_RESULT_IN_PROGRESS:
            self._in_progress = True
            progress = getattr(msg, "progress", 255)
            self.progress = None if progress == 255 else int(progress)
            self.deadline_s = now_s + self.in_progress_timeout_s
        else:
            self.done, self.deadline_s = True, math.inf
            self._error = CommandRefused(command=self.spec.command, result=result,
                                         target_system=self.target_system,
                                         resent=self.sends > 1)
        return []

    def on_tick(self, now_s: float) -> list[Message]:
        if self.done or now_s < self.deadline_s:
            return []
        if self._in_progress:
            return self._timeout("sent IN_PROGRESS but no final result")
        if self.sends > self.config.command_retries:
            return self._timeout(f"never answered ({self.sends} sends)")
        return self._send(now_s)

    def _timeout(self, why: str) -> list[Message]:
        self.done, self.deadline_s = True, math.inf
        self._error = CommandTimeout(f"{command_name(self.spec.command)} on vehicle "
                                     f"{self.target_system}", why,
                                     "check the link; the vehicle may have stopped answering")
        return []

    def result(self) -> Message:
        """The accepting COMMAND_ACK; raises :class:`CommandRefused` / :class:`CommandTimeout`."""
        if not self.done:
            raise RuntimeError("command still running")
        if self._error is not None:
            raise self._error
        return self._ack
