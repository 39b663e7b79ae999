"""The vehicle clock follows the simulator's measured speed, not the speed it was asked for."""

from __future__ import annotations

import pytest

from gcs.vehicle_clock import RATE_WINDOW_S, VehicleClock


class Wall:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def feed(clock: VehicleClock, wall: Wall, *, rate: float, seconds: float, boot_s: float,
         step_s: float = 0.1) -> float:
    """The vehicle sends a stamped message every ``step_s`` wall s, its clock at ``rate``."""
    for _ in range(round(seconds / step_s)):
        wall.t += step_s
        boot_s += step_s * rate
        clock.observe(round(boot_s * 1000))
    return boot_s


def test_before_any_measurement_the_clock_runs_at_the_nominal_rate():
    wall = Wall()
    clock = VehicleClock(10.0, wall)
    start = clock()
    wall.t += 2.0
    assert clock() - start == pytest.approx(20.0)


def test_a_simulator_slower_than_asked_is_measured_and_timeouts_stretch():
    wall = Wall()
    clock = VehicleClock(10.0, wall)
    boot = feed(clock, wall, rate=4.0, seconds=3 * RATE_WINDOW_S, boot_s=5.0)
    assert clock.rate == pytest.approx(4.0, rel=0.05)
    before = clock()
    feed(clock, wall, rate=4.0, seconds=5.0, boot_s=boot)
    assert clock() - before == pytest.approx(20.0, rel=0.1)  # 5 wall s at 4x


def test_a_silent_vehicle_keeps_the_last_rate_so_its_timeouts_still_expire():
    wall = Wall()
    clock = VehicleClock(10.0, wall)
    feed(clock, wall, rate=5.0, seconds=3 * RATE_WINDOW_S, boot_s=0.0)
    before = clock()
    wall.t += 4.0  # no messages: killed, or the link is down
    assert clock() - before == pytest.approx(20.0, rel=0.05)


def test_the_clock_never_runs_backwards_and_a_reboot_starts_a_new_measurement():
    wall = Wall()
    clock = VehicleClock(10.0, wall)
    feed(clock, wall, rate=8.0, seconds=3 * RATE_WINDOW_S, boot_s=100.0)
    readings = [clock()]
    feed(clock, wall, rate=8.0, seconds=3 * RATE_WINDOW_S, boot_s=0.0)  # rebooted: boot 0
    readings.append(clock())
    assert readings == sorted(readings)
    assert clock.rate == pytest.approx(8.0, rel=0.05)


def test_a_stall_or_a_burst_is_not_taken_for_a_clock():
    wall = Wall()
    clock = VehicleClock(10.0, wall)
    feed(clock, wall, rate=1000.0, seconds=3 * RATE_WINDOW_S, boot_s=0.0)
    assert clock.rate == pytest.approx(20.0)  # at most twice the nominal rate
    feed(clock, wall, rate=0.0, seconds=3 * RATE_WINDOW_S, boot_s=0.0)
    assert clock.rate == pytest.approx(0.5)  # at least 5 % of it
