"""Sweep and search against the paper's baselines on generated fields (issue 10, item 5).

    .venv/bin/python benchmarks/bench_search_fields.py [--fields 300] [--workers 2] [--json F]
    .venv/bin/python benchmarks/bench_search_fields.py --seed S   # one field, in detail
    .venv/bin/python benchmarks/bench_search_fields.py --split auto --arc side  # past the paper

What one field costs (:func:`measure_field`, a top-level function of picklable arguments, run on
``--workers`` processes):

1. the field: :func:`sitl_mock.field_generator.generate_field` of its seed on
   ``configs/table2-5clusters.toml`` (R_d 500 m, 10 m/s, Table 2's cluster density), its fleet
   plan and T_lb = A / (n 2 R_d v);
2. the full-knowledge bound: :func:`mission.deployment.best_placement` of n disks knowing every
   user, its users counted by :func:`mission.deployment.served_users` (as the campaign does);
3. sweep and search flown first, with room to finish (:data:`MAX_LIMIT_LB` T_lb; the simulator
   stops once every drone is deployed); the field's time limit is then 3 T_lb, or longer if
   sweep and search needed longer to deploy; random and attractive search are flown to it;
4. per run: served / bound at 1.0, 1.25, 1.5 T_lb and at the limit, the first time at 99 % of
   the bound (over T_lb; never = inf), the closest two drones came
   (``SimulationResult.min_separation_m``) and the recount: every timeline point's deployment
   counted again with ``served_users`` against the simulator's ``served``;
5. against each baseline: whether sweep and search is ahead from T_lb on (never behind at a
   10 s grid point from T_lb to the limit and strictly ahead at one at least) and the
   crossover (:func:`sitl_mock.campaign.crossover_s`: the grid time after which it is strictly
   ahead at every point, over T_lb);
6. the sweep's coverage, which the simulator does not measure: a 50 m grid of each drone's
   sub-area against that drone's sampled track up to the end of its own sweep (its first phase
   after sweep / arc / return), a point covered within R_d (+0.5 m of rounding); and the whole
   area against every drone's sweep track together.

Prints markdown: the distributions, the issue's targets as PASS / FAIL lines, coverage,
separation, recount, breakdowns by kind, shape, shares, launch and fleet size, and the ten worst
seeds (re-run one with ``--seed``). ``--json`` writes every per-field number (null: never).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import resource
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from scipy.spatial import cKDTree

from gcs.config_io import load_scenario
from mission.config import ARCS, SPLITS, ScenarioConfig
from mission.deployment import best_placement, served_users
from mission.plan import FleetPlan
from sitl_mock.campaign import (
    BASELINES,
    LOWER_BOUND_MULTIPLES,
    PAPER_ALGORITHMS,
    REACH_FRACTION,
    crossover_s,
    first_reach_s,
    served_on_grid,
    time_grid,
)
from sitl_mock.field_generator import KINDS, GeneratedField, generate_field
from sitl_mock.simulator import TIMELINE_PERIOD_S, SimulationResult, fleet_plan, simulate

log = logging.getLogger("bench_search_fields")

ROOT = Path(__file__).resolve().parents[1]
BASE_CONFIG = ROOT / "configs" / "table2-5clusters.toml"
MARKS = LOWER_BOUND_MULTIPLES  # 1.0, 1.25, 1.5 T_lb
LIMIT_LB = 3.0
MAX_LIMIT_LB = 8.0
FOUND_SO_FAR = {"sweep-search": "union"}
"""How each algorithm's deployment found so far is chosen (``simulate(found_so_far=...)``):
sweep and search's control center refits the samples (:mod:`mission.deployment_so_far`); the
baselines keep the paper's, their best reported spots."""
"""Sweep and search is given this many T_lb to deploy (unequal shares and a launch at a vertex
take it past 3 T_lb); a run still flying then is reported unfinished."""
COVERAGE_GRID_M = 50.0
COVERAGE_TOLERANCE_M = 0.5  # the grid and the sampled track's rounding, as bench_nofly
SWEEPING_PHASES = ("sweep", "arc", "return")
WALL_TARGET_S = 600.0

# the targets
T99_MEDIAN_LB = 1.15
BY_1_5_SHARE = 0.95
AT_END_SHARE = 0.99
AHEAD_SHARE = 0.90


