"""Lane departures, lane-line crossings and lane changes (nlk.plugin.metrics.departures), on
hand-made drives, and the same counts through ``nlk run``'s summary and ``nlk analyze``."""

import numpy as np
import pandas as pd

from nlk.calibration.analysis import analyze_log
from nlk.plugin.metrics.departures import episodes, lane_change_spans, lane_events
from nlk.plugin.sumo.summary import summarize

RATE = 100.0
W = 3.5


def _ramp(a, b, seconds):
    """Smooth move from ``a`` to ``b`` over ``seconds`` (m, at RATE)."""
    u = np.linspace(0.0, 1.0, int(seconds * RATE))
    return a + (b - a) * (3 * u ** 2 - 2 * u ** 3)


def _drive(*parts):
    d = np.concatenate([p[0] for p in parts])
    li = np.concatenate([np.full(len(p[0]), p[1]) for p in parts])
    return d, li


def _left_change(overshoot_m=0.0):
    """Keep lane 0, steer left across (lane_index switches when the centre crosses the line),
    settle in lane 1 (with an overshoot past its centre of ``overshoot_m``)."""
    still = np.zeros(int(5 * RATE))
    parts = [(still, 0), (_ramp(0.0, W / 2, 2.0), 0), (_ramp(-W / 2, overshoot_m, 2.0), 1)]
    if overshoot_m:
        parts.append((_ramp(overshoot_m, 0.0, 2.0), 1))
    parts.append((still, 1))
    return _drive(*parts)


def test_a_lane_change_is_not_a_departure():
    d, li = _left_change()
    ev = lane_events(d, W, lane_index=li, rate_hz=RATE)      # no room beside known: a two-lane road's log
    assert episodes(ev.departure) == 0 and episodes(ev.crossing) == 0
    assert len(ev.change_rows) == 1
    # the span covers the whole move across, from its start to its end
    changing = np.flatnonzero(ev.changing)
    assert abs(changing[0] - 5 * RATE) < 0.3 * RATE and abs(changing[-1] - 9 * RATE) < 0.3 * RATE


def test_a_drift_over_the_edge_without_a_lane_change_is_a_departure():
    still = np.zeros(int(5 * RATE))
    d, li = _drive((still, 0), (_ramp(0.0, 1.2, 2.0), 0), (_ramp(1.2, 0.0, 2.0), 0), (still, 0))
    ev = lane_events(d, W, lane_index=li, rate_hz=RATE)
    assert episodes(ev.departure) == 1 and len(ev.change_rows) == 0
    # with a same-direction lane beside it is a lane-line crossing instead
    ev = lane_events(d, W, lane_index=li, rate_hz=RATE, left_room_m=W)
    assert episodes(ev.departure) == 0 and episodes(ev.crossing) == 1


def test_an_overshoot_past_the_new_lanes_far_edge_is_a_departure():
    d, li = _left_change(overshoot_m=1.2)
    ev = lane_events(d, W, lane_index=li, rate_hz=RATE)
    assert episodes(ev.departure) == 1 and len(ev.change_rows) == 1
    # the body is beyond the far (left) edge during the departure
    assert np.all(d[ev.departure] + 0.9 > W / 2)


def test_the_logs_own_spans_are_used():
    d, li = _left_change()
    lc = np.zeros(len(d))
    lc[int(5 * RATE):int(9 * RATE)] = 1
    changing, (left_open, right_open), rows = lane_change_spans(d, li, RATE, lc)
    assert np.array_equal(changing, lc != 0) and len(rows) == 1
    k = int(rows[0])
    assert np.array_equal(np.flatnonzero(left_open), np.arange(int(5 * RATE), k))
    assert np.array_equal(np.flatnonzero(right_open), np.arange(k, int(9 * RATE)))
    # a lane change SUMO made that the column does not mark: the offset's runs
    d2, li2 = _left_change()
    ev = lane_events(d2, W, lane_index=li2, rate_hz=RATE, lane_change=np.zeros(len(d2)))
    assert episodes(ev.departure) == 0 and len(ev.change_rows) == 1


