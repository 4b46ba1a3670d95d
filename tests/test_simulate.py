"""Offline simulator: reproducibility, seeds, fleet membership, speed traces, low speed."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from nlk.plugin.fleet import Fleet
from nlk.plugin.road import ReferenceLine, sections_polyline
from nlk.plugin.logs import LOG_COLUMNS
from nlk.plugin.simulate import simulate


@pytest.fixture(scope="module")
def road():
    return ReferenceLine(sections_polyline([("straight", 300, 0), ("curve", 500, 650.0), ("straight", 300, 0),
                                            ("curve", 500, -700.0), ("straight", 300, 0)]), 4.0)


def test_same_seed_same_log_different_seed_different_noise(road):
    a = simulate(road, ["balanced"], 30.0, seed=5, duration_s=20).logs[0]
    b = simulate(road, ["balanced"], 30.0, seed=5, duration_s=20).logs[0]
    c = simulate(road, ["balanced"], 30.0, seed=6, duration_s=20).logs[0]
    for k in LOG_COLUMNS:
        assert np.array_equal(a[k], b[k]), k
    assert not np.allclose(a["steering_wheel_deg"], c["steering_wheel_deg"])


def test_vehicle_stream_depends_only_on_seed_and_key(road):
    alone = simulate(road, ["cautious"], 30.0, seed=2, keys=["ego"], duration_s=15).logs[0]
    crowd = simulate(road, ["balanced", "cautious", "aggressive"], 30.0, seed=2, keys=["x", "ego", "y"],
                     duration_s=15).logs[1]
    assert_allclose(alone["lateral_offset_m"], crowd["lateral_offset_m"], atol=1e-12)


def test_extend_and_remove_keep_each_vehicle(road):
    fa = Fleet(road.lines, ["balanced", "cautious", "aggressive"], [road.id] * 3, keys=["a", "b", "c"], seed=3)
    fa.place([100, 200, 300], 0.0, 0.0, 30.0)
    f1 = Fleet(road.lines, ["balanced"], [road.id], keys=["a"], seed=3)
    f1.place(100, 0.0, 0.0, 30.0)
    f2 = Fleet(road.lines, ["cautious", "aggressive"], [road.id] * 2, keys=["b", "c"], seed=3)
    f2.place([200, 300], 0.0, 0.0, 30.0)
    f1.extend(f2)
    for _ in range(1500):
        fa.step(30.0)
        f1.step(30.0)
    assert_allclose(fa.vehicle.y_m, f1.vehicle.y_m, atol=1e-9)
    f1.remove([1])
    assert f1.keys == ["a", "c"] and f1.n == 2
    for _ in range(100):
        f1.step(30.0)
        fa.step(30.0)
    assert_allclose(f1.vehicle.y_m, fa.vehicle.y_m[[0, 2]], atol=1e-9)


def test_speed_trace_and_stop(road):
    t = np.arange(0, 30, 0.01)
    v = np.clip(20.0 - t, 0.0, None)  # brake to a stop, stand for 10 s
    log = simulate(road, ["balanced"], speed_trace_mps=v, duration_s=30).logs[0]
    for k in LOG_COLUMNS:
        assert np.all(np.isfinite(log[k])), k
    assert_allclose(log["speed_mps"][:100], v[:100])
    assert log["s_m"][-1] == pytest.approx(log["s_m"][-200], abs=0.05)  # standing still at the end


def test_lane_change_steers_across_smoothly(road):
    from nlk.plugin.road import RoadLines

    lines = RoadLines()
    pts = sections_polyline([("straight", 2000, 0)])
    right = lines.add(pts - [0, 2.0])
    left = lines.add(pts + [0, 2.0])
    import dataclasses

    from nlk.plugin.profiles import load_profile

    quiet = load_profile("balanced")
    quiet = dataclasses.replace(quiet, driver=quiet.driver.replace(noise_std_deg=0.0, wander_std_m=0.0))
    f = Fleet(lines, [quiet], [right], seed=1)
    f.place(100.0, 0.0, 0.0, 30.0)
    f.change_line([0], [left])  # default: 6 s, a typical highway lane change
    ys = []
    for _ in range(1000):
        f.step(30.0)
        ys.append(f.vehicle.y_m[0])
    ys = np.array(ys)
    assert abs(ys[-1] - 2.0) < 0.3            # arrived in the new lane
    assert np.max(np.abs(np.diff(ys))) < 0.05  # no jump (per 10 ms)
    assert np.max(ys) < 2.0 + 0.3              # small overshoot


def test_bad_speed_refused(road):
    with pytest.raises(ValueError, match="speeds must be finite"):
        simulate(road, ["balanced"], float("nan"), duration_s=1)


def test_place_from_a_recorded_state(road):
    from nlk.plugin.vehicle import lateral_matrices

    f = Fleet(road.lines, ["balanced", "aggressive"], [road.id] * 2, seed=1)
    f.place([400.0, 500.0], [0.2, -0.1], [0.01, -0.02], [25.0, 31.0], yaw_rate_radps=[0.03, -0.01],
            steering_rad=[0.004, -0.002])
    assert_allclose(f.vehicle.yaw_rate_radps, [0.03, -0.01], rtol=0, atol=1e-15)
    assert_allclose(f.driver.delta_f, [0.004, -0.002], rtol=0, atol=1e-15)
    assert_allclose(f.d_m, [0.2, -0.1], rtol=0, atol=1e-12)
    # the sideslip is the one the fast sideslip mode settles to: d(beta)/dt = 0
    A, B = lateral_matrices(f.vehicle._p, np.array([25.0, 31.0]))
    dbeta = A[:, 0, 0] * f.vehicle.beta_rad + A[:, 0, 1] * f.vehicle.yaw_rate_radps + B[:, 0] * f.driver.delta_f
    assert_allclose(dbeta, 0.0, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="give both yaw_rate_radps and steering_rad"):
        f.place(400.0, 0.0, 0.0, 25.0, yaw_rate_radps=0.01)


@pytest.mark.parametrize("kern", ["numpy", "compiled"])
def test_a_cap_during_the_take_over_ease_keeps_the_aim(road, kern):
    """A vehicle taken over 1 m left of its path eases to it (``place`` with ``ease_s``). A cap
    that moves its path (a lane beside turns busy) during that ease would make the aim jump by
    the change; ``keep_aim_through_caps`` keeps the aim where it was and eases it to the capped
    path over the rest of the ramp."""
    import dataclasses

    from nlk.plugin.profiles import load_profile

    quiet = load_profile("balanced")
    quiet = dataclasses.replace(quiet, driver=quiet.driver.replace(noise_std_deg=0.0, wander_std_m=0.0))
    f = Fleet(road.lines, [quiet], [road.id], seed=1, kernel=kern)
    f.place(100.0, 1.0, 0.0, 25.0, ease_s=6.0)
    for _ in range(100):                       # 1 s of the 6 s ease
        f.step(25.0)
    before = f.aim_now_m([0])
    assert 0.5 < before[0] < 1.0
    f.offset_cap_m[0] = (-np.inf, -0.4)        # the path (0 on this straight) capped at -0.4 m
    assert_allclose(f.aim_now_m([0]) - before, -0.4, atol=1e-6)     # the jump the fold removes
    f.keep_aim_through_caps([0], before)
    assert_allclose(f.aim_now_m([0]), before, rtol=0, atol=1e-9)
    aims = []
    for _ in range(700):                       # the rest of the ramp and beyond, on the straight
        f.step(25.0)
        aims.append(f.aim_now_m([0])[0])
    assert np.max(np.abs(np.diff(aims))) < 0.01                        # no step (per 10 ms)
    assert_allclose(aims[-1], -0.4, rtol=0, atol=1e-9)                 # at the capped path
    assert abs(f.d_m[0] + 0.4) < 0.1
