"""Acceptance: the built-in profiles drive the whole test highway like the seed's drivers.

One closed-loop run per speed (all three profiles in one fleet, 100 Hz, the whole 14 km).
Curves are the design curves of ``sections.csv``; metrics as defined in
:mod:`nlk.plugin.metrics`.
"""

import numpy as np
import pytest

from nlk.plugin.metrics import summarize
from nlk.networks import highway_curves, highway_road
from nlk.plugin.constants import MPS_PER_MPH as MPH
from nlk.plugin.profiles import builtin_profiles
from nlk.plugin.simulate import simulate
from nlk.plugin.stability import check_stability

NAMES = ("balanced", "cautious", "aggressive")


@pytest.fixture(scope="module")
def road():
    return highway_road(0)


@pytest.fixture(scope="module", params=[65.0, 75.0], ids=["65mph", "75mph"])
def run(request, road):
    profiles = builtin_profiles()
    res = simulate(road, profiles, request.param * MPH, seed=7, keys=list(NAMES))
    curves = highway_curves(0)
    summ = {p.name: summarize(log, road, curves) for p, log in zip(profiles, res.logs)}
    return {"logs": dict(zip(NAMES, res.logs)), "summary": summ, "speed_mph": request.param, "road": road}


def _mean(summ, key):
    return float(np.mean([c[key] for c in summ["curves"]]))


def test_whole_route_completed(run, road):
    for name, log in run["logs"].items():
        assert log["s_m"][-1] >= road.length_m - 1.0, name
        assert log["time_s"][1] - log["time_s"][0] == pytest.approx(0.01)


def test_stays_in_lane_and_on_road(run):
    """Centre of gravity inside the lane; body corners on the two-lane road."""
    W, Lb = 1.8, 4.6
    for name, log in run["logs"].items():
        d = log["lateral_offset_m"]
        assert np.max(np.abs(d)) < 2.0, name
        rel = log["relative_yaw_rad"]
        reach = 0.5 * W * np.cos(rel) + 0.5 * Lb * np.abs(np.sin(rel))
        assert np.min(d - reach) > -2.0, name   # right road edge
        assert np.max(d + reach) < 6.0, name    # left road edge (lane 1's left edge)


def test_no_growing_oscillation(run):
    """Lateral wander on the last straights is not larger than on the first ones, and the
    linearised closed loop is stable from 10 to 45 m/s."""
    for name, summ in run["summary"].items():
        sd = [s["sdlp_m"] for s in summ["straights"]]
        assert max(sd[-3:]) < 2.0 * max(sd[:3]) + 0.05, name
    for p in builtin_profiles():
        assert check_stability(p.driver, p.vehicle()) < 0


def test_mean_inside_offset_bands(run):
    s = run["summary"]
    assert _mean(s["cautious"], "mean_inside_offset_m") <= 0.15
    assert 0.2 <= _mean(s["balanced"], "mean_inside_offset_m") <= 0.5
    assert _mean(s["aggressive"], "mean_inside_offset_m") >= 0.5


def test_apex_approach_ordering(run):
    s = run["summary"]
    a, b, c = (_mean(s[n], "apex_approach_m") for n in ("aggressive", "balanced", "cautious"))
    assert a < b < c


def test_aggressive_swings_out_before_every_curve(run):
    swing = [c["swing_out_m"] for c in run["summary"]["aggressive"]["curves"]]
    assert min(swing) >= 0.2


def test_cautious_steering_is_jagged(run):
    s = run["summary"]
    assert _mean(s["cautious"], "steering_std_deg") >= 1.15 * _mean(s["balanced"], "steering_std_deg")


def test_straights_sdlp_and_mean_offset(run):
    for name, summ in run["summary"].items():
        assert 0.05 <= summ["sdlp_straights_m"] <= 0.30, name
        for st in summ["straights"]:
            assert st["sdlp_m"] <= 0.30, name
            assert abs(st["mean_offset_m"]) < 0.3, name


