"""Control-center helpers that need no vehicle."""

from __future__ import annotations

import pytest

from gcs.control_center import swept_fraction

PATH = [(0.0, 0.0), (1000.0, 0.0), (1000.0, 500.0), (0.0, 500.0)]  # 2500 m


@pytest.mark.parametrize("index, position, expected", [
    (0, (0.0, -40.0), 0.0),          # still flying to the first waypoint
    (1, (250.0, 3.0), 0.1),          # a quarter of the first lane
    (2, (1000.0, 250.0), 0.5),       # half-way along the turn leg
    (3, (-50.0, 500.0), 1.0),        # beyond the last waypoint along its leg
    (4, None, 1.0),                  # mission complete
    (2, (1400.0, -100.0), 0.4),      # off the leg: projected and clipped to its start
])
def test_swept_share_is_the_path_length_flown(index, position, expected):
    assert swept_fraction(PATH, index, position) == pytest.approx(expected)


def test_a_remainder_taken_over_before_a_restart_is_still_swept_if_its_successor_fails(tmp_path):
    """Drone 2 failed, drone 1 took its strip over; the control center restarts; drone 1 then
    fails too: the strip it inherited must be handed on again, so it has to survive the restart."""
    from dataclasses import replace

    from gcs.config_io import default_scenario
    from gcs.control_center import ControlCenter
    from gcs.run_state import DroneRecord, RunState, TakeoverRecord, load_state, save_state
    from mission.area import area_from_config
    from sitl_mock.simulator import fleet_plan

    config = default_scenario()
    plan = fleet_plan(config, area_from_config(config.area))
    frame = plan.area.frame
    strip = plan.drones[1].sub_area.polygon_m
    outline = tuple(tuple(map(float, frame.point_to_geodetic(x, y)))
                    for x, y in strip.exterior.coords[:-1])
    own_end = plan.drones[0].path_m[-1]
    drones = [DroneRecord(drone=k, path_deg=tuple(map(tuple, plan.path_deg(k))))
              for k in range(len(plan.drones))]
    drones[0] = replace(drones[0], launched=True, phase="sweep", inherited=(1,),
                        path_index=len(plan.drones[0].path_m),
                        position_deg=tuple(map(float, frame.point_to_geodetic(*own_end))))
    drones[1] = replace(drones[1], launched=True, phase="lost")
    save_state(tmp_path, RunState(scenario=config.name, drones=tuple(drones), takeovers=(
        TakeoverRecord(failed=1, successor=0, t_s=100.0, remainder_m2=round(strip.area, 1),
                       remainder_deg=outline),)))
    center = ControlCenter(config=config, plan=plan, vehicles=[None] * len(plan.drones),
                           out=tmp_path, state=load_state(tmp_path))
    remainder = center._remainder(0)
    assert remainder is not None
    assert remainder.area == pytest.approx(strip.area, rel=1e-6)
    # drone 2 stays given up, and its strip is not handed over a second time
    assert center._pending == []
    assert [f["drone"] for f in center.result_dict()["failed"]] == [2]


def test_a_drone_lost_just_before_a_restart_is_still_taken_over(tmp_path):
    from dataclasses import replace

    from gcs.config_io import default_scenario
    from gcs.control_center import ControlCenter
    from gcs.run_state import DroneRecord, RunState, load_state, save_state
    from mission.area import area_from_config
    from sitl_mock.simulator import fleet_plan

    config = default_scenario()
    plan = fleet_plan(config, area_from_config(config.area))
    drones = [DroneRecord(drone=k, path_deg=tuple(map(tuple, plan.path_deg(k))), launched=True,
                          phase="sweep") for k in range(len(plan.drones))]
    drones[2] = replace(drones[2], phase="lost", error="stopped answering")
    save_state(tmp_path, RunState(scenario=config.name, drones=tuple(drones)))
    center = ControlCenter(config=config, plan=plan, vehicles=[None] * len(plan.drones),
                           out=tmp_path, state=load_state(tmp_path))
    assert center._pending == [2]


