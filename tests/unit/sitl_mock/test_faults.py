"""Link faults are seedable, hit their rates, and respect the outage window."""

from __future__ import annotations

import pytest

from mission.errors import InvalidInput
from sitl_mock.mock.faults import FaultInjector, GpsNoise, LinkFaults


def deliveries(faults, n=20_000, seed=3, dt=0.001):
    inj = FaultInjector(faults, seed=seed)
    return [inj.schedule(i * dt) for i in range(n)]


def test_same_seed_same_faults_other_seed_other_faults():
    f = LinkFaults(loss=0.3, duplicate=0.1, reorder=0.1)
    assert deliveries(f, 2000, seed=7) == deliveries(f, 2000, seed=7)
    assert deliveries(f, 2000, seed=7) != deliveries(f, 2000, seed=8)


def test_loss_and_duplication_rates():
    out = deliveries(LinkFaults(loss=0.3, duplicate=0.2))
    lost = sum(1 for d in out if not d) / len(out)
    dup = sum(1 for d in out if len(d) == 2) / sum(1 for d in out if d)
    assert lost == pytest.approx(0.3, abs=0.015)
    assert dup == pytest.approx(0.2, abs=0.015)


def test_latency_delays_every_packet_and_reorder_lets_later_ones_overtake():
    out = deliveries(LinkFaults(latency_s=0.04), n=100)
    assert all(d == [pytest.approx(i * 0.001 + 0.04)] for i, d in enumerate(out))
    times = [d[0] for d in deliveries(LinkFaults(reorder=0.2), n=2000)]
    overtaken = sum(1 for a, b in zip(times, times[1:], strict=False) if b < a)
    assert overtaken > 100


def test_outage_window_drops_everything_inside_only():
    f = LinkFaults(outage_s=(1.0, 2.0))
    inj = FaultInjector(f)
    assert inj.schedule(0.999) and not inj.schedule(1.0) and not inj.schedule(1.999)
    assert inj.schedule(2.0)


def test_clean_link_passes_at_once():
    assert deliveries(LinkFaults(), n=10) == [[i * 0.001] for i in range(10)]


@pytest.mark.parametrize("kw", [{"loss": 1.5}, {"duplicate": -0.1}, {"latency_s": -1.0},
                                {"outage_s": (5.0, 1.0)}])
def test_bad_fault_values_name_the_flag(kw):
    with pytest.raises(InvalidInput) as e:
        LinkFaults(**kw)
    assert e.value.field.startswith("--")


def test_gps_noise_has_the_asked_sigma_and_is_seeded():
    a = GpsNoise(3.0, seed=1)
    xs = [a.offset_m()[0] for _ in range(5000)]
    sd = (sum(x * x for x in xs) / len(xs)) ** 0.5
    assert sd == pytest.approx(3.0, rel=0.05)
    assert GpsNoise(3.0, seed=1).offset_m() == GpsNoise(3.0, seed=1).offset_m()
    assert GpsNoise(0.0).offset_m() == (0.0, 0.0)
