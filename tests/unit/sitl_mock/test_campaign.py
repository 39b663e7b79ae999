"""Campaign runner: same numbers whatever runs it (in process, process pool, Dask), aggregation
(ratios at multiples of the sweep lower bound, t99, crossover) and the CLI's outputs and errors."""

from __future__ import annotations

import csv
import io
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from mission.area import area_from_config
from mission.config import config_from_dict
from mission.deployment import served_users
from mission.errors import InvalidConfig
from sitl_mock.campaign import (
    CampaignResult,
    CampaignScenario,
    FieldRecord,
    RunRecord,
    campaign_tasks,
    crossover_s,
    first_reach_s,
    run_campaign,
    run_field,
    served_in_place_on_grid,
    served_on_grid,
    time_grid,
)
from sitl_mock.simulator import simulate
from sitl_mock.user_field import generate_user_field
from tests.report_pages import check_page

SMALL = {
    "name": "small", "time_limit_s": 700.0,
    "area": {"centre_deg": [-33.75, 150.70], "width_m": 4000.0, "height_m": 2000.0},
    "fleet": {"drones": 2, "speed_m_s": 10.0},
    "radio": {"coverage_radius_m": 500.0},
    "users": {"clusters": 1},
}


def small_scenario(start: str = "strips", name: str = "small") -> CampaignScenario:
    config = config_from_dict({**SMALL, "name": name})
    return CampaignScenario(name=name, config=config, area=area_from_config(config.area),
                            start=start)


def curves(result: CampaignResult) -> dict[tuple[str, int, str], list[float]]:
    return {(f.scenario, f.seed, r.algorithm): [*r.served.tolist(), *r.served_in_place.tolist(),
                                                 f.oracle_served]
            for f in result.fields for r in f.runs}


@pytest.fixture(scope="module")
def in_process() -> CampaignResult:
    return run_campaign([small_scenario()], seeds=[1, 2],
                        algorithms=("sweep-search", "random", "attractive"), workers=1)


def test_sweep_lower_bound_is_area_over_lane_width_times_speed() -> None:
    # 8 km^2 / (2 drones * 1000 m * 10 m/s) = 400 s
    assert small_scenario().sweep_lower_bound_s() == pytest.approx(400.0)


def test_process_pool_gives_the_same_numbers_as_in_process(in_process: CampaignResult) -> None:
    with ProcessPoolExecutor(max_workers=2) as pool:
        pooled = run_campaign([small_scenario()], seeds=[2, 1],
                              algorithms=("sweep-search", "random", "attractive"),
                              executor=pool)
    assert curves(pooled) == curves(in_process)
    assert [f.seed for f in pooled.fields] == [1, 2]  # sorted back into seed order


def test_local_dask_cluster_gives_the_same_numbers(in_process: CampaignResult) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        on_dask = run_campaign([small_scenario()], seeds=[1, 2],
                               algorithms=("sweep-search", "random", "attractive"),
                               executor=client)
        by_address = run_campaign([small_scenario()], seeds=[1],
                                  algorithms=("sweep-search",),
                                  dask_address=cluster.scheduler_address)
    assert curves(on_dask) == curves(in_process)
    assert curves(by_address) == {k: v for k, v in curves(in_process).items()
                                  if k[1] == 1 and k[2] == "sweep-search"}


def test_unreachable_dask_scheduler_is_a_clear_error() -> None:
    with pytest.raises(InvalidConfig) as err:
        run_campaign([small_scenario()], seeds=[1], algorithms=("random",),
                     dask_address="tcp://127.0.0.1:9", dask_timeout_s=1.0)
    assert err.value.field == "--dask"


def test_every_run_is_compared_with_the_bound_of_its_own_field() -> None:
    sc = small_scenario()
    (task,) = campaign_tasks([sc], [3], ["sweep-search"])
    rec = run_field(task)
    users = generate_user_field(sc.area, sc.config.users, 3)
    assert rec.users == users.size
    # One cluster and 2 drones: the bound serves the whole cluster, at most every user.
    assert 3500 < rec.oracle_served <= users.size
    (run,) = rec.runs
    assert run.served.max() <= rec.oracle_served
    assert run.served[-1] >= 0.99 * rec.oracle_served  # sweep and search found the cluster