@dataclass(frozen=True, kw_only=True)
class RunOutcome:
    """One algorithm flown on one field."""

    algorithm: str
    ratio_at: tuple[float, ...]  # served / bound at MARKS x T_lb
    end_ratio: float  # at the field's time limit
    t99_lb: float  # first time at >= 99 % of the bound, over T_lb (inf: never)
    sweep_done_s: float | None
    ended_s: float
    min_separation_m: float
    timeline_points: int
    recount_mismatches: int  # timeline points whose served differs from the recount
    served: tuple[int, ...]  # on the 10 s grid from 0 to the field's time limit
    searches: int = 0  # encounters searched (sweep and search)
    second_round: bool = False  # the drones' counts sent the fleet to better spots


@dataclass(frozen=True, kw_only=True)
class FieldOutcome:
    seed: int
    kind: str
    shape: str
    shares: str
    launch: str
    drones: int
    description: str
    area_m2: float
    t_lb_s: float
    plan_lb: float  # the longest drone's launch transit + planned sweep at cruise, over T_lb
    time_limit_s: float
    sweep_unfinished: bool  # sweep and search not deployed within MAX_LIMIT_LB T_lb
    users: int
    bound: int
    clusters: int
    clusters_requested: int
    runs: tuple[RunOutcome, ...]
    ahead: dict[str, bool]  # baseline -> never behind from T_lb on, strictly ahead once
    crossover_lb: dict[str, float]  # baseline -> crossover over T_lb (inf: never)
    coverage_share: tuple[float, ...]  # per drone: its sub-area within R_d of its sweep
    coverage_worst_m: tuple[float, ...]  # per drone: farthest grid point from its sweep
    fleet_coverage_share: float  # the area within R_d of some drone's sweep
    d_safe_m: float
    wall_s: float

    def run(self, algorithm: str) -> RunOutcome:
        return next(r for r in self.runs if r.algorithm == algorithm)


# --- one field ---------------------------------------------------------------------------------


def recount(result: SimulationResult, users_m: np.ndarray, radius_m: float) -> int:
    """Timeline points whose ``served`` differs from ``served_users`` of their deployment (each
    distinct deployment counted once, every point compared)."""
    counted: dict[tuple[tuple[float, float], ...], int] = {}
    wrong = 0
    for p in result.timeline:
        if p.deployment_m not in counted:
            counted[p.deployment_m] = served_users(
                users_m, np.asarray(p.deployment_m, dtype=float).reshape(-1, 2), radius_m)
        wrong += counted[p.deployment_m] != p.served
    return wrong


def _sweep_end_index(result: SimulationResult, drone: int) -> int:
    """The last track sample of the drone's sweep: its first phase past sweeping, or with
    balanced sweeps (a drone done with its path takes over another's) the last phase past
    sweeping before it deploys."""
    last = len(result.tracks_t_s) - 1
    changes = result.phase_changes[drone] if drone < len(result.phase_changes) else ()
    end: int | None = None
    for t_s, phase in changes:
        if phase in SWEEPING_PHASES:
            end = None
        elif end is None:
            end = min(last, int(round(t_s / result.sample_period_s)))
            if phase != "done":
                break  # deploying, or past the sweep for good
    return last if end is None else end


def _grid_in(poly: Any) -> np.ndarray:
    minx, miny, maxx, maxy = poly.bounds
    h = COVERAGE_GRID_M
    gx, gy = np.meshgrid(np.arange(minx + h / 2, maxx, h), np.arange(miny + h / 2, maxy, h))
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    return pts[shapely.contains_xy(poly, pts[:, 0], pts[:, 1])]


def sweep_coverage(result: SimulationResult, plan: FleetPlan
                   ) -> tuple[list[float], list[float], float]:
    """Per drone: the share of its sub-area's grid within R_d of its sweep track (with the
    tracks of the drones that took over the end of its path, balanced sweeps), and the
    farthest grid point's distance; then the share of the whole area's grid within R_d of
    any drone's sweep track."""
    radius = plan.coverage_radius_m + COVERAGE_TOLERANCE_M
    tracks = [result.tracks_m[: _sweep_end_index(result, i) + 1, i]
              for i in range(len(plan.drones))]
    helpers: dict[int, set[int]] = {}
    for _, h in result.handovers:
        helpers.setdefault(h.donor, set()).add(h.helper)
    shares, worst = [], []
    for i, d in enumerate(plan.drones):
        grid = _grid_in(d.sub_area.polygon_m)
        if len(grid) == 0:
            shares.append(1.0)
            worst.append(0.0)
            continue
        flown = np.concatenate([tracks[j] for j in sorted({i, *_helped_by(i, helpers)})])
        dist, _ = cKDTree(flown).query(grid)
        shares.append(float(np.mean(dist <= radius)))
        worst.append(float(dist.max()))
    grid = _grid_in(plan.area.polygon_m)
    dist, _ = cKDTree(np.concatenate(tracks)).query(grid)
    return shares, worst, float(np.mean(dist <= radius)) if len(grid) else 1.0


