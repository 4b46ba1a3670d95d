"""The metrics of nlk.plugin.metrics and the one curve type nlk.plugin.curves.Curve, against
hand-computed cases: SDLP of known signals, the time to line crossing of a known drift, the
steering reversal rates (SAE J2944) of sine waves, and the curves of a known road."""

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from nlk.plugin.curves import Curve, find_curves, line_curves
from nlk.plugin.metrics import (TLC_CAP_S, curve_metrics, lateral_speed_mps, sdlp, sdlp_windows, straight_mask,
                                time_to_line_crossing_s, window_sdlp)
from nlk.plugin.metrics.reversals import reversal_count, reversal_rate
from nlk.plugin.road import ReferenceLine, sections_polyline

FS = 100.0


# ------------------------------------------------------------------------------------ SDLP
def test_sdlp_of_known_signals():
    assert sdlp([0.0, 1.0, 2.0, 3.0]) == pytest.approx(math.sqrt(5.0 / 3.0), rel=1e-12)   # ddof = 1
    assert sdlp(np.full(500, 0.37)) == pytest.approx(0.0, abs=1e-15)
    # a sine of amplitude A over whole periods: sum of squares N A^2 / 2, mean 0
    n, amp = 6000, 0.25
    d = amp * np.sin(2 * np.pi * 0.05 * np.arange(n) / FS)                 # 3 periods in 60 s
    assert sdlp(d) == pytest.approx(amp / math.sqrt(2.0) * math.sqrt(n / (n - 1)), rel=1e-9)
    assert math.isnan(sdlp([0.4])) and math.isnan(sdlp([]))


def test_window_sdlp_of_known_signals():
    """Whole windows inside each run of kept samples, each about its own mean: a step of the
    mean between windows adds nothing, and the samples after the last whole window are left out."""
    d = np.concatenate([np.zeros(5), np.arange(10.0), 100.0 + np.arange(10.0), [7.0, -7.0]])
    keep = np.ones(d.size, bool)
    keep[:5] = False
    first, var = sdlp_windows(d, keep, rate_hz=1.0, window_s=5.0)
    np.testing.assert_array_equal(first, [5, 10, 15, 20])
    np.testing.assert_allclose(var, 2.5, rtol=1e-12)               # var(0..4, ddof=1) = 2.5
    assert window_sdlp(d, keep, 1.0, 5.0) == pytest.approx(math.sqrt(2.5), rel=1e-12)
    # a dropped sample splits a run: its windows start again after it
    keep[12] = False
    first, _ = sdlp_windows(d, keep, 1.0, 5.0)
    np.testing.assert_array_equal(first, [5, 13, 18])
    # a NaN offset is not kept; no whole window gives NaN
    assert math.isnan(window_sdlp(np.full(4, 0.1), np.ones(4, bool), 1.0, 5.0))
    assert sdlp_windows([0.0, np.nan, 1.0, 2.0, 3.0, 4.0], np.ones(6, bool), 1.0, 5.0)[0].size == 0


