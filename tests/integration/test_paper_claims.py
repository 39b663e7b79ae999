"""The seed's section 4 claims on its Table 2 scenarios, on a few seeds (the 50-seed campaign is
benchmarks/bench_campaign.py): sweep and search serves >= 99 % of the full-knowledge bound when
its sweep ends, and beats random and attractive search at every time past the crossover."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs.config_io import load_area, load_scenario
from sitl_mock.campaign import (
    LOWER_BOUND_MULTIPLES,
    CampaignResult,
    CampaignScenario,
    run_campaign,
)

pytestmark = pytest.mark.integration

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SEEDS = (1, 2, 3)


@pytest.fixture(scope="module")
def campaign() -> CampaignResult:
    scenarios = []
    for name in ("table2-2clusters", "table2-5clusters"):
        config = load_scenario(CONFIGS / f"{name}.toml")
        scenarios.append(CampaignScenario(name=name, config=config,
                                          area=load_area(None, config), start="strips"))
    return run_campaign(scenarios, seeds=SEEDS, workers=2)


@pytest.mark.parametrize("scenario", ["table2-2clusters", "table2-5clusters"])
def test_sweep_and_search_serves_99_percent_of_the_bound_when_its_sweep_ends(
        campaign: CampaignResult, scenario: str) -> None:
    s = campaign.summary(scenario)
    paper = s.algorithms["sweep-search"]
    assert paper.sweeps_unfinished == 0
    assert paper.sweep_end_ratio is not None and paper.sweep_end_ratio >= 0.99
    # The bound is what Table 2 predicts: ~3927 users per cluster plus some background.
    clusters = 2 if scenario.startswith("table2-2") else 5
    assert 3800 * clusters < s.oracle_mean < 4100 * clusters


@pytest.mark.parametrize("scenario", ["table2-2clusters", "table2-5clusters"])
def test_sweep_and_search_beats_both_baselines_after_the_crossover(
        campaign: CampaignResult, scenario: str) -> None:
    s = campaign.summary(scenario)
    paper = s.algorithms["sweep-search"]
    for baseline in ("random", "attractive"):
        cross = paper.crossover_s[baseline]
        assert cross is not None, f"sweep and search is not ahead of {baseline} at the end"
        # Ahead well before its own sweep ends, and from then on at every time.
        assert paper.sweep_done_s is not None and cross < paper.sweep_done_s
        after = s.times_s >= cross
        assert (s.mean["sweep-search"][after] > s.mean[baseline][after]).all()
        for m in LOWER_BOUND_MULTIPLES[1:]:
            assert paper.ratio_at[m] > s.algorithms[baseline].ratio_at[m]


def test_no_drone_exceeds_its_speed_or_comes_closer_than_d_safe(campaign: CampaignResult) -> None:
    config = campaign.scenarios[0].config
    for run in campaign.runs:
        assert run.max_speed_m_s <= config.fleet.speed_m_s + 1e-6, run
        assert run.min_separation_m >= config.avoidance.d_safe_m, run