def _helped_by(drone: int, helpers: dict[int, set[int]]) -> set[int]:
    """Every drone that flew part of ``drone``'s path: its helpers, theirs, and so on."""
    out: set[int] = set()
    todo = [drone]
    while todo:
        for h in helpers.get(todo.pop(), ()):
            if h not in out and h != drone:
                out.add(h)
                todo.append(h)
    return out


def _outcome(result: SimulationResult, field: GeneratedField, bound: int, t_lb_s: float,
             limit_s: float, grid_s: np.ndarray, radius_m: float) -> RunOutcome:
    ts = np.array([p.t_s for p in result.timeline])
    served = np.array([p.served for p in result.timeline], dtype=float)
    keep = ts <= limit_s + 1e-9
    hit = first_reach_s(ts[keep], served[keep], REACH_FRACTION * bound)
    denom = max(bound, 1)
    return RunOutcome(
        algorithm=result.algorithm,
        ratio_at=tuple(result.served_at(m * t_lb_s) / denom for m in MARKS),
        end_ratio=result.served_at(limit_s) / denom,
        t99_lb=math.inf if hit is None else hit / t_lb_s,
        sweep_done_s=result.sweep_done_s, ended_s=result.ended_s,
        min_separation_m=result.min_separation_m, timeline_points=len(result.timeline),
        recount_mismatches=recount(result, field.users.users_m, radius_m),
        served=tuple(int(v) for v in served_on_grid(result, grid_s)),
        searches=result.encounters, second_round=result.second_round,
    )


def measure_field(seed: int, base: ScenarioConfig, split: str = "strips") -> FieldOutcome:
    """Generate the field of ``seed``, compute its bound, fly the three algorithms, measure.
    ``split`` is the fleet's (``fleet.split``): the fields are the same either way."""
    start = time.perf_counter()
    f = generate_field(seed, base)
    if split != f.config.fleet.split:
        f = replace(f, config=f.config.with_overrides(fleet={"split": split}))
    plan = fleet_plan(f.config, f.area)
    n, radius = len(plan.drones), plan.coverage_radius_m
    t_lb = f.area.area_m2 / (n * 2.0 * radius * f.config.fleet.speed_m_s)
    users = f.users.users_m
    bound = served_users(users, best_placement(users, n, radius), radius)

    def fly(algorithm: str, limit_s: float) -> SimulationResult:
        # Sweep and search scored by the deployment the control center would choose at each
        # moment from every sample so far; the baselines by their own spots (the paper's).
        return simulate(f.config, f.area, f.users, algorithm=algorithm, seed=seed, plan=plan,
                        time_limit_s=limit_s, found_so_far=FOUND_SO_FAR.get(algorithm, "ranked"))

    results = {"sweep-search": fly("sweep-search", MAX_LIMIT_LB * t_lb)}
    ss = results["sweep-search"]
    deployed = ss.ended_s < ss.time_limit_s - 1e-9
    # the limit: 3 T_lb, or the next timeline point after sweep and search deployed
    limit = max(LIMIT_LB * t_lb,
                math.ceil(ss.ended_s / TIMELINE_PERIOD_S - 1e-9) * TIMELINE_PERIOD_S)
    limit = min(limit, MAX_LIMIT_LB * t_lb)
    for b in BASELINES:
        results[b] = fly(b, limit)
    grid = time_grid(limit)
    runs = tuple(_outcome(results[a], f, bound, t_lb, limit, grid, radius)
                 for a in PAPER_ALGORITHMS)
    by = {r.algorithm: np.array(r.served, dtype=float) for r in runs}
    late = grid >= t_lb - 1e-9
    ahead, cross = {}, {}
    for b in BASELINES:
        diff = by["sweep-search"][late] - by[b][late]
        ahead[b] = bool(len(diff) and diff.min() >= 0 and diff.max() > 0)
        c = crossover_s(grid, by["sweep-search"], by[b])
        cross[b] = math.inf if c is None else c / t_lb
    shares, worst, fleet_share = sweep_coverage(ss, plan)
    # the longest drone's launch transit + planned sweep at cruise: no search, no turn slowing
    planned_s = max(d.path_length_m for d in plan.drones) / f.config.fleet.speed_m_s
    return FieldOutcome(plan_lb=planned_s / t_lb,
        seed=seed, kind=f.kind, shape=f.shape, shares=f.shares, launch=f.launch, drones=n,
        description=f.description, area_m2=f.area.area_m2, t_lb_s=t_lb, time_limit_s=limit,
        sweep_unfinished=not deployed, users=f.users.size, bound=bound,
        clusters=len(f.clusters), clusters_requested=f.clusters_requested, runs=runs,
        ahead=ahead, crossover_lb=cross, coverage_share=tuple(shares),
        coverage_worst_m=tuple(worst), fleet_coverage_share=fleet_share,
        d_safe_m=f.config.avoidance.d_safe_m, wall_s=time.perf_counter() - start,
    )


