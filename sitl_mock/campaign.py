"""Experiment campaigns: seeds x algorithms x scenarios on the fast simulator (seed section 4,
Fig. 10/11), run on local processes or a Dask distributed cluster, and their aggregation.

The unit of work is one *field*: a scenario and a seed. Its worker draws the user field
(:func:`sitl_mock.user_field.generate_user_field` with the seed), computes the full-knowledge
bound (:func:`mission.deployment.best_placement` of n disks knowing every user) once, and runs
every algorithm on that same field, so the algorithms are compared on identical users.

Each run is reduced to two curves on a common time grid (every ``timeline_period_s`` from 0 to
the time limit):

- ``served``: users served by the deployment *found* so far (the simulator's timeline, the
  quantity of Fig. 10/11);
- ``served_in_place``: users within R_d of the drones where they actually are at that time
  (what the people on the ground get; differs from ``served`` while the drones still search).

The sweep lower bound is A / (n * 2 R_d * v) (2000 s for Table 2). Aggregates: the mean and the
10-90 % band per algorithm, the served count and its ratio to the full-knowledge bound at chosen
multiples of the lower bound, the time to reach 99 % of the bound, the served ratio at the end of
each sweep and the crossover time after which sweep and search beats each baseline (mean curves)
at every later time.

Workers get plain picklable arguments (frozen configs, the operating area) and are top-level
functions, so the same :func:`run_field` runs in a :class:`~concurrent.futures.ProcessPoolExecutor`
or on a Dask worker.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from mission.area import OperatingArea
from mission.config import ScenarioConfig
from mission.deployment import best_placement, served_users
from mission.errors import InvalidConfig
from mission.strategies import ALGORITHMS
from mission.strategies.variants import SWEEP_VARIANTS
from sitl_mock.simulator import TIMELINE_PERIOD_S, SimulationResult, fleet_plan, simulate
from sitl_mock.user_field import UserField, generate_user_field

log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

PAPER_ALGORITHMS = ALGORITHMS
"""The seed's three: sweep-search, random, attractive."""
ALL_ALGORITHMS = (*ALGORITHMS, *SWEEP_VARIANTS)
SWEEP_FAMILY = ("sweep-search", *SWEEP_VARIANTS)
BASELINES = ("random", "attractive")
STARTS = ("launch", "strips")
"""``launch``: the fleet starts at the launch point (as ``simulate`` does); ``strips``: each drone
starts at the first waypoint of its own sweep (what the sweep lower bound assumes)."""
LOWER_BOUND_MULTIPLES = (1.0, 1.25, 1.5)
REACH_FRACTION = 0.99
BAND = (10.0, 90.0)  # percentiles of the spread band


@dataclass(frozen=True, kw_only=True)
class CampaignScenario:
    """One scenario of a campaign: a config (users drawn from its generator) and its area."""

    name: str
    config: ScenarioConfig
    area: OperatingArea
    start: str = "launch"

    def __post_init__(self) -> None:
        if self.start not in STARTS:
            raise InvalidConfig("--start", f"unknown start {self.start!r}",
                                f"use one of {', '.join(STARTS)}")

    @property
    def coverage_radius_m(self) -> float:
        return fleet_plan(self.config, self.area).coverage_radius_m

    def sweep_lower_bound_s(self) -> float:
        """A / (n * 2 R_d * v): the whole area swept by n lanes of width 2 R_d at speed v."""
        f = self.config.fleet
        return self.area.area_m2 / (f.drones * 2.0 * self.coverage_radius_m * f.speed_m_s)


@dataclass(frozen=True, kw_only=True)
class FieldTask:
    """The work of one worker call: every algorithm on one scenario's field for one seed."""

    scenario: CampaignScenario
    seed: int
    algorithms: tuple[str, ...]
    time_limit_s: float
    timeline_period_s: float = TIMELINE_PERIOD_S


@dataclass(frozen=True, kw_only=True, eq=False)
class RunRecord:
    """One simulated run reduced to what the campaign aggregates."""

    scenario: str
    algorithm: str
    seed: int
    served: FloatArray  # (T,) deployment found so far, on the campaign's time grid
    served_in_place: FloatArray  # (T,) users within R_d of the drones where they are
    sweep_done_s: float | None
    simulated_s: float
    wall_s: float
    max_speed_m_s: float
    min_separation_m: float
    clusters_found: int


