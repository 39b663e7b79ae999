"""The search arc flown at an encounter (seed section 3.2, Fig. 6-7).

At the encounter moment (eq. 11) the cluster overlaps the front half of the coverage disk. The
drone flies from the encounter point E out to the side point at heading - 90 deg (distance R_d),
along the front half boundary of the disk of radius R_d centred at E (through the point straight
ahead) to the side point at heading + 90 deg, and back to E, the breakpoint where the sweep
resumes. Length 2 R_d + pi R_d (Table 2, R_d = 500 m: about 2571 m).

Past the paper, a *side search* (:func:`side_search_arc`, ``search.arc = "side"``) flies half of
that where one side of the lane is already known (:func:`open_side`): the lane's next R_d, the
quarter circle about E on the other side, and back to the lane near E + R_d ahead.

Frame: local metres, x east and y north. ``heading_rad`` is the direction of travel measured
counter-clockwise from +x (``atan2(vy, vx)``), so heading - 90 deg is to the drone's right and the
arc is flown right -> ahead -> left (counter-clockwise about E).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry.base import BaseGeometry

FloatArray = npt.NDArray[np.float64]

DEFAULT_CHORD_ERROR_M = 1.0
"""Largest gap between the waypoint polyline and the true semicircle."""
SIDE_PROBE_AHEAD_R = (0.0, 0.5, 1.0, 1.5)
SIDE_PROBE_LATERAL_R = 1.2
"""Where :func:`open_side` looks on each side of the lane: these many R_d ahead of E, at this
many R_d from the lane (beyond R_d, where only an earlier lane can have sensed users)."""


def _frozen(a: npt.ArrayLike) -> FloatArray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, kw_only=True, eq=False)
class SearchArc:
    """The search path of one encounter, in local metres.

    - ``waypoints_m`` (k, 2): sparse path for an autopilot, from E to the path's end; the arc
      is a polyline whose chords stay within ``chord_error_m`` of the true arc.
    - ``samples_m`` (m, 2): points every ``step_m`` of path length along the true path, from E
      (distance 0) to the path's end (distance ``length_m``: E again for the half circle, the
      side point for a side search), where n_d is read and compared.
    - ``sample_distance_m`` (m,): path length from E of each sample.
    - ``side``: 0 for the seed's half circle; +1 / -1 for a side search to the left / right.
    """

    encounter_m: tuple[float, float]
    heading_rad: float
    radius_m: float
    step_m: float
    length_m: float
    waypoints_m: FloatArray
    samples_m: FloatArray
    sample_distance_m: FloatArray
    side: int = 0

    def point_at(self, distance_m: npt.ArrayLike) -> FloatArray:
        """Position(s) on the true path at path length ``distance_m`` from E (clipped)."""
        return _points(np.asarray(distance_m, dtype=float), self.encounter_m, self.heading_rad,
                       self.radius_m, self.side)


def _point_at(
    s_m: FloatArray, encounter_m: tuple[float, float], heading_rad: float, radius_m: float
) -> FloatArray:
    """Vectorised arc-length parametrisation of the search path."""
    r = radius_m
    s = np.clip(s_m, 0.0, (2.0 + math.pi) * r)
    ex, ey = encounter_m
    right = heading_rad - math.pi / 2
    out_leg = s <= r
    on_arc = (s > r) & (s <= r + math.pi * r)
    # Out leg: E -> E + r u(right).  Arc: angle right + (s - r) / r.  Back leg: left side -> E.
    rho = np.where(out_leg, s, np.where(on_arc, r, (2.0 + math.pi) * r - s))
    ang = np.where(
        out_leg, right, np.where(on_arc, right + (s - r) / r, heading_rad + math.pi / 2)
    )
    return np.stack([ex + rho * np.cos(ang), ey + rho * np.sin(ang)], axis=-1)


def _side_point_at(s_m: FloatArray, encounter_m: tuple[float, float], heading_rad: float,
                   radius_m: float, side: int) -> FloatArray:
    """Arc-length parametrisation of a side search: E -> E + r h, then the quarter circle."""
    r = radius_m
    s = np.clip(s_m, 0.0, (1.0 + math.pi / 2) * r)
    ex, ey = encounter_m
    on_lane = s <= r
    rho = np.where(on_lane, s, r)
    ang = np.where(on_lane, heading_rad, heading_rad + side * (s - r) / r)
    return np.stack([ex + rho * np.cos(ang), ey + rho * np.sin(ang)], axis=-1)


def _points(s_m: FloatArray, encounter_m: tuple[float, float], heading_rad: float,
            radius_m: float, side: int) -> FloatArray:
    if side:
        return _side_point_at(s_m, encounter_m, heading_rad, radius_m, side)
    return _point_at(s_m, encounter_m, heading_rad, radius_m)


def _search_path(encounter_m: Sequence[float], heading_rad: float, radius_m: float,
                 step_m: float, length_m: float, waypoint_s: FloatArray, side: int) -> SearchArc:
    """The path of length ``length_m`` with waypoints at path lengths ``waypoint_s``."""
    e = (float(encounter_m[0]), float(encounter_m[1]))
    sample_s = _sample_distances(length_m, step_m)
    return SearchArc(
        encounter_m=e,
        heading_rad=float(heading_rad),
        radius_m=float(radius_m),
        step_m=float(step_m),
        length_m=length_m,
        waypoints_m=_frozen(_points(waypoint_s, e, heading_rad, radius_m, side)),
        samples_m=_frozen(_points(sample_s, e, heading_rad, radius_m, side)),
        sample_distance_m=_frozen(sample_s),
        side=side,
    )


def _check(radius_m: float, step_m: float, chord_error_m: float) -> None:
    if not radius_m > 0 or not math.isfinite(radius_m):
        raise ValueError(f"radius_m must be > 0, got {radius_m}")
    if not step_m > 0 or not math.isfinite(step_m):
        raise ValueError(f"step_m must be > 0, got {step_m}")
    if not chord_error_m > 0:
        raise ValueError(f"chord_error_m must be > 0, got {chord_error_m}")


def _arc_segments(radius_m: float, angle_rad: float, chord_error_m: float) -> int:
    """Chords for an arc of ``angle_rad``, each with sagitta r (1 - cos(delta / 2)) within
    ``chord_error_m``."""
    max_delta = 2.0 * math.acos(max(-1.0, 1.0 - chord_error_m / radius_m))
    return max(2, math.ceil(angle_rad / max_delta))


def _sample_distances(length_m: float, step_m: float) -> FloatArray:
    """Every ``step_m`` of path from 0, and the path's end."""
    count = math.floor(length_m / step_m + 1e-9)
    sample_s: FloatArray = step_m * np.arange(count + 1, dtype=float)
    if length_m - sample_s[-1] > 1e-9:
        sample_s = np.append(sample_s, length_m).astype(float)
    return sample_s


