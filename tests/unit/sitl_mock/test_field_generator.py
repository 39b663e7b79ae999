"""The seeded field generator (sitl_mock.field_generator) and the benchmark's per-field function
(benchmarks/bench_search_fields.py): invariants over 60 seeds, determinism, bounded placement."""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from gcs.config_io import load_scenario
from sitl_mock.field_generator import (
    DRONES_RANGE,
    EDGE_GAP_M,
    KINDS,
    LAT_RANGE_DEG,
    MAX_AXIS_RATIO,
    MAX_CLUSTERS,
    MIN_SHARE,
    PAIR_DISTANCE_RD,
    SHAPES,
    T_LB_RANGE_S,
    GeneratedField,
    ellipse_clusters,
    generate_field,
    place_clusters,
)
from sitl_mock.simulator import fleet_plan

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[3]
BASE = load_scenario(ROOT / "configs" / "table2-5clusters.toml")
SEEDS = range(60)
R_C_M = BASE.users.cluster_radius_m
R_D_M = 500.0


@pytest.fixture(scope="module")
def fields() -> list[GeneratedField]:
    start = time.perf_counter()
    out = [generate_field(s, BASE) for s in SEEDS]
    # ~50 ms a field; generous for a loaded machine, but a placement loop gone wild fails it
    assert time.perf_counter() - start < 60.0
    return out


def test_same_seed_same_field():
    for seed in (0, 7, 41):
        a, b = generate_field(seed, BASE), generate_field(seed, BASE)
        assert np.array_equal(a.users.users_m, b.users.users_m)
        assert a.config == b.config
        assert a.area.vertices_deg == b.area.vertices_deg
        assert a.description == b.description
    assert not np.array_equal(generate_field(1, BASE).users.users_m,
                              generate_field(7, BASE).users.users_m)


def test_negative_seed_is_refused():
    with pytest.raises(ValueError, match="seed"):
        generate_field(-1, BASE)


def test_fleet_size_and_shares(fields):
    for f in fields:
        assert DRONES_RANGE[0] <= f.drones <= DRONES_RANGE[1]
        props = f.config.fleet.proportions
        if props is not None:
            assert len(props) == f.drones
            assert math.fsum(props) == pytest.approx(1.0, abs=1e-9)
            assert min(props) >= MIN_SHARE - 1e-9
        assert f.config.fleet.launch_deg is not None
    assert {f.shares for f in fields} == {"equal", "unequal"}
    assert {f.launch for f in fields} == {"centroid", "vertex"}


def test_launch_at_a_vertex_or_the_centroid(fields):
    for f in fields:
        x, y = f.area.frame.point_to_local(*f.config.fleet.launch_deg)
        if f.launch == "vertex":
            corners = np.asarray(f.area.polygon_m.exterior.coords)
            assert np.hypot(corners[:, 0] - x, corners[:, 1] - y).min() < 0.01
        else:
            c = f.area.polygon_m.centroid
            assert math.dist((x, y), (c.x, c.y)) < 0.01


def test_area_size_place_and_time_limit(fields):
    lo, hi = T_LB_RANGE_S
    for f in fields:
        # the area is re-projected in its own frame: a hair off the drawn size
        assert lo * 0.99 <= f.sweep_lower_bound_s <= hi * 1.01
        assert LAT_RANGE_DEG[0] <= f.area.frame.lat0_deg <= LAT_RANGE_DEG[1]
        assert f.config.time_limit_s == pytest.approx(3.0 * f.sweep_lower_bound_s)
        assert f.area.is_convex


def test_clusters_lie_inside_the_area_and_apart(fields):
    for f in fields:
        area = f.area.polygon_m
        outlines = [c.outline() for c in f.clusters]
        assert all(area.contains(o) for o in outlines), f.seed
        for i, a in enumerate(outlines):
            assert not any(a.intersects(b) for b in outlines[i + 1:]), f.seed
        users = f.users.users_m
        assert shapely.contains_xy(area.buffer(1e-6), users[:, 0], users[:, 1]).all()
        assert 0 <= len(f.clusters) <= MAX_CLUSTERS
        assert f.config.users.clusters == len(f.clusters)
        for c in f.clusters:  # every cluster the area of an R_c disk, axis ratio 1-4
            a, b = c.semi_axes_m
            assert a * b == pytest.approx(R_C_M**2)
            assert 1.0 <= a / b <= MAX_AXIS_RATIO + 1e-9