@dataclass(frozen=True, kw_only=True, eq=False)
class FieldRecord:
    scenario: str
    seed: int
    users: int
    oracle_served: int  # the full-knowledge bound for this field
    runs: tuple[RunRecord, ...]
    wall_s: float


def time_grid(time_limit_s: float, period_s: float = TIMELINE_PERIOD_S) -> FloatArray:
    """0, period, 2 period, .. up to the time limit (inclusive)."""
    return period_s * np.arange(math.floor(time_limit_s / period_s + 1e-9) + 1, dtype=float)


def served_on_grid(result: SimulationResult, grid_s: FloatArray) -> FloatArray:
    """The timeline's served count at each grid time (the last point at or before it)."""
    t = np.array([p.t_s for p in result.timeline])
    n = np.array([p.served for p in result.timeline], dtype=float)
    if len(t) == 0:
        return np.zeros(len(grid_s))
    idx = np.searchsorted(t, grid_s + 1e-9, side="right") - 1
    return np.where(idx >= 0, n[np.clip(idx, 0, None)], 0.0)


def served_in_place_on_grid(result: SimulationResult, users: UserField,
                            grid_s: FloatArray) -> FloatArray:
    """Users within R_d of at least one drone's actual position at each grid time (after the run
    ended early, the drones stay where they are)."""
    if users.size == 0 or len(result.tracks_t_s) == 0:
        return np.zeros(len(grid_s))
    k = np.clip(np.rint(grid_s / result.sample_period_s).astype(int), 0,
                len(result.tracks_t_s) - 1)
    out = np.zeros(len(grid_s))
    tree = users.tree
    radius = result.coverage_radius_m
    last_k, last_n = -1, 0.0
    for g, kk in enumerate(k):
        if kk == last_k:
            out[g] = last_n
            continue
        pos = result.tracks_m[kk]
        d = pos[:, None, :] - pos[None, :, :]
        apart = ((d * d).sum(axis=2) > (2.0 * radius) ** 2) | np.eye(len(pos), dtype=bool)
        if apart.all():  # disjoint disks: the union is the sum of the counts
            n = float(tree.query_ball_point(pos, radius, return_length=True).sum())
        else:
            n = float(len(set().union(*tree.query_ball_point(pos, radius))))
        out[g] = last_n = n
        last_k = kk
    return out


def start_positions(scenario: CampaignScenario) -> list[tuple[float, float]] | None:
    """Per-drone start points for ``scenario.start`` (None: the simulator's launch line)."""
    if scenario.start == "launch":
        return None
    plan = fleet_plan(scenario.config, scenario.area)
    return [d.zigzag_m[0] for d in plan.drones]


def run_field(task: FieldTask) -> FieldRecord:
    """Draw the field of ``task.seed``, compute its full-knowledge bound, run every algorithm.

    A top-level function of picklable arguments: runs in a process pool or on a Dask worker.
    """
    start = time.perf_counter()
    sc = task.scenario
    config = replace(sc.config, seed=task.seed)
    users = generate_user_field(sc.area, config.users, task.seed)
    plan = fleet_plan(config, sc.area)
    radius = plan.coverage_radius_m
    oracle = served_users(users.users_m, best_placement(users.users_m, len(plan.drones), radius),
                          radius)
    grid = time_grid(task.time_limit_s, task.timeline_period_s)
    starts = start_positions(sc)
    runs = []
    for algorithm in task.algorithms:
        t0 = time.perf_counter()
        result = simulate(config, sc.area, users, algorithm=algorithm, seed=task.seed,
                          time_limit_s=task.time_limit_s, plan=plan,
                          timeline_period_s=task.timeline_period_s, start_m=starts)
        wall = time.perf_counter() - t0
        runs.append(RunRecord(
            scenario=sc.name, algorithm=algorithm, seed=task.seed,
            served=served_on_grid(result, grid),
            served_in_place=served_in_place_on_grid(result, users, grid),
            sweep_done_s=result.sweep_done_s, simulated_s=result.ended_s, wall_s=wall,
            max_speed_m_s=result.max_speed_m_s, min_separation_m=result.min_separation_m,
            clusters_found=result.clusters_found,
        ))
    return FieldRecord(scenario=sc.name, seed=task.seed, users=users.size, oracle_served=oracle,
                       runs=tuple(runs), wall_s=time.perf_counter() - start)


