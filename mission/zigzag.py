"""Zigzag sweep path of seed section 3.1 (Fig. 4) with a coverage guarantee.

Lanes run parallel to the sweep direction. The first and last lane lie ``inset_m`` (= R_d)
inside the border, the others are evenly spaced at most ``spacing_m`` (2 R_d by default) apart,
so no more than ceil((width - 2 inset) / spacing) + 1 lanes (= ceil(width / 2 R_d) with the
defaults). Each lane owns the band of heights halfway to its neighbours (or to the border) and
its ends reach far enough that the disk of radius R_d swept along it covers every point of the
polygon in its band, including corners cut by slanted edges: every point of the polygon is then
within R_d of the path, provided ``spacing_m <= 2 R_d`` and ``inset_m <= R_d``.
"""

from __future__ import annotations

import math

import numpy as np
from shapely.geometry import Polygon

from mission.decomposition import Chains, chains, from_uv

Point = tuple[float, float]
Lane = tuple[Point, Point]  # (start, end), start -> end along +u (the lane direction)


def lane_offsets(ch: Chains, spacing_m: float, inset_m: float) -> list[float]:
    """Heights v of the lanes: first and last ``inset_m`` inside, evenly spread in between."""
    if not spacing_m > 0 or not inset_m >= 0:
        raise ValueError(f"spacing_m must be > 0 and inset_m >= 0, got {spacing_m}, {inset_m}")
    width = ch.v_max - ch.v_min
    if width <= 2.0 * inset_m + 1e-9:
        return [0.5 * (ch.v_min + ch.v_max)]
    n = math.ceil((width - 2.0 * inset_m) / spacing_m - 1e-9) + 1
    return [float(v) for v in np.linspace(ch.v_min + inset_m, ch.v_max - inset_m, n)]


def _band_points(
    chain_u: np.ndarray, chain_v: np.ndarray, v_lo: float, v_hi: float
) -> tuple[np.ndarray, np.ndarray]:
    """The chain's vertices inside [v_lo, v_hi] plus its crossings of both limits."""
    mid = (chain_v > v_lo) & (chain_v < v_hi)
    u = np.concatenate([np.interp([v_lo, v_hi], chain_v, chain_u), chain_u[mid]])
    v = np.concatenate([[v_lo, v_hi], chain_v[mid]])
    return u, v


def lanes(
    polygon_m: Polygon,
    direction_rad: float,
    spacing_m: float,
    inset_m: float,
    *,
    coverage_radius_m: float | None = None,
) -> list[Lane]:
    """The sweep lanes, lowest first along the normal, each as (start, end) along +direction.

    ``coverage_radius_m`` (default ``inset_m``) is R_d. A lane's end is the smallest u with
    every polygon point of its band that lies beyond the end within R_d of the end point:
    max over the band's right-chain vertices q of u_q - sqrt(R_d^2 - (v_q - v_lane)^2), the
    maximum of a convex function over a convex region being at a vertex. Same for the start.
    """
    radius = inset_m if coverage_radius_m is None else coverage_radius_m
    ch = chains(polygon_m, direction_rad)
    offsets = lane_offsets(ch, spacing_m, inset_m)
    bounds = [ch.v_min, *[0.5 * (a + b) for a, b in zip(offsets, offsets[1:], strict=False)],
              ch.v_max]
    out: list[Lane] = []
    for k, v_lane in enumerate(offsets):
        v_lo, v_hi = bounds[k], bounds[k + 1]
        ru, rv = _band_points(ch.right_u, ch.right_v, v_lo, v_hi)
        lu, lv = _band_points(ch.left_u, ch.left_v, v_lo, v_hi)
        u_end = float(np.max(ru - np.sqrt(np.maximum(radius**2 - (rv - v_lane) ** 2, 0.0))))
        u_start = float(np.min(lu + np.sqrt(np.maximum(radius**2 - (lv - v_lane) ** 2, 0.0))))
        if u_start > u_end:  # the band is short: one point covers it
            u_start = u_end = 0.5 * (u_start + u_end)
        xy = from_uv(np.array([u_start, u_end]), np.array([v_lane, v_lane]), direction_rad)
        out.append(((float(xy[0, 0]), float(xy[0, 1])), (float(xy[1, 0]), float(xy[1, 1]))))
    return out


def _chain(lane_list: list[Lane], *, reverse_order: bool, first_forward: bool) -> list[Point]:
    ordered = lane_list[::-1] if reverse_order else lane_list
    path: list[Point] = []
    for k, (start, end) in enumerate(ordered):
        forward = first_forward if k % 2 == 0 else not first_forward
        for p in (start, end) if forward else (end, start):
            if not path or p != path[-1]:
                path.append(p)
    return path


def zigzag(
    polygon_m: Polygon,
    direction_rad: float,
    spacing_m: float,
    inset_m: float,
    *,
    start_near_m: Point | None = None,
    coverage_radius_m: float | None = None,
) -> tuple[Point, ...]:
    """The zigzag through :func:`lanes`, alternating direction lane by lane (seed Fig. 4).

    Of the four possible starts (lowest or highest lane, either end) the one nearest to
    ``start_near_m`` is taken (the launch point); without it, the lowest lane's start. A lane
    that shrank to one point contributes one waypoint.
    """
    lane_list = lanes(polygon_m, direction_rad, spacing_m, inset_m,
                      coverage_radius_m=coverage_radius_m)
    options = zigzag_options(lane_list)
    if start_near_m is None:
        best = options[0]
    else:
        sx, sy = start_near_m
        best = min(options, key=lambda path: math.hypot(path[0][0] - sx, path[0][1] - sy))
    return tuple(best)


def zigzag_options(lane_list: list[Lane]) -> list[list[Point]]:
    """The zigzag through ``lane_list`` from each of its four corners: the lowest lane's start
    first, then its end, then the highest lane's start and end."""
    return [_chain(lane_list, reverse_order=rev, first_forward=fwd)
            for rev in (False, True) for fwd in (True, False)]


def path_length_m(path: tuple[Point, ...] | list[Point]) -> float:
    """Length of a polyline."""
    return float(sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(path, path[1:],
                                                                           strict=False)))


def lane_groups(path: tuple[Point, ...] | list[Point], direction_rad: float,
                tol_m: float = 1e-6) -> list[list[int]]:
    """Indices of a zigzag's waypoints grouped lane by lane (consecutive points at one height)."""
    s, c = math.sin(direction_rad), math.cos(direction_rad)
    groups: list[list[int]] = []
    last_v = math.nan
    for i, (x, y) in enumerate(path):
        v = -x * s + y * c
        if groups and abs(v - last_v) <= tol_m:
            groups[-1].append(i)
        else:
            groups.append([i])
            last_v = v
    return groups