def search_arc(
    encounter_m: Sequence[float],
    heading_rad: float,
    radius_m: float,
    step_m: float,
    *,
    chord_error_m: float = DEFAULT_CHORD_ERROR_M,
) -> SearchArc:
    """Build the search path of Fig. 7 for an encounter at ``encounter_m``.

    ``radius_m`` is R_d, ``step_m`` the sampling spacing along the path (speed x T_s), and
    ``chord_error_m`` bounds the sagitta of each waypoint chord on the semicircle.
    """
    _check(radius_m, step_m, chord_error_m)
    r = float(radius_m)
    length_m = (2.0 + math.pi) * r
    segments = _arc_segments(r, math.pi, chord_error_m)
    arc_s = r + math.pi * r * np.arange(segments + 1) / segments
    way_s = np.concatenate([[0.0], arc_s, [length_m]])
    return _search_path(encounter_m, heading_rad, r, step_m, length_m, way_s, 0)


def side_search_arc(
    encounter_m: Sequence[float],
    heading_rad: float,
    radius_m: float,
    step_m: float,
    side: int,
    *,
    chord_error_m: float = DEFAULT_CHORD_ERROR_M,
) -> SearchArc:
    """The side search of an encounter at ``encounter_m`` on a lane of heading ``heading_rad``:
    R_d along the lane to A = E + R_d h, then the quarter of the front half circle from A to
    the side point E + R_d u (``side`` +1: u to the left of h, -1: to the right).

    Length (1 + pi / 2) R_d, of which the first R_d is lane the sweep flies anyway; the sweep
    then resumes on the lane at A, sqrt(2) R_d from the side point. A search thus costs about
    (pi / 2 + sqrt(2)) R_d of flight beyond the sweep instead of the half circle's (2 + pi) R_d:
    about 1500 m instead of 2571 m at R_d = 500 m.
    """
    _check(radius_m, step_m, chord_error_m)
    if side not in (1, -1):
        raise ValueError(f"side must be +1 or -1, got {side}")
    r = float(radius_m)
    length_m = (1.0 + math.pi / 2) * r
    segments = _arc_segments(r, math.pi / 2, chord_error_m)
    way_s = np.concatenate([[0.0], r + math.pi / 2 * r * np.arange(segments + 1) / segments])
    return _search_path(encounter_m, heading_rad, r, step_m, length_m, way_s, side)


