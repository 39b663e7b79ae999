"""The search arc flown at an encounter (seed section 3.2, Fig. 6-7).

At the encounter moment (eq. 11) the cluster overlaps the front half of the coverage disk. The
drone flies from the encounter point E out to the side point at heading - 90 deg (distance R_d),
along the front half boundary of the disk of radius R_d centred at E (through the point straight
ahead) to the side point at heading + 90 deg, and back to E, the breakpoint where the sweep
resumes. Length 2 R_d + pi R_d (Table 2, R_d = 500 m: about 2571 m).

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

FloatArray = npt.NDArray[np.float64]

DEFAULT_CHORD_ERROR_M = 1.0
"""Largest gap between the waypoint polyline and the true semicircle."""


def _frozen(a: npt.ArrayLike) -> FloatArray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, kw_only=True, eq=False)
class SearchArc:
    """The search path of one encounter, in local metres.

    - ``waypoints_m`` (k, 2): sparse path for an autopilot, from E to E; the semicircle is a
      polyline whose chords stay within ``chord_error_m`` of the true arc.
    - ``samples_m`` (m, 2): points every ``step_m`` of path length along the true path, from E
      (distance 0) to E (distance ``length_m``), where n_d is read and compared.
    - ``sample_distance_m`` (m,): path length from E of each sample.
    """

    encounter_m: tuple[float, float]
    heading_rad: float
    radius_m: float
    step_m: float
    length_m: float
    waypoints_m: FloatArray
    samples_m: FloatArray
    sample_distance_m: FloatArray

    def point_at(self, distance_m: npt.ArrayLike) -> FloatArray:
        """Position(s) on the true path at path length ``distance_m`` from E (clipped)."""
        return _point_at(
            np.asarray(distance_m, dtype=float), self.encounter_m, self.heading_rad, self.radius_m
        )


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
    if not radius_m > 0 or not math.isfinite(radius_m):
        raise ValueError(f"radius_m must be > 0, got {radius_m}")
    if not step_m > 0 or not math.isfinite(step_m):
        raise ValueError(f"step_m must be > 0, got {step_m}")
    if not chord_error_m > 0:
        raise ValueError(f"chord_error_m must be > 0, got {chord_error_m}")
    e = (float(encounter_m[0]), float(encounter_m[1]))
    r = float(radius_m)
    length_m = (2.0 + math.pi) * r

    # Sagitta of a chord spanning angle delta: r (1 - cos(delta / 2)) <= chord_error_m.
    max_delta = 2.0 * math.acos(max(-1.0, 1.0 - chord_error_m / r))
    segments = max(2, math.ceil(math.pi / max_delta))
    arc_s = r + math.pi * r * np.arange(segments + 1) / segments
    way_s = np.concatenate([[0.0], arc_s, [length_m]])
    waypoints = _point_at(way_s, e, heading_rad, r)

    count = math.floor(length_m / step_m + 1e-9)
    sample_s: FloatArray = step_m * np.arange(count + 1, dtype=float)
    if length_m - sample_s[-1] > 1e-9:
        sample_s = np.append(sample_s, length_m).astype(float)
    samples = _point_at(sample_s, e, heading_rad, r)

    return SearchArc(
        encounter_m=e,
        heading_rad=float(heading_rad),
        radius_m=r,
        step_m=float(step_m),
        length_m=length_m,
        waypoints_m=_frozen(waypoints),
        samples_m=_frozen(samples),
        sample_distance_m=_frozen(sample_s),
    )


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