def test_mean_steering_same_curve_within_5_percent(run):
    """Table 3.2: on the 650 m curve the three drivers' mean steering angles agree."""
    s = run["summary"]
    k = [i for i, c in enumerate(s["balanced"]["curves"]) if abs(c["radius_m"] - 650.0) < 1][0]
    means = np.array([abs(s[n]["curves"][k]["steering_mean_deg"]) for n in NAMES])
    assert (means.max() - means.min()) / means.mean() <= 0.05


def test_reverse_curves_need_no_steering_pulse():
    """Where a curve follows another the other way, the aggressive path goes from the inside of
    one to the inside of the next, held within the lane's room. Before the path was smoothed
    after that clamp, its corners reached the anticipatory steering: without noise the
    aggressive profile steered at 318 deg/s and to 32.8 deg on this S-bend (30 m/s, 3.5 m lane),
    the cautious one at 38 deg/s and to 18 deg. Now every profile stays under 60 deg/s, and the
    path's own lateral curvature asks at most 1.5 m/s^2 at that speed (it asked 24 m/s^2)."""
    from nlk.calibration.evaluation import noise_free
    from nlk.plugin.driver import preferred_offset
    from nlk.plugin.road import ReferenceLine, sections_polyline

    road = ReferenceLine(sections_polyline([("straight", 400, 0), ("curve", 250, 350.0), ("straight", 30, 0),
                                            ("curve", 250, -350.0), ("straight", 400, 0)]), 3.5)
    profiles = [noise_free(p) for p in builtin_profiles()]
    speed_mps = 30.0
    res = simulate(road, profiles, speed_mps, seed=0)
    g = road.grid
    for p, log in zip(profiles, res.logs):
        rate_degps = np.abs(np.diff(log["steering_wheel_deg"]) / np.diff(log["time_s"]))
        assert rate_degps.max() < 60.0, (p.name, rate_degps.max())
        d = preferred_offset(g["s"], g["k"], g["w"], p.path)
        lateral_k = np.gradient(np.gradient(d, g["s"]), g["s"])
        assert np.abs(lateral_k).max() * speed_mps ** 2 < 1.5, (p.name, np.abs(lateral_k).max() * speed_mps ** 2)


def test_exit_swing_takes_the_path_outside_after_the_curve():
    """``exit_swing_m`` adds an out-in-out line: after the curve the path moves to the outside,
    most a quarter of ``exit_length_m`` past the curve's end, and is back at the centre by
    ``exit_length_m``. Without it the path never goes outside after a curve with an inside exit."""
    from nlk.plugin.driver import PathParams, find_curves, preferred_offset
    from nlk.plugin.road import ReferenceLine, sections_polyline

    road = ReferenceLine(sections_polyline([("straight", 500, 0), ("curve", 400, 500.0), ("straight", 600, 0)]), 4.0)
    g = road.grid
    s, k, w = g["s"], g["k"], g["w"]
    (curve,) = find_curves(s, k)
    start_m, end_m = curve.start_m, curve.end_m
    plain = PathParams(cut_m=0.5, swing_m=0.0, exit_m=0.4, exit_length_m=120.0, reference_radius_m=600.0)
    swung = plain.replace(exit_swing_m=0.5)
    sign = np.sign(k[np.argmax(np.abs(k))])
    d0 = sign * preferred_offset(s, k, w, plain, body_width_m=1.8)
    d1 = sign * preferred_offset(s, k, w, swung, body_width_m=1.8)
    after = (s > end_m) & (s < end_m + 120.0)
    assert d0[after].min() > -0.01
    assert d1[after].min() < -0.2
    added = d1 - d0
    peak = np.argmin(added)
    # scale = sqrt(600 / 500) capped at 1: the full swing, less the path's smoothing
    np.testing.assert_allclose(-added[peak], 0.5, atol=0.03)
    np.testing.assert_allclose(s[peak], end_m + 30.0, atol=5.0)
    back = (s > end_m + 150.0) & (s < end_m + 400.0)
    np.testing.assert_allclose(d1[back], 0.0, atol=0.01)
    # inside the curve the two paths agree until the exit keyframe
    inside = (s > start_m) & (s < start_m + 0.9 * (end_m - start_m) - 50.0)
    np.testing.assert_allclose(d1[inside], d0[inside], atol=1e-9)