def test_every_kind_and_shape_appears(fields):
    kinds = Counter(f.kind for f in fields)
    shapes = Counter(f.shape for f in fields)
    assert set(kinds) == set(KINDS) and min(kinds.values()) >= 5
    assert set(shapes) == set(SHAPES) and min(shapes.values()) >= 5
    assert {(f.kind, f.shape) for f in fields[:30]} == {(k, s) for k in KINDS for s in SHAPES}


def test_each_kind_places_its_clusters_as_it_says(fields):
    seen: Counter[str] = Counter()
    for f in fields:
        area = f.area.polygon_m
        for c in f.clusters:
            seen[c.placed_as] += 1
            centre = shapely.Point(c.centre_m)
            if c.placed_as == "edge":  # the outline touches the border, from inside
                gap = area.exterior.distance(centre) - c.semi_axes_m[0]
                assert 0.0 <= gap <= EDGE_GAP_M + 0.5
            elif c.placed_as == "border":
                subs = [d.sub_area.polygon_m for d in fleet_plan(f.config, f.area).drones]
                assert sum(s.distance(centre) < 1e-3 for s in subs) >= 2  # on two sub-areas
            elif c.placed_as == "elongated":
                assert c.semi_axes_m[0] >= c.semi_axes_m[1]
        pairs = [c for c in f.clusters if c.placed_as == "pair"]
        for p, q in zip(pairs[::2], pairs[1::2], strict=True):
            d = math.dist(p.centre_m, q.centre_m) / R_D_M
            assert PAIR_DISTANCE_RD[0] <= d <= PAIR_DISTANCE_RD[1]
    for mode in ("table2", "elongated", "pair", "border", "edge"):
        assert seen[mode] >= 5, mode
    assert any(not f.clusters for f in fields)  # seed 41: background only


def test_placement_is_bounded_and_falls_back():
    rng = np.random.default_rng(3)
    small = box(0.0, 0.0, 1200.0, 1200.0)  # room for four R_c disks at most
    start = time.perf_counter()
    clusters, notes = place_clusters(small, ["pair"] * 4, rng, cluster_radius_m=R_C_M,
                                     coverage_radius_m=R_D_M)
    assert time.perf_counter() - start < 30.0
    assert len(clusters) < 8
    assert any("dropped" in n for n in notes)
    outlines = [c.outline() for c in clusters]
    assert all(small.contains(o) for o in outlines)
    assert not any(a.intersects(b) for i, a in enumerate(outlines) for b in outlines[i + 1:])


def test_bench_union_generator_keeps_what_fits():
    f = generate_field(0, BASE)
    users = ellipse_clusters(f.area, 400, np.random.default_rng(1), semi_axes_m=(250.0, 250.0),
                             density_per_m2=1e-4, background_per_m2=1e-6)
    assert 0 < len(users.clusters_m) < 400


def test_benchmark_field_runs_and_its_recount_agrees():
    from benchmarks.bench_search_fields import measure_field

    # the two smallest of the first thirty fields (fleet x T_lb): a few seconds each
    small = sorted(range(30), key=lambda s: (lambda f: f.drones * f.sweep_lower_bound_s)(
        generate_field(s, BASE)))[:2]
    for seed in small:
        o = measure_field(seed, BASE)
        assert [r.algorithm for r in o.runs] == ["sweep-search", "random", "attractive"]
        assert all(r.recount_mismatches == 0 and r.timeline_points > 0 for r in o.runs)
        assert o.time_limit_s >= 3.0 * o.t_lb_s - 1e-6
        assert len(o.coverage_share) == o.drones
        assert all(0.0 <= s <= 1.0 for s in (*o.coverage_share, o.fleet_coverage_share))
        for r in o.runs:
            assert len(r.served) == math.floor(o.time_limit_s / 10.0 + 1e-9) + 1
            assert all(0.0 <= x <= 1.05 for x in (*r.ratio_at, r.end_ratio))