def test_the_deployment_serves_the_most_users_together_from_every_sample(tmp_path):
    """Two reports over one cluster (each counting more than the other cluster) and every
    USERS sample the agents took: the deployment covers both clusters, not one twice."""
    import math

    import numpy as np
    from scipy.spatial import cKDTree

    from gcs.config_io import default_scenario
    from gcs.control_center import ControlCenter
    from mission.area import area_from_config
    from mission.deployment import Spot, served_users
    from sitl_mock.simulator import fleet_plan

    config = default_scenario()
    plan = fleet_plan(config, area_from_config(config.area))
    radius = plan.coverage_radius_m
    rng = np.random.default_rng(2)
    a, b = np.array([-600.0, 0.0]), np.array([800.0, 200.0])
    users = np.concatenate([a + rng.normal(0, radius / 4, (3000, 2)),
                            b + rng.normal(0, radius / 4, (1000, 2))])
    tree = cKDTree(users)
    center = ControlCenter(config=config, plan=plan, vehicles=[None] * len(plan.drones),
                           out=tmp_path)
    for k, d in enumerate(plan.drones):  # every sample along every drone's sweep
        for p, q in zip(d.path_m, d.path_m[1:], strict=False):
            steps = max(int(math.dist(p, q) / 10.0), 1)
            for t in np.linspace(0.0, 1.0, steps, endpoint=False):
                pos = (p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]))
                center.bus.add_sample(k, pos, int(tree.query_ball_point(pos, radius,
                                                                        return_length=True)))
    twice = [a + (-0.55 * radius, 0.0), a + (0.55 * radius, 0.0)]  # 1.1 R_d apart
    counts = [int(tree.query_ball_point(p, radius, return_length=True)) for p in twice]
    assert min(counts) > len(users) - 3000  # each counts more than all of cluster b
    center.bus.report(0, [Spot(position_m=(float(p[0]), float(p[1])), users=c, drone=0, t_s=1.0)
                          for p, c in zip(twice, counts, strict=True)], [])
    ranked = [s.position_m for s in center.bus.all_spots()]
    dep = center._union_deployment(2)
    assert sorted(min((0, 1), key=lambda i: math.dist(p, (a, b)[i])) for p in dep.positions_m
                  ) == [0, 1]  # one drone for each cluster
    assert served_users(users, dep.positions_m, radius) > served_users(users, ranked, radius) + 500
    center._union = dep
    assert center._deployment_now() == dep.positions_m


async def test_result_json_counts_every_rejected_frame(tmp_path):
    """Broken frames and frames from a second source on each link, and USERS from a component
    that is not the payload's, are counted in result.json (issue 9, trust without signing)."""
    import asyncio

    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from gcs.config_io import default_scenario
    from gcs.control_center import ControlCenter
    from gcs.link import MavLink, memory_pair
    from gcs.vehicle import Vehicle
    from mission.area import area_from_config
    from sitl_mock.simulator import fleet_plan

    config = default_scenario()
    plan = fleet_plan(config, area_from_config(config.area))
    ours, theirs = memory_pair()
    link = MavLink(ours, heartbeat_period_s=None).start()
    vehicles = [Vehicle(link, k + 1, config=config.mavlink) for k in range(len(plan.drones))]
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=99)
    theirs.send(b"\xfd\x09")  # a broken frame
    theirs.send(mavlink.MAVLink_named_value_int_message(5, b"USERS", 3997).pack(mav))
    await asyncio.sleep(0.05)
    await link.close()
    center = ControlCenter(config=config, plan=plan, vehicles=vehicles, out=tmp_path)
    assert center.result_dict()["rejected_frames"] == {"bad_frame": 1, "other_source": 0,
                                                       "users_component": 1}
    from gcs.report import report_markdown

    assert ("- frames rejected: 1 broken, 0 from a second source of a system id, 1 USERS from "
            "another component") in report_markdown(center.result_dict())


async def test_a_take_off_whose_mission_current_never_shows_item_0_still_flies(tmp_path):
    """20 % loss, mock PX4: MISSION_CURRENT never showed item 0 (the vehicle had passed it)
    and the drone was given up although it climbed; now its climb decides."""
    from types import SimpleNamespace

    from gcs.config_io import default_scenario
    from gcs.control_center import ControlCenter
    from mission.area import area_from_config
    from mission.errors import UploadTimeout
    from sitl_mock.simulator import fleet_plan

    config = default_scenario()
    plan = fleet_plan(config, area_from_config(config.area))
    center = ControlCenter(config=config, plan=plan, vehicles=[None] * len(plan.drones),
                           out=tmp_path)
    calls = []

    class Climbing:
        telemetry = SimpleNamespace(armed=True, position=None)

        async def takeoff(self, alt_m, *, into_mission):
            calls.append("takeoff")

        async def set_current(self, seq):
            calls.append("set_current")
            raise UploadTimeout("mission set current", "never reported item 0", "the link")

        async def start_mission(self):
            calls.append("start")

        async def wait_until(self, pred, *, timeout_s, what):
            calls.append("climbed")  # the vehicle climbs

    await center._take_off(0, Climbing())
    assert calls == ["takeoff", "set_current", "climbed"]