# ---------------------------------------------------------------------- time to line crossing
def test_tlc_of_a_known_drift_toward_the_left_line():
    """Centred in a 3.6 m lane, drifting left at 0.2 m/s: the 1.8 m body's left side has
    3.6/2 - 1.8/2 = 0.9 m to go, 4.5 s at the start, and one second less every second."""
    t = np.arange(0.0, 3.0, 1.0 / FS)
    d = 0.2 * t
    v = lateral_speed_mps(d, t)
    np.testing.assert_allclose(v, 0.2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(time_to_line_crossing_s(d, v, 3.6), 4.5 - t, rtol=0, atol=1e-9)


def test_tlc_of_a_known_drift_toward_the_right_line_and_the_edge_cases():
    # 0.3 m left of the centre of a 4 m lane, moving right at 0.5 m/s: 2 - 0.9 + 0.3 = 1.4 m, 2.8 s
    assert time_to_line_crossing_s(0.3, -0.5, 4.0) == pytest.approx(2.8, rel=1e-12)
    # the same toward the left line: 2 - 0.9 - 0.3 = 0.8 m, 1.6 s
    assert time_to_line_crossing_s(0.3, 0.5, 4.0) == pytest.approx(1.6, rel=1e-12)
    # a wider body has less room: 2 - 1.0 - 0.3 = 0.7 m
    assert time_to_line_crossing_s(0.3, 0.5, 4.0, body_width_m=2.0) == pytest.approx(1.4, rel=1e-12)
    # the body's left side already beyond the line and still moving out: 0
    assert time_to_line_crossing_s(1.2, 0.1, 4.0) == 0.0
    # not moving sideways, or so slowly that it would take longer than the cap: the cap
    assert time_to_line_crossing_s(0.0, 0.0, 4.0) == TLC_CAP_S == 20.0
    assert time_to_line_crossing_s(0.0, 0.01, 4.0) == 20.0            # 1.1 m at 1 cm/s: 110 s
    assert time_to_line_crossing_s(0.0, 0.01, 4.0, cap_s=200.0) == pytest.approx(110.0, rel=1e-12)
    assert math.isnan(time_to_line_crossing_s(np.nan, 0.1, 4.0))
    # a lane width per sample
    np.testing.assert_allclose(time_to_line_crossing_s([0.0, 0.0], [0.5, 0.5], [3.0, 4.0]), [1.2, 2.2])


def test_lateral_speed_does_not_see_a_lane_change_as_motion():
    """At a lane change the offset jumps from the old lane's centre to the new one's (here
    +2 m to -2 m while the car moves left at 0.5 m/s): no 400 m/s spike."""
    t = np.arange(0.0, 4.0, 1.0 / FS)
    d = 0.5 * (t - 2.0) + np.where(t < 2.0, 1.0, -3.0)        # continuous motion, lane switched at 2 s
    lane = np.where(t < 2.0, 0, 1)
    np.testing.assert_allclose(lateral_speed_mps(d, t, lane), 0.5, rtol=0, atol=1e-9)
    assert np.max(np.abs(lateral_speed_mps(d, t))) > 100.0     # without the lane: the jump
    assert np.isnan(lateral_speed_mps([0.1, 0.2], [0.0, 0.01], [0, 1])).all()   # one sample per lane


def test_one_tlc_and_sdlp_in_the_sumo_summary():
    """``summary.csv``'s min TLC and SDLP of a known drift are the metrics' numbers."""
    from nlk.plugin.sumo.summary import summarize

    t = np.arange(0.0, 10.0, 1.0 / FS)
    d = 0.4 * np.sin(2 * np.pi * 0.1 * t)                     # one period; peak speed 0.08 pi m/s at t=0
    n = len(t)
    df = pd.DataFrame({"time_s": t, "s_m": 30.0 * t, "x_m": 30.0 * t, "y_m": d, "lateral_offset_m": d,
                       "steering_wheel_deg": np.zeros(n), "speed_mps": np.full(n, 30.0),
                       "yaw_rate_radps": np.zeros(n), "lane_width_m": np.full(n, 3.6), "lane_index": np.zeros(n, int)})
    row = summarize({"ego": df}, {"ego": "balanced"})[0]
    assert row["curve"] == "all"
    assert row["sdlp_m"] == pytest.approx(0.4 / math.sqrt(2.0) * math.sqrt(n / (n - 1)), rel=1e-9)
    # moving left fastest through the centre: 0.9 m at 0.08 pi m/s; the smallest TLC is a
    # little later, nearer the line: min over t of (0.9 - d) / d'
    tt = np.linspace(0.0, 2.5, 250001)
    want = np.min((0.9 - 0.4 * np.sin(0.2 * np.pi * tt)) / (0.08 * np.pi * np.cos(0.2 * np.pi * tt)))
    assert row["min_tlc_s"] == pytest.approx(want, rel=2e-3)


# ------------------------------------------------------------------------------ reversals
def test_sine_reversals():
    """A sine of 6 periods from 0, rising: the rise from the start to each of its 6 peaks and the
    fall to each of its 6 troughs are each more than the gap (J2944 counts upward and downward
    reversals from running extremes, the first sample a stationary point)."""
    t = np.arange(0, 60, 1 / FS)
    x = 10 * np.sin(2 * np.pi * 0.1 * t)
    assert reversal_count(x, FS, 3.0, 0.6) == 12
    assert reversal_rate(x, FS, 3.0, 0.6) == pytest.approx(12.0 / ((len(t) - 1) / FS / 60.0), rel=1e-12)


def test_gap_filters_small_wiggles():
    t = np.arange(0, 60, 1 / FS)
    x = 1.0 * np.sin(2 * np.pi * 0.2 * t)     # 2 deg peak to peak: 12 peaks, 12 troughs
    assert reversal_count(x, FS, 3.0, 0.6) == 0
    assert reversal_count(x, FS, 0.1, 2.0) == 24
    assert reversal_count(np.zeros(1000), FS) == 0


def test_staircase_counts_every_step_larger_than_the_gap():
    """Rises of 1.5 gaps between flat stretches: each is an upward reversal (the flat samples are
    stationary points); nothing falls, so no downward one. The old alternating count saw 1."""
    steps = np.repeat(np.arange(11) * 4.5, 100)          # 10 rises of 4.5 deg
    assert reversal_count(steps, FS, 3.0, None) == 10
    assert reversal_count(-steps, FS, 3.0, None) == 10


def test_a_rise_of_exactly_the_gap_is_not_a_reversal():
    x = np.repeat([0.0, 3.0, 0.0, 3.5, 0.0], 50)
    # (unfiltered) 0 -> 3 is not more than 3; 0 -> 3.5 is; falls: 3 -> 0 no, 3.5 -> 0 yes
    assert reversal_count(x, FS, 3.0, None) == 2


# --------------------------------------------------------------------------------- curves
@pytest.fixture(scope="module")
def arc_road():
    """200 m straight, a 300 m left arc of radius 500 m (centre (200, 500)), 200 m straight."""
    return ReferenceLine(sections_polyline([("straight", 200, 0), ("curve", 300, 500.0), ("straight", 200, 0)]),
                         4.0)


def test_curves_of_a_known_road(arc_road):
    g = arc_road.grid
    found = find_curves(g["s"], g["k"])
    assert len(found) == 1 and all(type(c) is Curve for c in found)
    c = found[0]
    assert (c.index, c.sign, c.direction, c.apex_xy) == (0, 1, "left", None)
    assert abs(c.start_m - 200.0) < 10.0 and abs(c.end_m - 500.0) < 10.0      # the 20 m smoothing widens it
    assert c.radius_m == pytest.approx(1.0 / c.kappa) and abs(c.radius_m - 500.0) < 0.1 * 500.0
    assert c.length_m == c.end_m - c.start_m and c.mid_m == 0.5 * (c.start_m + c.end_m)
    # the apex: on the inner lane edge (2 m inside the 500 m arc), at mid-curve
    (placed,) = line_curves(arc_road.lines, arc_road.id)
    assert dataclasses.replace(placed, apex_xy=None) == c
    ax, ay = placed.apex_xy
    assert math.hypot(ax - 200.0, ay - 500.0) == pytest.approx(498.0, abs=0.05)
    mx, my = arc_road.point_at(c.mid_m)
    assert math.hypot(ax - float(mx), ay - float(my)) == pytest.approx(2.0, abs=1e-6)
    # a right curve: the mirrored road
    mirrored = ReferenceLine(sections_polyline([("straight", 200, 0), ("curve", 300, -500.0), ("straight", 200, 0)]))
    (right,) = line_curves(mirrored.lines, mirrored.id)
    assert right.sign == -1 and right.direction == "right" and right.apex_xy[1] == pytest.approx(-ay, abs=1e-6)


def test_curve_is_checked_frozen_data():
    c = Curve(100.0, 400.0, -1, -1 / 650.0, 650.0, index=3)
    assert (c.length_m, c.mid_m, c.direction, c.segment, c.complete) == (300.0, 250.0, "right", 0, True)
    np.testing.assert_array_equal(c.mask([99.0, 100.0, 400.0, 401.0]), [False, True, True, False])
    np.testing.assert_array_equal(c.mask([95.0, 405.0], before_m=5.0, after_m=5.0), [True, True])
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.start_m = 0.0
    with pytest.raises(ValueError, match="sign must be"):
        Curve(0.0, 10.0, 0, 0.0, math.inf)
    with pytest.raises(ValueError, match="start_m <= end_m"):
        Curve(10.0, 0.0, 1, 0.01, 100.0)
    with pytest.raises(ValueError, match="start_m <= end_m"):
        c.replace(end_m=float("nan"))
    with pytest.raises(ValueError, match="no apex"):
        curve_metrics(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), c)