def check_algorithms(algorithms: Sequence[str],
                     field_name: str = "--algorithms") -> tuple[str, ...]:
    """The algorithm names, each known and named once."""
    out = tuple(algorithms)
    if not out:
        raise InvalidConfig(field_name, "no algorithm given",
                            f"use some of {', '.join(ALL_ALGORITHMS)}")
    for a in out:
        if a not in ALL_ALGORITHMS:
            raise InvalidConfig(field_name, f"unknown algorithm {a!r}",
                                f"use some of {', '.join(ALL_ALGORITHMS)}")
    if len(set(out)) != len(out):
        raise InvalidConfig(field_name, "an algorithm is named twice", "name each once")
    return out


def campaign_tasks(scenarios: Sequence[CampaignScenario], seeds: Iterable[int],
                   algorithms: Sequence[str], time_limit_s: float | None = None,
                   timeline_period_s: float = TIMELINE_PERIOD_S) -> list[FieldTask]:
    """One task per (scenario, seed); the time limit defaults to each scenario's own."""
    algos = check_algorithms(algorithms)
    seed_list = list(seeds)
    if not scenarios:
        raise InvalidConfig("--scenario", "no scenario given", "give at least one config")
    if not seed_list:
        raise InvalidConfig("--seeds", "no seed given", "give at least one seed")
    if time_limit_s is not None and not (time_limit_s > 0 and math.isfinite(time_limit_s)):
        raise InvalidConfig("--time-limit", f"must be > 0, got {time_limit_s}", "give seconds > 0")
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise InvalidConfig("--scenario", "two scenarios have the same name", "name each once")
    return [FieldTask(scenario=sc, seed=seed, algorithms=algos,
                      time_limit_s=sc.config.time_limit_s if time_limit_s is None else time_limit_s,
                      timeline_period_s=timeline_period_s)
            for sc in scenarios for seed in seed_list]


def _run_tasks(tasks: Sequence[FieldTask], *, workers: int, dask_address: str | None,
               executor: Any, on_field: Callable[[FieldRecord], None] | None,
               dask_timeout_s: float = 10.0) -> list[FieldRecord]:
    done: list[FieldRecord] = []

    def finished(rec: FieldRecord) -> None:
        done.append(rec)
        if on_field is not None:
            on_field(rec)

    if executor is None and dask_address is None and workers <= 1:
        for task in tasks:
            finished(run_field(task))
        return done
    if executor is None and dask_address is not None:
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - dask is a dependency
            raise InvalidConfig("--dask", "dask.distributed is not installed",
                                "pip install 'dask[distributed]'") from exc
        try:
            client = Client(dask_address, timeout=dask_timeout_s)
        except (OSError, TimeoutError) as exc:
            raise InvalidConfig("--dask", f"cannot reach the scheduler at {dask_address} ({exc})",
                                "start one with `dask scheduler` and give its tcp:// address"
                                ) from exc
        try:
            return _run_on_dask(client, tasks, finished, done)
        finally:
            client.close()
    if executor is not None and _is_dask_client(executor):
        return _run_on_dask(executor, tasks, finished, done)
    own = executor is None
    pool: Executor = ProcessPoolExecutor(max_workers=workers) if own else executor
    try:
        futures = [pool.submit(run_field, t) for t in tasks]
        for fut in as_completed(futures):
            finished(fut.result())
    finally:
        if own:
            pool.shutdown(cancel_futures=True)
    return done


def _is_dask_client(obj: Any) -> bool:
    return type(obj).__module__.startswith("distributed") and hasattr(obj, "gather")


def _run_on_dask(client: Any, tasks: Sequence[FieldTask], finished: Callable[[FieldRecord], None],
                 done: list[FieldRecord]) -> list[FieldRecord]:
    from distributed import as_completed as dask_completed

    futures = client.map(run_field, list(tasks), pure=False)
    for fut in dask_completed(futures):
        finished(fut.result())
    return done