def measure_fields(seeds: Sequence[int], base: ScenarioConfig, workers: int,
                   on_field: Callable[[int], None] | None = None,
                   split: str = "strips") -> list[FieldOutcome]:
    """Every seed's field, on ``workers`` processes (1: in this one), in seed order."""
    out: list[FieldOutcome] = []
    if workers <= 1:
        for s in seeds:
            out.append(measure_field(s, base, split))
            if on_field is not None:
                on_field(len(out))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(measure_field, s, base, split) for s in seeds]
            for fut in as_completed(futures):
                out.append(fut.result())
                if on_field is not None:
                    on_field(len(out))
    return sorted(out, key=lambda o: o.seed)


# --- the report --------------------------------------------------------------------------------


def percentile(values: Sequence[float], q: float) -> float:
    """Linear-interpolated percentile that keeps inf (never) as inf instead of nan."""
    v = np.sort(np.asarray(values, dtype=float))
    if len(v) == 0:
        return math.nan
    pos = q / 100.0 * (len(v) - 1)
    lo, hi = math.floor(pos), math.ceil(pos)
    frac = pos - lo
    if frac == 0 or v[lo] == v[hi]:
        return float(v[lo])
    return float(v[lo] + (v[hi] - v[lo]) * frac)  # inf if v[hi] is inf


def _num(x: float, digits: int = 3) -> str:
    return "never" if math.isinf(x) else f"{x:.{digits}f}"


def _low(values: Sequence[float]) -> str:
    """median / 5th percentile / worst, where lower is worse."""
    return f"{_num(percentile(values, 50))} / {_num(percentile(values, 5))} / {_num(min(values))}"


def _high(values: Sequence[float]) -> str:
    """median / 95th percentile / worst, where higher is worse."""
    return (f"{_num(percentile(values, 50), 2)} / {_num(percentile(values, 95), 2)} / "
            f"{_num(max(values), 2)}")


def _verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def _reach(o: FieldOutcome, i: int | None) -> bool:
    r = o.run("sweep-search")
    return (r.end_ratio if i is None else r.ratio_at[i]) >= REACH_FRACTION


