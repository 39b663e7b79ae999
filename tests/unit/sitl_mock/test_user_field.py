"""User field: the seed's generator statistics, exact counting, and CSV loading errors."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from shapely.geometry import box

from mission.config import UsersConfig
from mission.errors import InvalidUsers
from mission.frame import LocalFrame
from sitl_mock.user_field import UserField, generate_user_field, load_users_csv

FRAME = LocalFrame(lat0_deg=-33.9, lon0_deg=151.2)
AREA = SimpleNamespace(polygon_m=box(-5000, -5000, 5000, 5000), frame=FRAME)


def test_table2_generator_statistics():
    cfg = UsersConfig(clusters=2)
    per_cluster, background = [], []
    for seed in range(20):
        field = generate_user_field(AREA, cfg, seed)
        assert field.clusters_m.shape == (2, 2)
        # every cluster disk lies inside the area, disks disjoint
        assert np.all(np.abs(field.clusters_m) <= 5000 - 250 + 1e-9)
        assert math.dist(*field.clusters_m) >= 500
        d = np.linalg.norm(field.users_m[:, None, :] - field.clusters_m[None], axis=2)
        in_cluster = (d <= 250).any(axis=1)
        per_cluster.append(in_cluster.sum() / 2)
        background.append(field.size - in_cluster.sum())
    # Table 2: lambda_c * pi * R_c^2 = 3927 per cluster (sigma 63), 300 background (sigma 17);
    # means over 20 seeds are within a few sigma/sqrt(20) of that.
    assert abs(np.mean(per_cluster) - 3927) < 60
    assert abs(np.mean(background) - 300) < 25


def test_generator_is_deterministic_per_seed():
    a = generate_user_field(AREA, UsersConfig(clusters=5), 7)
    b = generate_user_field(AREA, UsersConfig(clusters=5), np.random.default_rng(7))
    c = generate_user_field(AREA, UsersConfig(clusters=5), 8)
    assert np.array_equal(a.users_m, b.users_m)
    assert not np.array_equal(a.users_m[:100], c.users_m[:100])


def test_count_within_matches_brute_force():
    rng = np.random.default_rng(3)
    users = rng.uniform(-1000, 1000, (2000, 2))
    field = UserField(users_m=users, frame=FRAME)
    pts = rng.uniform(-1000, 1000, (50, 2))
    got = field.count_within(pts, 300.0)
    want = (np.linalg.norm(users[None] - pts[:, None], axis=2) <= 300.0).sum(axis=1)
    assert np.array_equal(got, want)
    assert field.count_within(pts[0], 300.0) == want[0]
    assert isinstance(field.count_within(pts[0], 300.0), int)


def test_load_users_csv_roundtrip():
    lat, lon = FRAME.to_geodetic([0.0, 1000.0, -4000.0], [0.0, 2000.0, 3000.0])
    text = "lat,lon\n" + "".join(f"{a:.9f},{o:.9f}\n" for a, o in zip(lat, lon, strict=True))
    field = load_users_csv(text, FRAME, AREA)
    assert np.allclose(field.users_m, [[0, 0], [1000, 2000], [-4000, 3000]], atol=0.01)
    # column order and extra columns do not matter
    text2 = "id,lon,lat\n" + "".join(
        f"{i},{o:.9f},{a:.9f}\n" for i, (a, o) in enumerate(zip(lat, lon, strict=True)))
    assert np.allclose(load_users_csv(text2, FRAME, AREA).users_m, field.users_m)


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("", "empty"),
        ("x,y\n-33.9,151.2\n", "line 1"),
        ("lat,lon\n-33.9,151.2\n-33.9,abc\n", "line 3"),
        ("lat,lon\n-33.9\n", "line 2"),
        ("lat,lon\n-33.9,151.2\n-33.0,151.2\n", "line 3"),  # 100 km north: outside
        ("lat,lon\n-95,151.2\n", "line 2"),
    ],
)
def test_bad_csv_names_the_line(text, where):
    with pytest.raises(InvalidUsers) as err:
        load_users_csv(text, FRAME, AREA)
    assert where in str(err.value)
