"""Run outputs at the edge: ``result.json``, ``tracks.csv`` and users CSV files.

The schema (DESIGN.md): ``result.json`` holds ``"timeline": [{"t": s, "deployment": [[lat, lon],
..], "served": n}, ..]`` (t from launch, at least every 10 s, the deployment found so far, at most
N positions) and a summary; ``tracks.csv`` is ``t,drone,lat,lon`` at every sample. Degrees are
written with 7 decimals (about 1 cm), as MAVLink carries them.

The ``*_text`` / ``*_dict`` functions build the content; ``write_*`` put it in a file.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from mission.frame import LocalFrame
from sitl_mock.simulator import SimulationResult
from sitl_mock.user_field import UserField

SCHEMA_VERSION = 1


def _latlon_pairs(frame: LocalFrame, xy_m: npt.ArrayLike) -> list[list[float]]:
    pts = np.asarray(xy_m, dtype=float).reshape(-1, 2)
    if len(pts) == 0:
        return []
    lat, lon = frame.to_geodetic(pts[:, 0], pts[:, 1])
    return [[round(float(a), 7), round(float(o), 7)] for a, o in zip(lat, lon, strict=True)]


def _finite_or_none(value: float | None) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), 3)


def result_dict(result: SimulationResult, frame: LocalFrame, *,
                users: UserField | None = None,
                full_knowledge_served: int | None = None) -> dict[str, Any]:
    """The ``result.json`` content of a simulated run."""
    # Convert every deployment position in one batch.
    flat = [p for point in result.timeline for p in point.deployment_m]
    latlon = _latlon_pairs(frame, flat)
    timeline = []
    k = 0
    for point in result.timeline:
        m = len(point.deployment_m)
        timeline.append({"t": round(point.t_s, 3), "deployment": latlon[k:k + m],
                         "served": int(point.served)})
        k += m
    spot_pos = _latlon_pairs(frame, [s.position_m for s in result.spots])
    out: dict[str, Any] = {
        "schema": SCHEMA_VERSION,
        "algorithm": result.algorithm,
        "seed": result.seed,
        "drones": result.drones,
        "coverage_radius_m": result.coverage_radius_m,
        "sample_period_s": result.sample_period_s,
        "time_limit_s": result.time_limit_s,
        "timeline": timeline,
        "final_deployment": _latlon_pairs(frame, result.final_deployment_m),
        "served": int(result.timeline[-1].served) if result.timeline else 0,
        # The final deployment's users: as the control center estimated them (union coverage
        # on the density fitted to every sample; None when ranked by the spots' own counts),
        # and in the true field.
        "deployment_method": result.deployment_method,
        "estimated_served": (None if result.estimated_served is None
                             else round(float(result.estimated_served), 1)),
        "true_served": int(result.timeline[-1].served) if result.timeline else 0,
        "clusters_found": result.clusters_found,
        "sweep_done_s": _finite_or_none(result.sweep_done_s),
        "ended_s": round(result.ended_s, 3),
        "spots": [{"lat": ll[0], "lon": ll[1], "users": s.users, "drone": s.drone,
                   "t": round(s.t_s, 3)} for s, ll in zip(result.spots, spot_pos, strict=True)],
        "encounters": result.encounters,
        "skipped_encounters": result.skipped_encounters,
        "max_speed_m_s": round(result.max_speed_m_s, 3),
        "min_separation_m": _finite_or_none(result.min_separation_m),
    }
    if users is not None:
        out["users"] = users.size
        out["clusters"] = int(len(users.clusters_m))
    if full_knowledge_served is not None:
        out["full_knowledge_served"] = int(full_knowledge_served)
    return out


def tracks_csv_text(result: SimulationResult, frame: LocalFrame) -> str:
    """``t,drone,lat,lon`` for every sample of every drone (drones numbered from 1)."""
    m, n, _ = result.tracks_m.shape
    buf = io.StringIO()
    buf.write("t,drone,lat,lon\n")
    if m == 0:
        return buf.getvalue()
    flat = result.tracks_m.reshape(-1, 2)
    lat, lon = frame.to_geodetic(flat[:, 0], flat[:, 1])
    t = np.repeat(result.tracks_t_s, n)
    drone = np.tile(np.arange(1, n + 1), m)
    rows = np.column_stack([t, drone, lat, lon])
    np.savetxt(buf, rows, fmt=["%.1f", "%d", "%.7f", "%.7f"], delimiter=",")
    return buf.getvalue()


def users_csv_text(users: UserField) -> str:
    """A users CSV (header ``lat,lon``) that :func:`sitl_mock.user_field.load_users_csv` reads."""
    buf = io.StringIO()
    buf.write("lat,lon\n")
    lat, lon = users.users_deg()
    if len(lat):
        np.savetxt(buf, np.column_stack([lat, lon]), fmt="%.7f", delimiter=",")
    return buf.getvalue()


def write_result_json(path: Path, result: SimulationResult, frame: LocalFrame, *,
                      users: UserField | None = None,
                      full_knowledge_served: int | None = None) -> dict[str, Any]:
    """Write ``result.json``; return its content (for the report)."""
    data = result_dict(result, frame, users=users, full_knowledge_served=full_knowledge_served)
    Path(path).write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    return data


def write_tracks_csv(path: Path, result: SimulationResult, frame: LocalFrame) -> None:
    Path(path).write_text(tracks_csv_text(result, frame), encoding="utf-8")


def write_users_csv(path: Path, users: UserField) -> None:
    Path(path).write_text(users_csv_text(users), encoding="utf-8")