@pytest.mark.parametrize("algorithm", ["sweep-search", "random"])
def test_served_on_grid_follows_the_timeline(algorithm: str) -> None:
    sc = small_scenario(start="launch")
    users = generate_user_field(sc.area, sc.config.users, 1)
    result = simulate(sc.config, sc.area, users, algorithm=algorithm, seed=1)
    grid = time_grid(sc.config.time_limit_s)
    got = served_on_grid(result, grid)
    assert got.tolist() == [result.served_at(t) for t in grid]
    in_place = served_in_place_on_grid(result, users, grid)
    want = [served_users(users.users_m, result.tracks_m[min(round(t / result.sample_period_s),
                                                             len(result.tracks_t_s) - 1)], 500.0)
            for t in grid]
    assert in_place.tolist() == want
    assert max(want) > 0


def test_crossover_is_the_start_of_the_last_lead() -> None:
    t = np.arange(6) * 10.0
    assert crossover_s(t, np.array([0, 5, 1, 6, 7, 8.0]), np.array([0, 2, 3, 4, 5, 6.0])) == 30
    assert crossover_s(t, np.array([1, 1, 1, 1, 1, 1.0]), np.zeros(6)) == 0
    assert crossover_s(t, np.array([0, 5, 6, 7, 8, 6.0]), np.array([0, 2, 3, 4, 5, 6.0])) is None
    assert first_reach_s(t, np.array([0, 1, 2, 9, 9, 9.0]), 8.9) == 30
    assert first_reach_s(t, np.zeros(6), 1.0) is None


def _synthetic() -> CampaignResult:
    """Two seeds, bound 100 and 200; times 0..40 s every 10 s; T_lb = 400 s is beyond, so the
    small scenario's grid is used only through the records below."""
    sc = small_scenario()
    grid = time_grid(40.0)
    rows = {
        ("sweep-search", 1): ([0, 10, 99, 100, 100], 20.0),
        ("sweep-search", 2): ([0, 20, 100, 198, 200], 30.0),
        ("random", 1): ([0, 50, 60, 70, 80], None),
        ("random", 2): ([0, 100, 110, 120, 130], None),
    }
    fields = []
    for seed, bound in ((1, 100), (2, 200)):
        runs = tuple(RunRecord(scenario="small", algorithm=a, seed=seed,
                               served=np.array(v, float), served_in_place=np.zeros(len(grid)),
                               sweep_done_s=done, simulated_s=40.0, wall_s=1.0,
                               max_speed_m_s=10.0, min_separation_m=50.0, clusters_found=1)
                     for (a, s), (v, done) in rows.items() if s == seed)
        fields.append(FieldRecord(scenario="small", seed=seed, users=300, oracle_served=bound,
                                  runs=runs, wall_s=2.0))
    return CampaignResult(scenarios=(sc,), algorithms=("sweep-search", "random"),
                          fields=tuple(fields), wall_s=1.0, time_limits_s={"small": 40.0})


def test_summary_numbers_on_a_hand_made_campaign() -> None:
    s = _synthetic().summary("small")
    sweep, rand = s.algorithms["sweep-search"], s.algorithms["random"]
    assert s.oracle_mean == 150
    assert s.mean["sweep-search"].tolist() == [0, 15, 99.5, 149, 150]
    # 99 % of the bound: seed 1 at 20 s (99 >= 99), seed 2 at 30 s (198 >= 198).
    assert sweep.time_to_reach_s == 25 and sweep.reached == 2
    assert rand.reached == 0 and rand.time_to_reach_s is None
    # At the end of each sweep (20 s and 30 s): 99/100 and 198/200.
    assert sweep.sweep_end_ratio == pytest.approx((0.99 + 0.99) / 2)
    assert sweep.end_ratio == pytest.approx(1.0)
    assert rand.end_ratio == pytest.approx((0.8 + 0.65) / 2)
    # Mean curves: sweep 0,15,99.5,149,150 vs random 0,75,85,95,105 -> ahead from 20 s on.
    assert sweep.crossover_s == {"random": 20.0}
    # T_lb = 400 s lies past the 40 s grid: the ratios are taken at the last grid point.
    assert sweep.ratio_at[1.0] == pytest.approx(1.0)


