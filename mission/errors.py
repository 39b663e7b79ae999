"""One error hierarchy for the whole product, rooted in :class:`SweepSearchError`.

Every error names the offending field and says how to fix it, so the CLI can print it as one
line and exit with code 2 instead of a traceback.
"""

from __future__ import annotations


class SweepSearchError(Exception):
    """Base of every error this product raises on purpose."""

    def __init__(self, field: str, problem: str, fix: str) -> None:
        self.field = field
        self.problem = problem
        self.fix = fix
        super().__init__(f"{field}: {problem}; {fix}")


class InvalidInput(SweepSearchError):
    """A value given by the user (flag, config key, file) is unusable."""


class InvalidArea(InvalidInput):
    """The operating area is not a valid convex polygon in WGS84."""


class InvalidFleet(InvalidInput):
    """Drone count or proportions are unusable."""


class InvalidConfig(InvalidInput):
    """A TOML config key is missing, of the wrong type or out of range."""


class InvalidUsers(InvalidInput):
    """A users CSV is malformed or its users lie outside the area."""


class LinkError(SweepSearchError):
    """A MAVLink connection could not be opened or went silent."""


class UploadTimeout(LinkError):
    """A mission transfer ran out of retries."""


class UploadRejected(LinkError):
    """The vehicle answered a mission transfer with an error MISSION_ACK."""


class CommandRejected(LinkError):
    """The vehicle answered a COMMAND_LONG/INT with a MAV_RESULT other than ACCEPTED."""