def run_campaign(
    scenarios: Sequence[CampaignScenario],
    *,
    seeds: Iterable[int],
    algorithms: Sequence[str] = PAPER_ALGORITHMS,
    time_limit_s: float | None = None,
    timeline_period_s: float = TIMELINE_PERIOD_S,
    workers: int = 2,
    dask_address: str | None = None,
    executor: Any = None,
    on_field: Callable[[FieldRecord], None] | None = None,
    dask_timeout_s: float = 10.0,
) -> CampaignResult:
    """Run every (scenario, seed) field with every algorithm and aggregate.

    ``workers`` local processes (1: in this process), or the Dask scheduler at ``dask_address``
    (``tcp://host:8786``), or an ``executor`` given directly (a concurrent.futures executor or a
    ``distributed.Client``). ``on_field`` is called as each field finishes (progress);
    ``dask_timeout_s`` bounds the wait for the scheduler.
    """
    tasks = campaign_tasks(scenarios, seeds, algorithms, time_limit_s, timeline_period_s)
    start = time.perf_counter()
    fields = _run_tasks(tasks, workers=workers, dask_address=dask_address, executor=executor,
                        on_field=on_field, dask_timeout_s=dask_timeout_s)
    fields.sort(key=lambda f: ([s.name for s in scenarios].index(f.scenario), f.seed))
    return CampaignResult(scenarios=tuple(scenarios), algorithms=tasks[0].algorithms,
                          fields=tuple(fields), wall_s=time.perf_counter() - start,
                          time_limits_s={s.name: t.time_limit_s for s, t in
                                         ((t.scenario, t) for t in tasks)},
                          timeline_period_s=timeline_period_s)


# --- aggregation ---------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class AlgorithmSummary:
    """One algorithm on one scenario, over its seeds."""

    algorithm: str
    runs: int
    served_at: dict[float, float]  # multiple of the lower bound -> mean served
    ratio_at: dict[float, float]  # multiple -> mean of served / bound per seed
    in_place_at: dict[float, float]  # multiple -> mean served in place
    time_to_reach_s: float | None  # mean time to REACH_FRACTION of the bound, over runs reaching
    reached: int  # runs reaching REACH_FRACTION of the bound within the time limit
    end_ratio: float  # mean served / bound at the time limit
    sweep_end_ratio: float | None  # sweep family: mean served / bound when the sweep ended
    sweep_done_s: float | None  # sweep family: mean time the last drone finished its sweep
    sweeps_unfinished: int  # sweep family: runs whose sweep did not end within the time limit
    crossover_s: dict[str, float | None]  # baseline -> crossover (sweep family only)
    max_speed_m_s: float
    min_separation_m: float


@dataclass(frozen=True, kw_only=True)
class ScenarioSummary:
    name: str
    seeds: int
    lower_bound_s: float
    oracle_mean: float
    times_s: FloatArray
    mean: dict[str, FloatArray]
    band: dict[str, tuple[FloatArray, FloatArray]]
    in_place_mean: dict[str, FloatArray]
    algorithms: dict[str, AlgorithmSummary]


def crossover_s(times_s: FloatArray, leader: FloatArray, other: FloatArray) -> float | None:
    """Earliest grid time from which ``leader`` > ``other`` at every later grid time; None if
    the leader is not ahead at the end."""
    ahead = leader > other
    if len(ahead) == 0 or not ahead[-1]:
        return None
    behind = np.flatnonzero(~ahead)
    return float(times_s[0] if len(behind) == 0 else times_s[behind[-1] + 1])


def first_reach_s(times_s: FloatArray, served: FloatArray, target: float) -> float | None:
    hit = np.flatnonzero(served >= target)
    return float(times_s[hit[0]]) if len(hit) else None