def test_bad_campaign_arguments_name_the_flag() -> None:
    sc = small_scenario()
    with pytest.raises(InvalidConfig, match="unknown algorithm") as err:
        campaign_tasks([sc], [1], ["sweep-search", "greedy"])
    assert err.value.field == "--algorithms"
    with pytest.raises(InvalidConfig):
        campaign_tasks([sc], [], ["random"])
    with pytest.raises(InvalidConfig):
        campaign_tasks([sc], [1], ["random"], time_limit_s=0.0)
    with pytest.raises(InvalidConfig):
        campaign_tasks([sc, small_scenario()], [1], ["random"])  # same name twice
    with pytest.raises(InvalidConfig):
        small_scenario(start="anywhere")


# --- the command ---------------------------------------------------------------------------------


def _cli(*argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gcs.cli", "campaign", *argv],
                          capture_output=True, text=True, cwd=cwd, timeout=120,
                          env={"PYTHONPATH": str(Path(__file__).resolve().parents[3]),
                               "PATH": "/usr/bin:/bin"})


@pytest.fixture()
def small_toml(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(
        'name = "small"\ntime_limit_s = 700.0\n[area]\ncentre_deg = [-33.75, 150.70]\n'
        "width_m = 4000.0\nheight_m = 2000.0\n[fleet]\ndrones = 2\n[users]\nclusters = 1\n",
        encoding="utf-8")
    return path


def test_cli_writes_table_curves_runs_and_figure(tmp_path: Path, small_toml: Path) -> None:
    out = tmp_path / "out"
    proc = _cli("--scenario", str(small_toml), "--seeds", "1-2", "--workers", "1",
                "--algorithms", "sweep-search,random,sweep-search-short", "--start", "strips",
                "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    table = list(csv.DictReader(io.StringIO((out / "campaign.csv").read_text())))
    assert [(r["scenario"], r["algorithm"]) for r in table] == [
        ("small", "sweep-search"), ("small", "random"), ("small", "sweep-search-short")]
    assert all(r["runs"] == "2" for r in table)
    assert 0.0 <= float(table[0]["ratio_1x"]) <= 1.0
    assert table[1]["crossover_random_s"] == "-"  # only the sweep family has a crossover
    runs = list(csv.DictReader(io.StringIO((out / "runs.csv").read_text())))
    assert len(runs) == 6
    curves_rows = list(csv.DictReader(io.StringIO((out / "curves.csv").read_text())))
    assert len(curves_rows) == 3 * 71  # 0..700 s every 10 s
    assert "| sweep-search |" in (out / "campaign.md").read_text()
    assert (out / "served-vs-time.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = check_page((out / "report.html").read_text(encoding="utf-8"))
    assert not page.errors, page.errors
    (spots,) = page.tables  # the campaign table, a header and a row per algorithm
    assert spots["thead"][0][:2] == ["scenario", "algorithm"]
    assert [r[1] for r in spots["tbody"]] == ["sweep-search", "random", "sweep-search-short"]
    assert "data:image/png;base64," in (out / "report.html").read_text()


@pytest.mark.parametrize(("flags", "field"), [
    (["--algorithms", "sweep-search,greedy"], "--algorithms"),
    (["--seeds", "ten"], "--seeds"),
    (["--seeds", "5-2"], "--seeds"),
    (["--time-limit", "0"], "--time-limit"),
    (["--time-limit", "-5"], "--time-limit"),
    (["--workers", "0"], "--workers"),
    (["--scenario", "missing.toml"], "--scenario"),
])
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path: Path, small_toml: Path,
                                              flags: list[str], field: str) -> None:
    base = ["--scenario", str(small_toml), "--seeds", "1", "--out", str(tmp_path / "o")]
    proc = _cli(*base, *flags, cwd=tmp_path)  # a later flag wins; --scenario adds one
    assert proc.returncode == 2
    assert field in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