def test_a_drone_given_up_but_flying_home_stays_on_the_bus_until_it_is_down(tmp_path):
    """Its autopilot's RTL (a low battery) flies it across the others' strips: their PCA and
    the monitor must still see it; once disarmed it is off the bus."""
    from types import SimpleNamespace

    from gcs.config_io import default_scenario
    from gcs.control_center import ControlCenter
    from gcs.vehicle import Position, Velocity
    from mission.area import area_from_config
    from sitl_mock.simulator import fleet_plan

    config = default_scenario()
    plan = fleet_plan(config, area_from_config(config.area))
    center = ControlCenter(config=config, plan=plan, vehicles=[None] * len(plan.drones),
                           out=tmp_path)
    lat, lon = plan.area.frame.point_to_geodetic(800.0, 300.0)
    telemetry = SimpleNamespace(armed=True, velocity=Velocity(north_m_s=0.0, east_m_s=-9.0,
                                                              down_m_s=0.0),
                                position=Position(lat_deg=float(lat), lon_deg=float(lon),
                                                  alt_amsl_m=130.0, alt_rel_m=100.0,
                                                  time_boot_ms=500_000))
    center.vehicles[1] = SimpleNamespace(telemetry=telemetry, is_lost=False, clock_rate=1.0,
                                         link=SimpleNamespace(error=None), home_deg=None)
    center._lost.add(1)
    center._watch_separation(500.0)
    track = center.bus.tracks[1]
    assert track.position_m == pytest.approx((800.0, 300.0), abs=0.01)
    assert track.velocity_m_s == (-9.0, 0.0) and track.alt_m == 100.0
    assert center.bus.neighbours(0, (820.0, 300.0), 500.0) != ()  # the others avoid it
    telemetry.armed = False  # landed at home
    center._watch_separation(600.0)
    assert 1 not in center.bus.tracks


async def test_a_silent_drone_heard_again_is_read_at_its_own_pace_and_a_failsafe_kept(
        tmp_path, monkeypatch):
    """Given up for its silence, drone 2 answers again: what it queued meanwhile arrives in a
    burst (its clock racing ahead) and is not taken for its state; at its clock's pace it is
    read, found in RTL (its autopilot's failsafe), and stays given up, reported."""
    import asyncio
    from types import SimpleNamespace

    from gcs import control_center as cc
    from gcs.config_io import default_scenario
    from gcs.vehicle import Position
    from mission.area import area_from_config
    from sitl_mock.simulator import fleet_plan

    monkeypatch.setattr(cc, "RETURN_SETTLE_WALL_S", 0.05)
    config = default_scenario()
    plan = fleet_plan(config, area_from_config(config.area))
    lines: list[str] = []
    center = cc.ControlCenter(config=config, plan=plan, vehicles=[None] * len(plan.drones),
                              out=tmp_path, notify=lines.append)
    lat, lon = plan.area.frame.point_to_geodetic(800.0, 300.0)
    telemetry = SimpleNamespace(armed=True, mode="RTL", mission_current=None,
                                time_boot_ms=100_000, last_heartbeat_s=100.0,
                                position=Position(lat_deg=float(lat), lon_deg=float(lon),
                                                  alt_amsl_m=130.0, alt_rel_m=100.0,
                                                  time_boot_ms=100_000))
    center.vehicles[1] = SimpleNamespace(telemetry=telemetry, is_lost=False, now_s=lambda: 160.0,
                                         link=SimpleNamespace(error=None), nominal_clock_rate=1.0,
                                         users_rejected=0)
    center._lost.add(1)
    center._silent[1] = (40.0, asyncio.get_running_loop().time())
    center._check_returned()  # heard again: its pace is measured from here
    await asyncio.sleep(0.06)
    telemetry.time_boot_ms = 160_000  # a minute of its clock in a few wall ms: a burst
    center._check_returned()
    assert center.returns == [] and 1 in center._silent
    await asyncio.sleep(0.06)
    telemetry.time_boot_ms += 60  # its own pace
    center._check_returned()
    assert [(r["drone"], r["action"], r["mode"]) for r in center.returns] == [
        (2, "stays given up", "RTL")]
    assert center.returns[0]["silent_s"] == 120.0
    assert 1 in center._lost and 1 not in center.agents and 1 not in center._silent
    assert any(line.startswith("drone 2 is back after 120 s") and "stays given up" in line
               for line in lines), lines
    assert center.result_dict()["returns"] == center.returns