def test_consecutive_lane_changes_keep_both_lanes_open():
    # two changes to the right in one marked span (lane 2 -> 1 -> 0): the lane left stays room
    # while the next change starts
    still = np.zeros(int(3 * RATE))
    d, li = _drive((still, 2), (_ramp(0.0, -W / 2, 1.5), 2), (_ramp(W / 2, 0.3, 1.5), 1),
                   (_ramp(0.3, -W / 2, 1.5), 1), (_ramp(W / 2, 0.0, 1.5), 0), (still, 0))
    lc = np.zeros(len(d))
    lc[int(3 * RATE):int(9 * RATE)] = 1
    ev = lane_events(d, W, lane_index=li, rate_hz=RATE, lane_change=lc)
    assert episodes(ev.departure) == 0 and len(ev.change_rows) == 2


def test_a_lane_numbered_anew_is_no_lane_change():
    # a lane added on the right: the kept lane's index grows by one, the reference point stays
    still = np.zeros(int(5 * RATE))
    d, li = _drive((still, 0), (still, 1))
    ev = lane_events(d, W, lane_index=li, rate_hz=RATE)
    assert len(ev.change_rows) == 0 and not ev.changing.any()
    d2, li2 = _left_change()
    assert len(lane_events(d2, W, lane_index=li2, rate_hz=RATE).change_rows) == 1


def _log(d, li):
    """A straight drive along +x with lateral offsets ``d`` (m) on lanes ``li``."""
    n = len(d)
    t = np.arange(n) / RATE
    x = 25.0 * t
    y_ref = li * W
    return {"time_s": t, "x_m": x, "y_m": y_ref + d, "x_ref_m": x, "y_ref_m": y_ref, "yaw_rad": np.zeros(n),
            "speed_mps": np.full(n, 25.0), "steering_wheel_deg": np.zeros(n), "yaw_rate_radps": np.zeros(n),
            "lane_width_m": np.full(n, W), "lane_index": li.astype(int), "lateral_offset_m": d, "s_m": x}


def test_summary_and_analysis_count_the_same():
    d1, li1 = _left_change()
    d2, li2 = _left_change(overshoot_m=1.2)
    rows = summarize({"a": pd.DataFrame(_log(d1, li1)), "b": pd.DataFrame(_log(d2, li2))}, {"a": "p", "b": "p"})
    got = {r["ego"]: (r["lane_departures"], r["lane_changes"]) for r in rows if r["curve"] == "all"}
    assert got == {"a": (0, 1), "b": (1, 1)}
    for log, want in ((_log(d1, li1), (0, 1)), (_log(d2, li2), (1, 1))):
        sm = analyze_log(log)["summary"]
        assert (sm["lane_departures"], sm["lane_changes"]) == want, sm


def test_summary_takes_sdlp_and_tlc_outside_lane_changes():
    """A lane change crosses the line on purpose: summary.csv's SDLP and minimum TLC are those
    of the lane keeping around it (as ``nlk study`` takes them), not of the move across."""
    d, li = _left_change()
    wobble = 0.05 * np.sin(np.arange(len(d)) / RATE * 2 * np.pi / 4.0)
    log = pd.DataFrame(_log(d + wobble, li))
    row = next(r for r in summarize({"a": log}, {"a": "p"}) if r["curve"] == "all")
    ev = lane_events(log.lateral_offset_m.values, W, lane_index=li, rate_hz=RATE)
    keep = ~ev.changing
    np.testing.assert_allclose(row["sdlp_m"], np.std(log.lateral_offset_m.values[keep], ddof=1), rtol=1e-9)
    assert row["sdlp_m"] < 0.1                   # the whole drive's, with the change: about 0.6 m
    assert np.std(log.lateral_offset_m.values, ddof=1) > 0.5
    # the body is 0.85 m from either line in lane keeping and drifts at most 0.08 m/s: TLC of seconds
    assert row["min_tlc_s"] > 5.0, row["min_tlc_s"]