def test_curve_metrics_of_a_known_path():
    """A car 0.5 m inside a left curve all along, 0.2 m outside before it."""
    s = np.arange(0.0, 700.0, 0.5)
    c = Curve(300.0, 600.0, 1, 1 / 500.0, 500.0, apex_xy=(450.0, 2.0))
    d = np.where(s < 300.0, -0.2, 0.5)
    sw = np.where((s >= 375.0) & (s < 525.0), 6.0 + np.sin(s), 0.0)
    m = curve_metrics(s, d, sw, s, d, c)          # straight line coordinates: x = s, y = d
    assert m["mean_inside_offset_m"] == pytest.approx(0.5) and m["swing_out_m"] == pytest.approx(0.2)
    assert m["apex_approach_m"] == pytest.approx(1.5)           # from (450, 0.5) to (450, 2)
    assert m["steering_mean_deg"] == pytest.approx(np.mean(6.0 + np.sin(s[(s >= 375) & (s < 525)])))
    # the straights: 100 m clear of the curve
    np.testing.assert_array_equal(straight_mask([199.0, 201.0, 699.0, 701.0], [c]), [True, False, False, True])


def test_the_test_highway_curves_are_curves():
    from nlk.networks import SECTIONS, highway_curves, sections

    designed = highway_curves(0)
    along = [sec for sec in sections(lane_index=0) if sec.kind == "curve"]
    assert [c.index for c in designed] == list(range(10))
    for c, sec in zip(designed, along):
        assert type(c) is Curve and c.apex_xy is None
        assert (c.start_m, c.end_m, c.radius_m, c.direction) == (sec.start_m, sec.end_m, sec.radius_m, sec.direction)
        assert c.kappa == pytest.approx(c.sign / c.radius_m) and sec.curve().index == sec.index
    with pytest.raises(ValueError, match="is a straight, not a curve"):
        SECTIONS[0].curve()