@dataclass(frozen=True, kw_only=True, eq=False)
class CampaignResult:
    scenarios: tuple[CampaignScenario, ...]
    algorithms: tuple[str, ...]
    fields: tuple[FieldRecord, ...]
    wall_s: float
    time_limits_s: dict[str, float]
    timeline_period_s: float = TIMELINE_PERIOD_S
    _cache: dict[str, ScenarioSummary] = field(default_factory=dict, repr=False)

    @property
    def runs(self) -> list[RunRecord]:
        return [r for f in self.fields for r in f.runs]

    def times_s(self, scenario: str) -> FloatArray:
        return time_grid(self.time_limits_s[scenario], self.timeline_period_s)

    def matrix(self, scenario: str, algorithm: str, *, in_place: bool = False) -> FloatArray:
        """(seeds, T) curves of one algorithm on one scenario, in seed order."""
        rows = [(r.served_in_place if in_place else r.served)
                for f in self.fields if f.scenario == scenario
                for r in f.runs if r.algorithm == algorithm]
        return np.array(rows, dtype=float).reshape(len(rows), -1)

    def oracle(self, scenario: str) -> FloatArray:
        return np.array([f.oracle_served for f in self.fields if f.scenario == scenario],
                        dtype=float)

    def summary(self, scenario: str) -> ScenarioSummary:
        if scenario in self._cache:
            return self._cache[scenario]
        sc = next(s for s in self.scenarios if s.name == scenario)
        times = self.times_s(scenario)
        bound = sc.sweep_lower_bound_s()
        oracle = self.oracle(scenario)
        mean: dict[str, FloatArray] = {}
        band: dict[str, tuple[FloatArray, FloatArray]] = {}
        in_place: dict[str, FloatArray] = {}
        for a in self.algorithms:
            m = self.matrix(scenario, a)
            mean[a] = m.mean(axis=0)
            band[a] = (np.percentile(m, BAND[0], axis=0), np.percentile(m, BAND[1], axis=0))
            in_place[a] = self.matrix(scenario, a, in_place=True).mean(axis=0)
        algos = {a: self._summarise(scenario, a, times, bound, oracle, mean)
                 for a in self.algorithms}
        out = ScenarioSummary(name=scenario, seeds=len(oracle), lower_bound_s=bound,
                              oracle_mean=float(oracle.mean()), times_s=times, mean=mean,
                              band=band, in_place_mean=in_place, algorithms=algos)
        self._cache[scenario] = out
        return out

    def _summarise(self, scenario: str, algorithm: str, times: FloatArray, bound_s: float,
                   oracle: FloatArray, mean: dict[str, FloatArray]) -> AlgorithmSummary:
        m = self.matrix(scenario, algorithm)
        ip = self.matrix(scenario, algorithm, in_place=True)
        runs = [r for f in self.fields if f.scenario == scenario for r in f.runs
                if r.algorithm == algorithm]
        served_at, ratio_at, in_place_at = {}, {}, {}
        for mult in LOWER_BOUND_MULTIPLES:
            g = int(np.searchsorted(times, mult * bound_s + 1e-9, side="right") - 1)
            g = max(0, min(g, len(times) - 1))
            served_at[mult] = float(m[:, g].mean())
            ratio_at[mult] = float((m[:, g] / oracle).mean())
            in_place_at[mult] = float(ip[:, g].mean())
        reach = [first_reach_s(times, row, REACH_FRACTION * o) for row, o in
                 zip(m, oracle, strict=True)]
        reached = [r for r in reach if r is not None]
        sweep_end_ratio = sweep_done = None
        unfinished = 0
        crossover: dict[str, float | None] = {}
        if algorithm in SWEEP_FAMILY:
            ratios, dones = [], []
            for row, o, r in zip(m, oracle, runs, strict=True):
                t_end = r.sweep_done_s if r.sweep_done_s is not None else times[-1]
                unfinished += r.sweep_done_s is None
                g = int(np.searchsorted(times, t_end - 1e-9, side="left"))
                g = min(g, len(times) - 1)  # the first grid point at or after the sweep's end
                ratios.append(row[g] / o)
                dones.append(t_end)
            sweep_end_ratio = float(np.mean(ratios))
            sweep_done = float(np.mean(dones))
            for b in BASELINES:
                if b in mean:
                    crossover[b] = crossover_s(times, mean[algorithm], mean[b])
        return AlgorithmSummary(
            algorithm=algorithm, runs=len(m), served_at=served_at, ratio_at=ratio_at,
            in_place_at=in_place_at,
            time_to_reach_s=float(np.mean(reached)) if reached else None, reached=len(reached),
            end_ratio=float((m[:, -1] / oracle).mean()), sweep_end_ratio=sweep_end_ratio,
            sweep_done_s=sweep_done, sweeps_unfinished=unfinished, crossover_s=crossover,
            max_speed_m_s=max(r.max_speed_m_s for r in runs),
            min_separation_m=min(r.min_separation_m for r in runs),
        )

    def simulated_seconds_per_wall_second(self) -> float:
        runs = self.runs
        return sum(r.simulated_s for r in runs) / max(sum(r.wall_s for r in runs), 1e-12)