def test_the_best_point_a_refinement_has_climbed_to_is_saved_before_it_ends(tmp_path):
    """A run stopped while a drone climbs the user count at its spot resumes it at the best point
    found so far, not back at the first spot: each better point is in run_state.json at once."""
    import math
    from types import SimpleNamespace

    from gcs.config_io import default_scenario
    from gcs.control_center import ControlCenter
    from gcs.run_state import load_state
    from mission.area import area_from_config
    from sitl_mock.simulator import fleet_plan

    config = default_scenario()
    plan = fleet_plan(config, area_from_config(config.area))
    center = ControlCenter(config=config, plan=plan, vehicles=[None] * len(plan.drones),
                           out=tmp_path)
    strategy = SimpleNamespace(phase="deploying", deployed_spot_m=(100.0, 200.0))
    agent = SimpleNamespace(drone=1, strategy=strategy, position_m=(100.0, 200.0), path_index=0)
    center._deploy_targets[1] = (100.0, 200.0)
    for best in ((150.0, 200.0), (150.0, 250.0)):
        strategy.deployed_spot_m = best
        center._on_step(agent, None)
        saved = load_state(tmp_path).drone(1).deploy_deg
        assert saved is not None
        assert math.dist(plan.area.frame.point_to_local(*saved), best) < 0.01
    assert center._spot_of(1) == (150.0, 250.0)


async def test_both_drones_of_a_handover_wait_clear_of_their_paths_ends_and_after_a_restart(
        tmp_path):
    """A handover's cut is where its helper's lanes begin: the missions the control center
    uploads for it are flown by strategies that, once done, wait back along their own path (as
    in the simulator, :meth:`SweepSearch.cut_path`), not on its end; so do the strategies a
    restarted control center starts on those missions."""
    import math
    from types import SimpleNamespace

    from gcs.config_io import default_scenario
    from gcs.control_center import ControlCenter
    from gcs.run_state import load_state
    from mission.area import area_from_config
    from mission.balance import Handover
    from mission.strategies.observation import GoTo, Observation
    from mission.strategies.sweep_search import PARK_CLEARANCE_D_SAFE, park_point
    from sitl_mock.simulator import fleet_plan

    config = default_scenario().with_overrides(fleet={"drones": 2, "proportions": None})
    plan = fleet_plan(config, area_from_config(config.area))
    center = ControlCenter(config=config, plan=plan, vehicles=[None] * len(plan.drones),
                           out=tmp_path)
    donor_path = plan.drones[0].path_m
    cut = 2  # the donor's first lane and the turn; the helper sweeps its second lane
    helper_path = (plan.drones[1].path_m[-1], *donor_path[cut:])
    uploaded: dict[int, object] = {}

    def agent(k: int, phase: str) -> SimpleNamespace:
        async def replace_mission(items, path_m, strategy, *, start_index):
            uploaded[k] = strategy

        return SimpleNamespace(drone=k, phase=phase, path_index=1, path_m=plan.drones[k].path_m,
                               strategy=center._strategy(k, plan.drones[k].path_m),
                               last_t_s=None, replace_mission=replace_mission)

    center.agents = {0: agent(0, "sweep"), 1: agent(1, "done")}
    notes: list[str] = []
    center.notify = notes.append  # type: ignore[method-assign]
    await center._handover(Handover(donor=0, helper=1, donor_path_m=donor_path[:cut + 1],
                                    helper_path_m=helper_path, lanes_from=1,
                                    donor_finish_s=900.0, balanced_finish_s=700.0))
    assert set(uploaded) == {0, 1}, notes
    av = config.avoidance
    back_m = PARK_CLEARANCE_D_SAFE * (av.d_safe_m + av.margin_m)

    def at_end(strategy, path_m):
        """The command of ``strategy`` stopped on the last waypoint of ``path_m``."""
        d = strategy.step(Observation(t_s=500.0, position_m=path_m[-1],
                                      velocity_m_s=(0.0, 0.0), users=0, path_index=len(path_m)))
        assert strategy.phase == "done"
        return d.command

    def waits_at(strategy, path_m) -> tuple[float, float]:
        command = at_end(strategy, path_m)
        assert isinstance(command, GoTo), command
        assert math.dist(command.position_m, path_m[-1]) > back_m - 1e-6
        return command.position_m

    for k, path in ((0, donor_path[:cut + 1]), (1, helper_path)):
        assert waits_at(uploaded[k], path) == pytest.approx(park_point(path, back_m))
    # a control center started again on the same --out knows the handover
    again = ControlCenter(config=config, plan=plan, vehicles=[None] * len(plan.drones),
                          out=tmp_path, state=load_state(tmp_path))
    for k, path in ((0, donor_path[:cut + 1]), (1, helper_path)):
        assert waits_at(again._strategy(k, path), path) == pytest.approx(
            park_point(path, back_m))
    # without a handover a drone stops on its path's end
    other = ControlCenter(config=config, plan=plan, vehicles=[None] * len(plan.drones),
                          out=tmp_path / "other")
    path = plan.drones[0].path_m
    assert not isinstance(at_end(other._strategy(0, path), path), GoTo)