def open_side(encounter_m: Sequence[float], heading_rad: float, radius_m: float,
              flown_m: Sequence[Sequence[Sequence[float]]],
              outline_m: BaseGeometry | None) -> int | None:
    """The side of the lane a side search should look at, or None for the half circle.

    A side is *known* when every probe there (:data:`SIDE_PROBE_AHEAD_R`,
    :data:`SIDE_PROBE_LATERAL_R`) lies within R_d of the path this drone has already flown
    (``flown_m``, a polyline ending at E) or outside the operating area's outline. The cluster
    met at E has users within R_d of E on its front half (eq. 11). Those beyond R_d from the
    lane on a known side were within R_d of the earlier lane, whose own jump searched them, or
    lie outside the area; those nearer the lane the lane's next R_d passes over. So where one
    side is known, searching the other one is enough; where both are, the left one is searched
    (the lane ahead still passes the cluster); where neither is, the half circle.
    """
    r = float(radius_m)
    ex, ey = float(encounter_m[0]), float(encounter_m[1])
    hx, hy = math.cos(heading_rad), math.sin(heading_rad)
    ahead = np.asarray(SIDE_PROBE_AHEAD_R, dtype=float) * r
    lateral = SIDE_PROBE_LATERAL_R * r
    lines = [line for line in flown_m if len(line) >= 2]
    flown = shapely.MultiLineString(lines) if lines else None
    known = {}
    for side in (1, -1):
        ux, uy = -side * hy, side * hx  # left of the heading for side +1
        x = ex + ahead * hx + lateral * ux
        y = ey + ahead * hy + lateral * uy
        seen = np.zeros(len(ahead), dtype=bool)
        if flown is not None:
            seen |= shapely.distance(shapely.points(x, y), flown) <= r
        if outline_m is not None:
            seen |= ~shapely.contains_xy(outline_m, x, y)
        known[side] = bool(seen.all())
    if not known[1] and not known[-1]:
        return None
    return -1 if known[1] and not known[-1] else 1


@dataclass(frozen=True, kw_only=True)
class BestSpot:
    """The sample with the most connected users: its index, position and count n_d."""

    index: int
    position_m: tuple[float, float]
    users: int


def best_spot(samples_m: npt.ArrayLike, counts: npt.ArrayLike) -> BestSpot:
    """The sample where n_d was largest (seed section 3.2: keep the best n_d on the arc).

    Ties go to the earliest sample. ``samples_m`` is (m, 2), ``counts`` is (m,).
    """
    pts = np.asarray(samples_m, dtype=float).reshape(-1, 2)
    n = np.asarray(counts).reshape(-1)
    if len(pts) != len(n):
        raise ValueError(f"{len(pts)} samples but {len(n)} counts")
    if len(n) == 0:
        raise ValueError("no samples")
    i = int(np.argmax(n))
    return BestSpot(index=i, position_m=(float(pts[i, 0]), float(pts[i, 1])), users=int(n[i]))
