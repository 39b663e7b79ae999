"""A payload that falls silent is warned of once per gap, and the gap is recorded."""

from __future__ import annotations

from gcs.user_count_watch import UserCountWatch


def test_a_silent_payload_is_one_warning_and_one_gap_closed_by_the_next_sample():
    events = []
    w = UserCountWatch(gap_s=30.0, notify=events.append)
    w.update(0, t_s=120.0, last_sample_t_s=119.5, first_t_s=100.0, launch_t_s=90.0)
    assert w.gaps == [] and events == []
    for t in (140.0, 150.0, 160.0):  # samples stopped at 119.5 s
        w.update(0, t_s=t, last_sample_t_s=119.5, first_t_s=100.0, launch_t_s=90.0)
    assert len(events) == 1 and "drone 1: no user count for 30 s" in events[0]
    assert w.gaps == [{"drone": 1, "from_t": 29.5, "to_t": None}]
    w.update(0, t_s=170.5, last_sample_t_s=170.0, first_t_s=100.0, launch_t_s=90.0)
    assert w.summary()["gaps"] == [{"drone": 1, "from_t": 29.5, "to_t": 80.0}]
    assert events[-1] == "drone 1: user counts again"


def test_a_drone_that_never_had_a_sample_counts_from_its_first_step():
    events = []
    w = UserCountWatch(gap_s=30.0, notify=events.append)
    w.update(2, t_s=120.0, last_sample_t_s=None, first_t_s=100.0, launch_t_s=100.0)
    assert events == []
    w.update(2, t_s=131.0, last_sample_t_s=None, first_t_s=100.0, launch_t_s=100.0)
    assert w.gaps == [{"drone": 3, "from_t": 0.0, "to_t": None}]


def test_the_report_says_where_the_counts_were_missing():
    from gcs.report import report_markdown

    result = {"outcome": "no user counts", "ended_s": 1.0, "drones": 2,
              "coverage_radius_m": 250.0, "detected": [], "served": 0, "sweep_done_s": None,
              "served_from": "users file",
              "user_counts": {"gap_warn_s": 30.0, "samples": 4, "gaps": [
                  {"drone": 1, "from_t": 12.0, "to_t": None}]}}
    assert ("- **user counts missing** (none for over 30 s): drone 1 from 12 s"
            in report_markdown(result))