def _breakdown(outcomes: Sequence[FieldOutcome], key: Callable[[FieldOutcome], str],
               title: str) -> list[str]:
    lines = [f"| {title} | fields | t99 / T_lb median | >= 0.99 at 1.5 T_lb | >= 0.99 at end "
             "| ahead of both | 1.5 T_lb worst | end worst | coverage < 100 % | worst seed |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    groups: dict[str, list[FieldOutcome]] = {}
    for o in outcomes:
        groups.setdefault(key(o), []).append(o)
    for name in sorted(groups, key=lambda g: (len(g), g)):
        g = groups[name]
        ss = [o.run("sweep-search") for o in g]
        worst = min(g, key=_badness)
        lines.append(
            f"| {name} | {len(g)} | {_num(percentile([r.t99_lb for r in ss], 50), 2)} "
            f"| {sum(_reach(o, 2) for o in g)} | {sum(_reach(o, None) for o in g)} "
            f"| {sum(all(o.ahead.values()) for o in g)} | {min(r.ratio_at[2] for r in ss):.3f} "
            f"| {min(r.end_ratio for r in ss):.3f} "
            f"| {sum(min(o.coverage_share) < 1.0 for o in g)} | {worst.seed} |")
    return lines


def _targets(outcomes: Sequence[FieldOutcome]) -> tuple[float, float, float, float]:
    """Sweep and search: median time to 99 % over T_lb, and the shares of fields at >= 0.99 by
    1.5 T_lb, at >= 0.99 at the end, and ahead of both baselines from T_lb on."""
    n = len(outcomes)
    return (percentile([o.run("sweep-search").t99_lb for o in outcomes], 50),
            sum(_reach(o, 2) for o in outcomes) / n, sum(_reach(o, None) for o in outcomes) / n,
            sum(all(o.ahead.values()) for o in outcomes) / n)


def _badness(o: FieldOutcome) -> tuple[float, float, float]:
    r = o.run("sweep-search")
    return (r.end_ratio, r.ratio_at[2], -r.t99_lb)


def report(outcomes: Sequence[FieldOutcome], *, wall_s: float, cpu_s: float,
           workers: int) -> list[str]:
    n = len(outcomes)
    lines = [f"# Sweep and search on {n} generated fields", "",
             f"{n} fields x 3 algorithms on {workers} worker(s): wall {wall_s:.1f} s "
             f"({n / wall_s:.2f} fields/s), CPU {cpu_s:.1f} s; "
             f"{_verdict(wall_s < WALL_TARGET_S)} wall under {WALL_TARGET_S:.0f} s", ""]
    t_lb = [o.t_lb_s for o in outcomes]
    limits = [o.time_limit_s / o.t_lb_s for o in outcomes]
    lines += [f"T_lb {min(t_lb):.0f}-{max(t_lb):.0f} s (median {percentile(t_lb, 50):.0f}); "
              f"time limit / T_lb median {percentile(limits, 50):.2f}, max {max(limits):.2f} "
              f"(3 T_lb, or longer until sweep and search deployed); sweep and search not "
              f"deployed within {MAX_LIMIT_LB:g} T_lb: {sum(o.sweep_unfinished for o in outcomes)}"
              f"; clusters dropped by the generator: "
              f"{sum(o.clusters_requested - o.clusters for o in outcomes)}", ""]

    lines += ["Ratio = served / full-knowledge bound: median / 5th percentile / worst; time to "
              "99 % over T_lb: median / 95th percentile / worst (never = inf).", "",
              "| algorithm | " + " | ".join(f"{m:g} T_lb" for m in MARKS)
              + " | end | time to 99 % / T_lb |",
              "|---|" + "---|" * (len(MARKS) + 2)]
    for a in PAPER_ALGORITHMS:
        rs = [o.run(a) for o in outcomes]
        cols = [_low([r.ratio_at[i] for r in rs]) for i in range(len(MARKS))]
        lines.append(f"| {a} | {' | '.join(cols)} | {_low([r.end_ratio for r in rs])} "
                     f"| {_high([r.t99_lb for r in rs])} |")

    clustered = [o for o in outcomes if o.clusters > 0]
    t = _targets(outcomes)
    tc = _targets(clustered) if clustered else t
    only = f"; the {len(clustered)} fields with clusters:"
    lines += ["", "## The issue's targets (sweep and search)", "",
              f"- {_verdict(t[0] <= T99_MEDIAN_LB)} median time to 99 % <= "
              f"{T99_MEDIAN_LB} T_lb: {_num(t[0], 3)} T_lb{only} {_num(tc[0], 3)} T_lb",
              f"- {_verdict(t[1] >= BY_1_5_SHARE)} >= 0.99 by 1.5 T_lb on >= "
              f"{BY_1_5_SHARE:.0%} of fields: {t[1]:.1%}{only} {tc[1]:.1%}",
              f"- {_verdict(t[2] >= AT_END_SHARE)} >= 0.99 at the end on >= "
              f"{AT_END_SHARE:.0%} of fields: {t[2]:.1%}{only} {tc[2]:.1%}",
              f"- {_verdict(t[3] >= AHEAD_SHARE)} ahead of random and attractive from "
              f"T_lb on on >= {AHEAD_SHARE:.0%} of fields: {t[3]:.1%}{only} {tc[3]:.1%} "
              "(ahead: never behind at a 10 s point from T_lb to the end, strictly ahead at "
              "one at least)"]
    for b in BASELINES:
        share = sum(o.ahead[b] for o in outcomes) / n
        ties = sum(all(x == y for x, y in zip(o.run("sweep-search").served, o.run(b).served,
                                               strict=True)) for o in outcomes)
        lines.append(f"  - ahead of {b}: {share:.1%} ({ties} fields tied throughout)")
    lines += ["", "Crossover (the grid time from which sweep and search is strictly ahead at "
              "every later point), over T_lb: median / 95th percentile / worst, and never:", ""]
    for b in BASELINES:
        c = [o.crossover_lb[b] for o in outcomes]
        lines.append(f"- vs {b}: {_high(c)}; never {sum(math.isinf(x) for x in c)}")

    planned = [o.plan_lb for o in outcomes]
    done = [(o.run("sweep-search").sweep_done_s or math.inf) / o.t_lb_s for o in outcomes]
    lines += ["", "## What the plan allows (sweep and search)", "",
              f"- the longest drone's launch transit + planned sweep at cruise, no search, over "
              f"T_lb: {_high(planned)}; <= {T99_MEDIAN_LB} T_lb on "
              f"{sum(x <= T99_MEDIAN_LB for x in planned) / n:.1%} of fields, <= 1.5 T_lb on "
              f"{sum(x <= 1.5 for x in planned) / n:.1%}",
              f"- the sweep's end (every drone done, searches and balancing included), over "
              f"T_lb: {_high(done)}; <= 1.5 T_lb on {sum(x <= 1.5 for x in done) / n:.1%}"]

    cov = [min(o.coverage_share) for o in outcomes]
    far = max(max(o.coverage_worst_m) for o in outcomes)
    far_o = max(outcomes, key=lambda o: max(o.coverage_worst_m))
    fleet = [o.fleet_coverage_share for o in outcomes]
    lines += ["", "## Checks", "",
              f"- sweep coverage (each drone's sub-area within R_d of its own sweep, "
              f"{COVERAGE_GRID_M:g} m grid): worst drone {min(cov):.4%}, fields with a drone "
              f"below 100 %: {sum(c < 1.0 for c in cov)}; farthest grid point "
              f"{far:.1f} m (seed {far_o.seed}); whole area by the fleet's sweeps: worst "
              f"{min(fleet):.4%}, below 100 %: {sum(c < 1.0 for c in fleet)}"]
    for a in PAPER_ALGORITHMS:
        closest = min(outcomes, key=lambda o: o.run(a).min_separation_m)
        below = sum(o.run(a).min_separation_m < o.d_safe_m for o in outcomes)
        m = closest.run(a).min_separation_m
        # inf: never level with another drone (min_separation_m counts only pairs less than a
        # vertical separation apart)
        where = "never level (inf)" if math.isinf(m) else f"{m:.1f} m (seed {closest.seed})"
        lines.append(f"- closest two drones en route, {a}: {where}, fields below d_safe "
                     f"{closest.d_safe_m:g} m: {below}")
    points = sum(r.timeline_points for o in outcomes for r in o.runs)
    wrong = sum(r.recount_mismatches for o in outcomes for r in o.runs)
    lines.append(f"- recount of served (served_users of every timeline point's deployment): "
                 f"{points} points, {wrong} mismatches ({_verdict(wrong == 0)})")
    searches = [o.run("sweep-search").searches for o in outcomes]
    more = sum(o.run("sweep-search").searches > o.clusters for o in outcomes)
    lines.append(f"- searches flown by sweep and search: {sum(searches)} for "
                 f"{sum(o.clusters for o in outcomes)} clusters; fields with more searches "
                 f"than clusters: {more}")
    lines.append(f"- deployments moved by their second round (mission.verification): "
                 f"{sum(o.run('sweep-search').second_round for o in outcomes)} fields")

    lines += [""]
    for title, key in (("kind", lambda o: o.kind), ("shape", lambda o: o.shape),
                       ("shares", lambda o: o.shares), ("launch", lambda o: o.launch),
                       ("drones", lambda o: str(o.drones))):
        lines += [f"## By {title} (sweep and search)", "", *_breakdown(outcomes, key, title), ""]

    lines += ["## The ten worst fields (sweep and search; by ratio at the end, then at 1.5 T_lb)",
              "", "| seed | 1.0 | 1.25 | 1.5 | end | t99 / T_lb | ahead r / a | field |",
              "|---|---|---|---|---|---|---|---|"]
    for o in sorted(outcomes, key=_badness)[:10]:
        r = o.run("sweep-search")
        ahead = "/".join("yes" if o.ahead[b] else "no" for b in BASELINES)
        lines.append(f"| {o.seed} | {' | '.join(f'{x:.3f}' for x in r.ratio_at)} "
                     f"| {r.end_ratio:.3f} | {_num(r.t99_lb, 2)} | {ahead} | {o.description} |")
    lines += ["", "Re-run one: `.venv/bin/python benchmarks/bench_search_fields.py --seed S`"]
    return lines


def detail(o: FieldOutcome) -> list[str]:
    """One field, every number."""
    lines = [f"seed {o.seed}: {o.description}",
             f"area {o.area_m2 / 1e6:.2f} km^2, T_lb {o.t_lb_s:.0f} s, time limit "
             f"{o.time_limit_s:.0f} s ({o.time_limit_s / o.t_lb_s:.2f} T_lb), users {o.users}, "
             f"bound {o.bound}, clusters {o.clusters} of {o.clusters_requested}", "",
             "| algorithm | " + " | ".join(f"{m:g} T_lb" for m in MARKS)
             + " | end | t99 / T_lb | sweep done s | ended s | closest m | recount mismatches |",
             "|---|" + "---|" * (len(MARKS) + 6)]
    for r in o.runs:
        done = "-" if r.sweep_done_s is None else f"{r.sweep_done_s:.0f}"
        lines.append(f"| {r.algorithm} | {' | '.join(f'{x:.4f}' for x in r.ratio_at)} "
                     f"| {r.end_ratio:.4f} | {_num(r.t99_lb, 3)} | {done} | {r.ended_s:.0f} "
                     f"| {r.min_separation_m:.1f} | {r.recount_mismatches} of "
                     f"{r.timeline_points} |")
    lines.append("")
    for b in BASELINES:
        c = o.crossover_lb[b]
        lines.append(f"vs {b}: ahead from T_lb on: {'yes' if o.ahead[b] else 'no'}, crossover "
                     + ("never" if math.isinf(c) else f"{c:.3f} T_lb"))
    lines.append("sweep coverage per drone (share, farthest m): " + ", ".join(
        f"{s:.4%} {w:.1f}" for s, w in zip(o.coverage_share, o.coverage_worst_m, strict=True))
        + f"; whole area {o.fleet_coverage_share:.4%}")
    lines.append(f"field wall time {o.wall_s:.1f} s")
    return lines


def _jsonable(x: Any) -> Any:
    if isinstance(x, float) and math.isinf(x):
        return None  # never
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return x


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fields", type=int, default=300, help="seeds 0 .. N-1 (default 300)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", type=Path, help="write every per-field number here")
    parser.add_argument("--seed", type=int, help="run one field and print its details")
    parser.add_argument("--config", type=Path, default=BASE_CONFIG,
                        help="base scenario (radio, speed, densities)")
    parser.add_argument("--split", choices=SPLITS, default="strips",
                        help="how the fleet shares each area (fleet.split; default strips)")
    parser.add_argument("--arc", choices=ARCS, default="half",
                        help="the search at an encounter (search.arc; default half)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    base = load_scenario(args.config).with_overrides(search={"arc": args.arc})
    if args.seed is not None:
        outcomes = [measure_field(args.seed, base, args.split)]
        print("\n".join(detail(outcomes[0])))
        wall = outcomes[0].wall_s
        cpu = resource.getrusage(resource.RUSAGE_SELF).ru_utime
    else:
        seeds = list(range(args.fields))
        start = time.perf_counter()

        def progress(done: int) -> None:
            if done % 25 == 0 or done == len(seeds):
                log.info("%d/%d fields, %.0f s", done, len(seeds), time.perf_counter() - start)

        outcomes = measure_fields(seeds, base, args.workers, progress, args.split)
        wall = time.perf_counter() - start
        usage = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
        cpu = sum(u.ru_utime + u.ru_stime for u in usage)
        print("\n".join(report(outcomes, wall_s=wall, cpu_s=cpu, workers=args.workers)))
    if args.json is not None:
        doc = {"config": str(args.config), "split": args.split, "arc": args.arc,
               "kinds": list(KINDS),
               "marks_lb": list(MARKS), "timeline_period_s": TIMELINE_PERIOD_S,
               "wall_s": wall, "cpu_s": cpu, "workers": args.workers,
               "fields": [asdict(o) for o in outcomes]}
        args.json.write_text(json.dumps(_jsonable(doc), indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
